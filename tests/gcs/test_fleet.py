"""fleet.plan_many (batched plane build) against LocalPlanner.step per vehicle.

The batch must give the same plans (to solver tolerance; in practice bit-identical) and leave
every planner in the same state (plane slots, warm start, last plan), through moving
spheres, a moving cylinder, per-vehicle extra obstacles, neighbours with and without
published trajectories, a vehicle missing from the neighbour table and a NaN state.

Budget: ~5 s (under load).
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.fleet import FleetStep, plan_many, sample_references
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.params import MpcParams
from gcs.local_planning.planes import NeighbourObservation, NeighbourTable, ObstacleObservation
from gcs.local_planning.reference import sample_many
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
DT_S = 0.05
TOL = 1e-9  # far below OSQP's eps (1e-3): the two paths solve the same QPs


def _ref(start, vel, samples, duration_s=6.0):
    t = np.linspace(0.0, duration_s, samples)
    pos = np.asarray(start, float) + np.outer(t, vel)
    return Trajectory(t, pos, np.tile(vel, (samples, 1)), np.zeros_like(pos))


def _scenario(count=6):
    rng = np.random.default_rng(7)
    # Two rows 1.2 m apart flying east, close enough for neighbour planes; refs of different
    # lengths exercise the grouped sampling.
    starts = [[1.2 * (i % 2), 1.0 * (i // 2), -3.0 - 0.4 * (i % 3)] for i in range(count)]
    refs = [_ref(s, [0.0, 0.8, 0.0], 20 + 3 * (i % 3)) for i, s in enumerate(starts)]
    x = np.hstack([np.array(starts) + rng.normal(0, 0.05, (count, 3)),
                   np.tile([0.0, 0.8, 0.0], (count, 1))])
    return refs, x


def _obstacles(t, mixed=True):
    sphere = ObstacleObservation(np.array([0.6 - 0.8 * t, 2.5, -3.4]), np.array([-0.8, 0, 0]),
                                 0.4)
    cylinder = ObstacleObservation(np.array([-1.5 + 0.6 * t, 3.5, -1.0]),
                                   np.array([0.6, 0.0, 0.0]), 0.3, height_m=4.0)
    return [sphere, cylinder] if mixed else [sphere]


def _own(t, count):
    """Vehicle 0 alone sees an extra sphere (as a worker adds its static near-obstacles)."""
    extra = ObstacleObservation(np.array([0.0, 1.5 + 0.1 * t, -3.0]), np.zeros(3), 0.3)
    return [[extra] if v == 0 else [] for v in range(count)]


@pytest.mark.parametrize("mixed", [True, False])
def test_plan_many_equals_step_per_vehicle(mixed):
    """``mixed``: a cylinder and per-vehicle obstacles (potential field per vehicle); else
    shared spheres only (the field is batched too)."""
    refs, x = _scenario()
    count = len(refs)
    ids = [10 + v for v in range(count)]
    single = [LocalPlanner(SPEC, vehicle_id=i) for i in ids]
    batch = [LocalPlanner(SPEC, vehicle_id=i) for i in ids]
    model = DoubleIntegrator(DT_S)
    published = [None] * count
    planes_seen = 0
    for tick in range(40):
        t = tick * DT_S
        xt = x.copy()
        if tick == 25:
            xt[3, 0] = np.nan  # a glitching state: both paths brake from the estimate
        # Vehicle 5 is not in the table (its state is stale there): it still sees the rest.
        table = NeighbourTable.build(
            [NeighbourObservation(ids[v], xt[v, :3], xt[v, 3:], published[v])
             for v in range(count - 1)], t, 0.1, 20)
        own = _own(t, count) if mixed else None
        obs = _obstacles(t, mixed)
        expected = [single[v].step(t, xt[v, :3], xt[v, 3:], refs[v],
                                   obs + (own[v] if own else []), table) for v in range(count)]
        fleet = FleetStep(batch, t, xt[:, :3], xt[:, 3:], refs, obs, table, own)
        assert len(fleet.fields) == (0 if mixed else count - (tick == 25))  # batched field
        got = [fleet.plan(v) for v in range(count)]
        for v in range(count):
            a, b = expected[v], got[v]
            assert a.status == b.status
            np.testing.assert_allclose(b.trajectory.pos_ned_m, a.trajectory.pos_ned_m, atol=TOL)
            np.testing.assert_allclose(b.trajectory.acc_ned_m_s2, a.trajectory.acc_ned_m_s2,
                                       atol=TOL)
            pa, pb = single[v].last_problem.planes, batch[v].last_problem.planes
            np.testing.assert_array_equal(pb.keys, pa.keys)
            np.testing.assert_array_equal(pb.active, pa.active)
            np.testing.assert_allclose(pb.offsets[pa.active], pa.offsets[pa.active], atol=TOL)
            np.testing.assert_allclose(single[v].last_problem.bias_ned_m_s2,
                                       batch[v].last_problem.bias_ned_m_s2, atol=TOL)
            planes_seen = max(planes_seen, int(pa.active.any(axis=0).sum()))
        if tick == 25:
            assert got[3].status.is_fallback  # the NaN state did reach the fallback
        for v in range(count):
            published[v] = expected[v].trajectory
            x[v] = model.rollout(x[v], expected[v].first_acc_ned_m_s2[None])[1]
    assert planes_seen >= 3  # obstacles and neighbours did produce planes (the test can fail)


def test_plan_many_without_obstacles_or_neighbours_tracks_like_step():
    refs, x = _scenario(3)
    single = [LocalPlanner(SPEC, vehicle_id=v) for v in range(3)]
    batch = [LocalPlanner(SPEC, vehicle_id=v) for v in range(3)]
    for tick in range(3):
        t = tick * DT_S
        got = plan_many(batch, t, x[:, :3], x[:, 3:], refs)
        for v in range(3):
            exp = single[v].step(t, x[v, :3], x[v, 3:], refs[v])
            np.testing.assert_allclose(got[v].first_acc_ned_m_s2, exp.first_acc_ned_m_s2,
                                       atol=TOL)
            assert got[v].stats.active_planes == 0


def test_plan_many_rejects_mixed_parameters_and_lengths():
    refs, x = _scenario(2)
    mixed = [LocalPlanner(SPEC), LocalPlanner(SPEC, MpcParams(horizon_steps=10))]
    with pytest.raises(ValueError, match="same MpcParams"):
        plan_many(mixed, 0.0, x[:, :3], x[:, 3:], refs)
    with pytest.raises(ValueError, match="2 planners but 1 references"):
        plan_many([LocalPlanner(SPEC), LocalPlanner(SPEC)], 0.0, x[:, :3], x[:, 3:], refs[:1])


def test_sample_references_equals_sample_many():
    refs = [_ref([0, 0, -2], [1.0, 0.5, 0.0], n, 2.0) for n in (2, 7, 7, 15)]
    refs.append(Trajectory(np.array([1.0]), np.array([[3.0, 2.0, -1.0]]),
                           np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 3))))
    times = np.linspace(-0.5, 3.0, 29)  # before, inside and after the spans
    pos, vel = sample_references(refs, times)
    for i, ref in enumerate(refs):
        s = sample_many(ref, times)
        np.testing.assert_allclose(pos[i], s.pos_ned_m, atol=1e-12)
        np.testing.assert_allclose(vel[i], s.vel_ned_m_s, atol=1e-12)


def test_coincident_vehicles_get_opposite_tie_normals_as_in_step():
    """Two vehicles predicted at the same point: the id-derived tie signs must orient their
    planes oppositely, in the batch exactly as in the per-vehicle call."""
    ref = _ref([0.0, 0.0, -3.0], [0.0, 0.5, 0.0], 20)
    x = np.tile(np.r_[ref.pos_ned_m[0], ref.vel_ned_m_s[0]], (2, 1))
    single = [LocalPlanner(SPEC, vehicle_id=v) for v in (3, 8)]
    batch = [LocalPlanner(SPEC, vehicle_id=v) for v in (3, 8)]
    table = NeighbourTable.build([NeighbourObservation(v, x[i, :3], x[i, 3:])
                                  for i, v in enumerate((3, 8))], 0.0, 0.1, 20)
    got = plan_many(batch, 0.0, x[:, :3], x[:, 3:], [ref, ref], (), table)
    normals = []
    for i in range(2):
        exp = single[i].step(0.0, x[i, :3], x[i, 3:], ref, (), table)
        np.testing.assert_allclose(got[i].trajectory.pos_ned_m, exp.trajectory.pos_ned_m,
                                   atol=TOL)
        planes = batch[i].last_problem.planes
        np.testing.assert_array_equal(planes.normals, single[i].last_problem.planes.normals)
        slot = int(np.nonzero(planes.active[0])[0][0])
        normals.append(planes.normals[0, slot])
    np.testing.assert_allclose(normals[0], [1.0, 0.0, 0.0])  # tie sign +1: neighbour id 8 > 3
    np.testing.assert_allclose(normals[1], [-1.0, 0.0, 0.0])  # opposite: the pair's halves
