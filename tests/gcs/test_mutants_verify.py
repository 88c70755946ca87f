"""Tests that kill mutmut's surviving mutants of gcs/global_planning/multi/verify.py
(docs/mutation.md): motion maxima against polynomials written here, the pass/fail logic and
the JSON summary field by field, sampling, ordering, bounds and tolerances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.global_planning.multi.verify import (
    ClearanceViolation,
    MotionLimits,
    PairConflict,
    Verification,
    _pairwise,
    verify,
)
from gcs.model.geometry import Cylinder
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import Bounds, MovingObstacle, PathMode, World

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
WORLD = World(Bounds(np.array([-50.0, -50, -20]), np.array([50.0, 50, 0])))


def cubic(c: np.ndarray, t: np.ndarray, c0: np.ndarray | None = None) -> Trajectory:
    """p(t) = c0 + c[0]·t + c[1]·t² + c[2]·t³ per axis (c: (3, 3), rows = powers)."""
    c0 = np.zeros(3) if c0 is None else np.asarray(c0, float)
    t = np.asarray(t, float)[:, None]
    pos = c0 + c[0] * t + c[1] * t**2 + c[2] * t**3
    vel = c[0] + 2 * c[1] * t + 3 * c[2] * t**2
    acc = 2 * c[1] + 6 * c[2] * t
    return Trajectory(t[:, 0], pos, vel, acc)


def line(p0, v, t0=0.0, t1=10.0, n=11) -> Trajectory:
    t = np.linspace(t0, t1, n)
    p0, v = np.asarray(p0, float), np.asarray(v, float)
    return Trajectory(t, p0 + (t - t0)[:, None] * v, np.tile(v, (n, 1)), np.zeros((n, 3)))


# -- motion maxima -----------------------------------------------------------------------------















# -- the verdict and its summary ---------------------------------------------------------------

def _verification(**kw) -> Verification:
    base = dict(min_ratio=1.2, min_ratio_pair=(0, 1), min_ratio_t_s=3.0,
                min_ratio_lower_bound=1.1, min_static_clearance_m=2.0,
                min_moving_clearance_m=1.0, required_clearance_m=0.25, conflicts=(),
                clearance_violations=(), out_of_bounds=(), sample_dt_s=0.02, n_samples=7)
    return Verification(**{**base, **kw})


def test_ok_needs_every_check_and_uses_the_tolerance():
    assert _verification().ok
    assert _verification().tolerance == 1e-9
    assert _verification().limits is None
    assert not _verification(conflicts=(PairConflict(0, 1, 1.0, 0.5),)).ok
    assert not _verification(clearance_violations=(ClearanceViolation(0, "x", 1.0, 0.1),)).ok
    assert not _verification(out_of_bounds=(2,)).ok
    assert _verification(min_ratio=1.0 - 1e-9).ok  # exactly at the tolerance
    assert not _verification(min_ratio=1.0 - 2e-9).ok
    bad_limits = MotionLimits((2.0,), (0.0,), (0.0,), (0.0,), (0.0,), vmax_m_s=1.0)
    good_limits = MotionLimits((0.5,), (0.0,), (0.0,), (0.0,), (0.0,), vmax_m_s=1.0)
    assert not _verification(limits=bad_limits).ok
    assert _verification(limits=good_limits).ok
    assert _verification().min_clearance_m == 1.0
    assert _verification(min_static_clearance_m=0.5).min_clearance_m == 0.5


def test_verification_summary_field_by_field_and_truncated_lists():
    conflicts = tuple(PairConflict(0, k + 1, 0.1 * k, 0.5) for k in range(60))
    viol = tuple(ClearanceViolation(k, "static", 0.2 * k, 0.1) for k in range(55))
    lim = MotionLimits((1.0,), (1.0,), (1.0,), (1.0,), (1.0,))
    v = _verification(conflicts=conflicts, clearance_violations=viol, out_of_bounds=(3, 4),
                      limits=lim)
    s = v.summary()
    assert s["offending_pairs"] == [{"i": 0, "j": k + 1, "t_s": 0.1 * k, "ratio": 0.5}
                                    for k in range(50)]
    assert s["offending_clearances"] == [
        {"vehicle": k, "obstacle": "static", "t_s": 0.2 * k, "clearance_m": 0.1}
        for k in range(50)]
    del s["offending_pairs"], s["offending_clearances"]
    assert s == {
        "ok": False, "conflicts": 60, "min_separation_ratio": 1.2,
        "min_separation_ratio_lower_bound": 1.1, "min_separation_pair": [0, 1],
        "min_separation_t_s": 3.0, "min_static_clearance_m": 2.0,
        "min_moving_clearance_m": 1.0, "required_clearance_m": 0.25,
        "clearance_violations": 55, "out_of_bounds_vehicles": [3, 4], "sample_dt_s": 0.02,
        "samples": 7, "motion": lim.summary(),
    }
    assert _verification().summary()["motion"] is None


# -- verify() ----------------------------------------------------------------------------------

def test_no_trajectories_is_an_error():
    with pytest.raises(ValueError, match=r"^no trajectories to verify$"):
        verify([], SPEC, WORLD)


def test_samples_span_every_trajectory_and_end_exactly():
    a = line([0, 0, -2], [0.1, 0, 0], t0=1.0, t1=3.0)
    b = line([0, 10, -2], [0.1, 0, 0], t0=2.0, t1=4.05)
    v = verify([a, b], SPEC, WORLD, sample_dt_s=0.5)
    # arange(1, 4.05, 0.5) = 1.0 … 4.0 (7 samples) + the end 4.05
    assert v.n_samples == 8
    assert v.sample_dt_s == 0.5


def test_worst_pair_indices_are_ordered_time_is_the_worst_sample_and_conflicts_sorted():
    """0 and 2 fly 0.2 m apart all along; 1 is parked at (2, 0.5), which 0 passes 0.3 m away
    and 2 passes 0.5 m away, both at t = 7."""
    v0 = line([-5, 0.2, -2], [1.0, 0, 0])
    v1 = line([2, 0.5, -2], [0.0, 0, 0])
    v2 = line([-5, 0.0, -2], [1.0, 0, 0])
    v = verify([v0, v1, v2], SPEC, WORLD, sample_dt_s=0.25)
    assert v.min_ratio_pair == (0, 2)
    assert v.min_ratio == pytest.approx(0.2 / 0.8)
    assert v.min_ratio_t_s == 0.0  # equal at every sample: the first
    assert [(c.i, c.j) for c in v.conflicts] == [(0, 2), (0, 1), (1, 2)]
    assert [c.ratio for c in v.conflicts] == pytest.approx([0.2 / 0.8, 0.3 / 0.8, 0.5 / 0.8])
    assert [c.t_s for c in v.conflicts] == pytest.approx([0.0, 7.0, 7.0])
    flipped = verify([v2, v1, v0], SPEC, WORLD, sample_dt_s=0.25)
    assert flipped.min_ratio_pair == (0, 2)
    assert [(c.i, c.j) for c in flipped.conflicts] == [(0, 2), (1, 2), (0, 1)]


def test_worst_time_of_the_worst_pair():
    a = line([-5, 0, -2], [1.0, 0, 0])
    b = line([5, 0.4, -2], [-1.0, 0, 0])
    v = verify([b, a], SPEC, WORLD, sample_dt_s=0.1)
    assert v.min_ratio_pair == (0, 1)
    assert v.min_ratio_t_s == pytest.approx(5.0)
    assert v.min_ratio == pytest.approx(0.4 / 0.8)


def test_pairwise_chunks_give_the_same_minima_and_sample_indices():
    rng = np.random.default_rng(3)
    pos = rng.normal(0, 2, (4, 23, 3))
    one, at_one = _pairwise(pos, SPEC, 1)
    big, at_big = _pairwise(pos, SPEC, 1000)
    five, at_five = _pairwise(pos, SPEC, 5)
    for i in range(4):
        for j in range(4):
            if i == j:
                assert one[i, j] == math.inf
                continue
            r = [float(SPEC.ratio(pos[i, k], pos[j, k])) for k in range(23)]
            assert one[i, j] == big[i, j] == five[i, j] == min(r)
            assert at_one[i, j] == at_big[i, j] == at_five[i, j] == int(np.argmin(r))


def test_lower_bound_subtracts_the_rate_bound_over_half_a_sample():
    """Constant velocities: horizontal 2 m/s (the fastest), vertical 0.5 m/s."""
    a = line([0, 0, -5], [2.0, 0, 0.5], t1=4.0, n=5)
    b = line([0, 3, -5], [0.0, 0, 0.0], t1=4.0, n=5)
    dt = 0.1
    v = verify([a, b], SPEC, WORLD, sample_dt_s=dt)
    lip = max(2 * 2.0 / 0.8, 2 * 0.5 / 1.5)
    assert v.min_ratio_lower_bound == pytest.approx(v.min_ratio - lip * dt / 2, rel=1e-9)
    vert = verify([line([0, 0, -5], [0.0, 0, 1.0], t1=2.0, n=3),
                   line([0, 3, -5], [0.0, 0, 0.0], t1=2.0, n=3)], SPEC, WORLD,
                  sample_dt_s=dt)
    lip_z = max(0.0, 2 * 1.0 / 1.5)
    assert vert.min_ratio_lower_bound == pytest.approx(vert.min_ratio - lip_z * dt / 2,
                                                       rel=1e-9)


def test_single_sample_and_single_vehicle():
    still = Trajectory.hold(0.0, np.array([0.0, 0, -2]), duration_s=1.0)
    one = verify([still], SPEC, WORLD)
    assert one.min_ratio == math.inf
    assert one.min_ratio_pair == (-1, -1)
    assert math.isnan(one.min_ratio_t_s)
    assert one.conflicts == ()
    assert one.ok
    a = Trajectory(np.array([0.0]), np.array([[0.0, 0, -2]]), np.zeros((1, 3)), np.zeros((1, 3)))
    b = Trajectory(np.array([0.0]), np.array([[0.5, 0, -2]]), np.zeros((1, 3)), np.zeros((1, 3)))
    v = verify([a, b], SPEC, WORLD)
    assert v.n_samples == 1
    assert v.min_ratio == pytest.approx(0.5 / 0.8)
    assert v.min_ratio_lower_bound == v.min_ratio  # no motion: no slack
    assert v.min_ratio_t_s == 0.0


def test_conflict_tolerance_at_exact_spacing():
    """Stacked exactly 1.5 m apart (ratio 1 up to rounding) is no conflict; a hair closer is."""
    a = line([0, 0, -2.0], [1.0, 0, 0])
    ok = verify([a, line([0, 0, -3.5], [1.0, 0, 0])], SPEC, WORLD)
    assert ok.conflicts == ()
    assert ok.ok
    close = verify([a, line([0, 0, -3.5 + 1e-6], [1.0, 0, 0])], SPEC, WORLD)
    assert len(close.conflicts) == 1
    loose = verify([a, line([0, 0, -3.5 + 1e-6], [1.0, 0, 0])], SPEC, WORLD, tolerance=1e-3)
    assert loose.conflicts == ()
    assert loose.tolerance == 1e-3
    assert loose.ok


def test_static_clearance_minimum_violator_and_its_time():
    tree = Cylinder(np.array([0.0, 0.0]), 0.5, z_top_ned_m=-12.0)
    world = World(WORLD.bounds, (tree,))
    # vehicle 0 passes 0.2 m from the tree surface (y = 0.7) at t = 5; vehicle 1 far away
    a = line([-5, 0.7, -3], [1.0, 0, 0])
    b = line([-5, 9.0, -3], [1.0, 0, 0])
    v = verify([b, a], SPEC, world, sample_dt_s=0.1)
    assert v.min_static_clearance_m == pytest.approx(0.2)
    assert v.required_clearance_m == 0.25
    assert len(v.clearance_violations) == 1
    c = v.clearance_violations[0]
    assert (c.vehicle, c.obstacle) == (1, "static")
    assert c.t_s == pytest.approx(5.0)
    assert c.clearance_m == pytest.approx(0.2)
    assert not v.ok
    relaxed = verify([b, a], SPEC, world, sample_dt_s=0.1, required_clearance_m=0.15)
    assert relaxed.required_clearance_m == 0.15
    assert relaxed.clearance_violations == ()
    assert relaxed.min_moving_clearance_m == math.inf
    assert verify([b], SPEC, WORLD).min_static_clearance_m == math.inf


def test_moving_clearance_minimum_per_vehicle_with_its_time():
    ball = MovingObstacle("ball", 0.5, np.array([[10.0, -5, -3], [10.0, 5, -3]]), 1.0,
                          PathMode.STOP)
    world = World(WORLD.bounds, (), (ball,))
    near = line([10.6, 0, -3], [0.0, 0, 0])  # the ball passes (10, 0) at t = 5: 0.1 m away
    far = line([10.0, 0, -10], [0.0, 0, 0])  # 7 m below its path
    v = verify([far, near], SPEC, world, sample_dt_s=0.1)
    assert v.min_moving_clearance_m == pytest.approx(0.1)
    assert v.min_clearance_m == pytest.approx(0.1)
    assert [(c.vehicle, c.obstacle) for c in v.clearance_violations] == [(1, "ball")]
    assert v.clearance_violations[0].t_s == pytest.approx(5.0)
    assert v.clearance_violations[0].clearance_m == pytest.approx(0.1)


def test_ground_tolerance_and_out_of_bounds():
    inside = line([0, 0, 0.5e-6], [0.1, 0, 0])  # 0.5 µm below ground: within 1e-6
    below = line([0, 3, 2e-6], [0.1, 0, 0])
    outside = line([49.0, 6, -2], [1.0, 0, 0])  # leaves north 50 at t = 1
    v = verify([inside, below, outside], SPEC, WORLD)
    assert v.out_of_bounds == (1, 2)
    assert not v.ok
    lax = verify([inside, below], SPEC, WORLD, ground_tolerance_m=1e-5)
    assert lax.out_of_bounds == ()




# -- second round: the survivors of the first mutation run ---------------------------------------





def test_pairwise_ties_keep_the_first_sample_across_chunks():
    pos = np.zeros((3, 9, 3))
    pos[1, :, 0] = 0.4  # the same offset at every sample
    pos[2, :, 0] = 5.0
    best, at = _pairwise(pos, SPEC, 1)
    assert best[0, 1] == 0.4 / 0.8
    assert at.tolist() == [[0, 0, 0]] * 3


def test_conflict_is_strictly_below_one_minus_the_tolerance():
    """ratio 0.5 exactly (0.25 m apart, horizontal 0.5 m) against tolerance 0.5."""
    spec = SeparationSpec(0.25, 0.5, 1.0)
    a, b = line([0, 0, -2], [1.0, 0, 0]), line([0, 0.25, -2], [1.0, 0, 0])
    v = verify([a, b], spec, WORLD, tolerance=0.5)
    assert v.min_ratio == 0.5
    assert v.conflicts == ()
    assert v.ok
    assert len(verify([a, b], spec, WORLD, tolerance=0.4999).conflicts) == 1




def test_clearance_exactly_the_required_one_is_no_violation():
    """0.75 m from the axis of a 0.5 m tree or from a 0.5 m ball's centre: 0.25 m exactly."""
    tree = Cylinder(np.array([0.0, 0.0]), 0.5, z_top_ned_m=-12.0)
    ball = MovingObstacle("ball", 0.5, np.array([[20.0, 0.0, -3.0]]), 0.0, PathMode.STOP)
    world = World(WORLD.bounds, (tree,), (ball,))
    past_tree = line([-5, 0.75, -3], [1.0, 0, 0], n=21)  # at x = 0 exactly at t = 5
    by_ball = line([20.75, 0, -3], [0.0, 0, 0], n=21)
    v = verify([past_tree, by_ball], SPEC, world, sample_dt_s=0.5)
    assert v.min_static_clearance_m == 0.25
    assert v.min_moving_clearance_m == 0.25
    assert v.clearance_violations == ()
    assert v.ok
    tight = verify([past_tree, by_ball], SPEC, world, sample_dt_s=0.5,
                   required_clearance_m=0.25 + 1e-9)
    assert [(c.vehicle, c.obstacle) for c in tight.clearance_violations] == [(0, "static"),
                                                                             (1, "ball")]


def test_moving_clearance_ties_report_the_first_time():
    ball = MovingObstacle("ball", 0.5, np.array([[0.0, 0.0, -3.0]]), 0.0, PathMode.STOP)
    world = World(WORLD.bounds, (), (ball,))
    parked = line([0.6, 0, -3], [0.0, 0, 0], t0=2.0, t1=6.0)
    v = verify([parked], SPEC, world, sample_dt_s=0.5)
    assert [c.t_s for c in v.clearance_violations] == [2.0]


