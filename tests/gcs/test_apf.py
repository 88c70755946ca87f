"""Artificial potential field (eq.12/13), both forms, and its blend with the MPC.

Budget: ~4 s.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs.local_planning.apf import PotentialField, attraction, repulsion
from gcs.local_planning.blend import LocalPlanner, clip_bias
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.params import ApfForm, ApfParams, LocalPlanningParamError, MpcParams
from gcs.local_planning.planes import NeighbourObservation
from gcs.local_planning.qp import OCTAGON
from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)

@pytest.mark.parametrize("form", list(ApfForm))
@pytest.mark.parametrize("dis", [0.2, 0.5, 0.9])
def test_repulsion_follows_eq13(form, dis):
    intensity, ran = 0.7, 1.0
    direction = np.array([0.6, -0.8, 0.0])
    u = repulsion(dis * direction[None], intensity, ran, form)[0]
    gain = intensity * (1 / dis**2 - 1 / ran**2)
    expected = gain * (dis * direction if form is ApfForm.PAPER else direction)
    np.testing.assert_allclose(u, expected, rtol=1e-12)
    assert u @ direction > 0  # away from the other


@pytest.mark.parametrize("form", list(ApfForm))
def test_repulsion_is_zero_at_and_beyond_range(form):
    v = np.array([[1.0, 0, 0], [0, 1.5, 0], [3.0, 4.0, 0]])
    np.testing.assert_array_equal(repulsion(v, 1.0, 1.0, form), np.zeros((3, 3)))


@pytest.mark.parametrize("form", list(ApfForm))
@pytest.mark.parametrize("dis", [0.5, 2.0, 4.0])
def test_attraction_follows_eq13(form, dis):
    direction = np.array([0.0, 0.6, 0.8])
    u = attraction(dis * direction[None], 0.3, form)[0]
    magnitude = 0.3 * dis**3 if form is ApfForm.PAPER else 0.3 * dis**2
    np.testing.assert_allclose(u, magnitude * direction, rtol=1e-12)


def test_paper_attraction_grows_with_cube_of_distance():
    u1 = np.linalg.norm(attraction(np.array([[1.0, 0, 0]]), 1.0, ApfForm.PAPER))
    u3 = np.linalg.norm(attraction(np.array([[3.0, 0, 0]]), 1.0, ApfForm.PAPER))
    n3 = np.linalg.norm(attraction(np.array([[3.0, 0, 0]]), 1.0, ApfForm.NORMALISED))
    assert u3 / u1 == pytest.approx(27.0)
    assert n3 / u1 == pytest.approx(9.0)


@pytest.mark.parametrize(("shape", "pos", "closest"), [
    (Box(np.array([0.0, 0, -3]), np.array([2.0, 2, 0])), [2.5, 1.0, -1.0], [2.0, 1.0, -1.0]),
    (Cylinder(np.array([0.0, 0]), 1.0, -3.0, 0.0), [0.0, 1.6, -1.0], [0.0, 1.0, -1.0]),
    (Sphere(np.array([0.0, 0, -2]), 0.5), [0.0, 0.0, -2.9], [0.0, 0.0, -2.5]),
    (Box(np.array([0.0, 0, -3]), np.array([2.0, 2, 0])), [1.9, 1.0, -1.0], [2.0, 1.0, -1.0]),
])
def test_obstacle_repulsion_uses_closest_point(shape, pos, closest):
    params = ApfParams(obstacle_intensity=0.5, obstacle_range_m=1.0)
    pos, closest = np.array(pos), np.array(closest)
    field = PotentialField(params, (shape,))
    terms = field.evaluate(pos, pos, [], np.zeros((0, 3)))
    dis = np.linalg.norm(pos - closest)
    inside = shape.signed_distance(pos)[0] < 0
    outward = (closest - pos if inside else pos - closest) / dis
    expected = 0.5 * (1 / dis**2 - 1) * outward
    np.testing.assert_allclose(terms.obstacle, expected, rtol=1e-9)
    np.testing.assert_array_equal(terms.goal, np.zeros(3))  # at the goal


def test_far_obstacles_and_disabled_field_give_zero():
    box = Box(np.array([10.0, 10, -3]), np.array([12.0, 12, 0]))
    pos = np.zeros(3)
    field = PotentialField(ApfParams(), (box,))
    assert np.all(field.evaluate(pos, pos, [], np.zeros((0, 3))).total == 0)
    off = PotentialField(ApfParams(enabled=False), (box,))
    near = np.array([9.9, 11.0, -1.0])
    assert np.all(off.evaluate(near, near + 5, [], np.array([near + 0.1])).total == 0)
    assert np.any(field.evaluate(near, near, [], np.zeros((0, 3))).total != 0)


def test_vehicle_repulsion_and_cohesion_terms():
    params = ApfParams(vehicle_intensity=0.4, vehicle_range_m=1.2, cohesion_intensity=0.1,
                       cohesion_min_m=1.6, cohesion_fade_start_m=0.3, cohesion_fade_full_m=1.5)
    field = PotentialField(params)
    pos = np.zeros(3)
    nbs = np.array([[0.5, 0, 0], [0, 4.0, 0]])
    # At the slot (goal = pos): no cohesion, repulsion from the close one only.
    t = field.evaluate(pos, pos, [], nbs)
    np.testing.assert_allclose(t.vehicle, 0.4 * (1 / 0.25 - 1 / 1.44) * np.array([-1.0, 0, 0]))
    np.testing.assert_array_equal(t.cohesion, np.zeros(3))
    # 2 m off the slot: full cohesion towards the nearest neighbour, measured beyond 1.6 m.
    far_nbs = np.array([[3.6, 0, 0], [0, 5.0, 0]])
    t = field.evaluate(pos, np.array([0, 0, 2.0]), [], far_nbs)
    np.testing.assert_allclose(t.cohesion, 0.1 * 2.0**2 * np.array([1.0, 0, 0]))


def test_clip_bias_stays_inside_the_input_bounds():
    mpc, apf = MpcParams(), ApfParams(max_bias_fraction_xy=0.5, max_bias_fraction_z=0.25)
    b = clip_bias(mpc, apf, np.array([100.0, 100.0, -100.0]))
    assert np.hypot(b[0], b[1]) == pytest.approx(0.5 * mpc.acc_xy_max_m_s2 * OCTAGON)
    assert b[0] == pytest.approx(b[1])  # direction kept
    assert b[2] == pytest.approx(-0.25 * mpc.acc_up_max_m_s2)
    np.testing.assert_array_equal(clip_bias(mpc, apf, np.array([np.nan, 0.1, 0.0])),
                                  [0.0, 0.1, 0.0])
    small = np.array([0.1, -0.2, 0.05])
    np.testing.assert_array_equal(clip_bias(mpc, apf, small), small)


def test_ranges_checked_against_slot_spacing():
    with pytest.raises(LocalPlanningParamError, match="vehicle_range_m"):
        ApfParams(vehicle_range_m=1.7, slot_spacing_m=1.6)


def _hold_at_slot(neighbour_offsets, start_offset, steps=60, apf=None):
    """Closed loop on the linear model: one vehicle at its slot among fixed neighbours."""
    slot = np.array([0.0, 0.0, -5.0])
    planner = LocalPlanner(SPEC, apf=apf, vehicle_id=0)
    ref = Trajectory.hold(0.0, slot, duration_s=100.0)
    nbs = [NeighbourObservation(i + 1, slot + off, np.zeros(3),
                                Trajectory.hold(0.0, slot + off, 100.0))
           for i, off in enumerate(neighbour_offsets)]
    dt = 0.05
    model = DoubleIntegrator(dt)
    pos, vel = slot + start_offset, np.zeros(3)
    worst = 0.0
    for i in range(steps):
        plan = planner.step(i * dt, pos, vel, ref, [], nbs)
        x = model.rollout(np.r_[pos, vel], plan.first_acc_ned_m_s2[None])[1]
        pos, vel = x[:3], x[3:]
        worst = max(worst, float(np.linalg.norm(pos - slot)))
    return worst, planner


def test_vehicle_at_its_slot_among_neighbours_at_1_6_m_stays_put():
    grid = [np.array(o, float) * 1.6 for o in itertools.product((-1, 0, 1), repeat=3)
            if any(o)]
    worst, planner = _hold_at_slot(grid, np.array([0.03, -0.03, 0.02]))
    assert worst < 0.1
    assert np.linalg.norm(planner.last_field.total) < 0.05
    # The same check fails when a neighbour is inside a strong repulsion's range (the field
    # acts; 0.9 m is outside the MPC's 0.45 m reciprocal half-plane, so it is the field alone).
    strong = ApfParams(vehicle_intensity=2.0)
    worst_close, planner = _hold_at_slot([np.array([0.9, 0.0, 0.0])], np.zeros(3), apf=strong)
    assert worst_close > 0.1
    assert planner.last_field.vehicle[0] < 0  # pushed away from the neighbour (north of it)
