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
    motion_limits,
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

def test_motion_maxima_of_a_cubic_are_its_analytic_extremes():
    """x(t) = t³ on [0, 2], 4 pieces: speed 3t² (max 12 at t = 2), acceleration 6t (max 12),
    jerk 6; Hermite pieces reproduce a cubic exactly, so the acceleration is continuous."""
    c = np.array([[0.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0]])
    lim = motion_limits([cubic(c, np.linspace(0, 2, 5))])
    assert lim.max_acc_m_s2[0] == pytest.approx(12.0, rel=1e-12)
    assert lim.max_acc_feedforward_m_s2[0] == pytest.approx(12.0, rel=1e-12)
    assert lim.max_jerk_m_s3[0] == pytest.approx(6.0, rel=1e-12)
    assert lim.max_acc_jump_m_s2[0] == pytest.approx(0.0, abs=1e-9)
    # Upper bound: true maximum + |acc| · h / 128 of the last piece (h = 0.5, |acc| ≤ 12).
    assert 12.0 <= lim.max_speed_m_s[0] <= 12.0 + 12.0 * 0.5 / 128 + 1e-12
    assert lim.max_speed_m_s[0] == pytest.approx(12.0 + 12.0 * 0.5 / 128, rel=1e-12)


def test_speed_maximum_inside_a_piece_is_found():
    """y(t) = 3t − t³ on [−1, 1] in one piece: the speed 3 − 3t² is 0 at both samples and
    peaks at 3 m/s at t = 0, between them."""
    c = np.array([[0.0, 3.0, 0], [0.0, 0, 0], [0.0, -1.0, 0]])
    lim = motion_limits([cubic(c, np.array([-1.0, 1.0]))])
    # t = 0 is u = 0.5, the 33rd of the 65 points.
    slack = 6.0 * 2.0 / 128  # |acc| = |−6t| ≤ 6 at the ends, h = 2
    assert lim.max_speed_m_s[0] == pytest.approx(3.0 + slack, rel=1e-12)
    assert lim.max_acc_m_s2[0] == pytest.approx(6.0, rel=1e-12)
    assert lim.max_acc_jump_m_s2[0] == 0.0  # a single piece: no joint


def test_acceleration_jump_between_pieces_is_measured():
    """Two straight pieces with a velocity kink: a Hermite piece through (0,0)→(1,1) with end
    velocities 1, then (1,1)→(2,3) with 2: their accelerations at the joint differ."""
    t = np.array([0.0, 1.0, 2.0])
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    vel = np.array([[1.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    acc = np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]])
    lim = motion_limits([Trajectory(t, pos, vel, acc)])
    # piece 1: p = u (a2 = a3 = 0): acc 0 at both ends. piece 2: p0=1, p1=3, m0=1, m1=2:
    # a2 = 3·2 − 2 − 2 = 2, a3 = 2·(−2) + 1 + 2 = −1: acc0 = 4, acc1 = 4 − 6 = −2.
    assert lim.max_acc_m_s2[0] == pytest.approx(4.0)
    assert lim.max_acc_jump_m_s2[0] == pytest.approx(4.0)
    assert lim.max_jerk_m_s3[0] == pytest.approx(6.0)
    assert lim.max_acc_feedforward_m_s2[0] == pytest.approx(1.0)


def test_single_sample_trajectory_has_zero_maxima_but_its_feedforward():
    tr = Trajectory(np.array([1.0]), np.zeros((1, 3)), np.zeros((1, 3)),
                    np.array([[0.0, 3.0, 4.0]]))
    lim = motion_limits([tr])
    assert (lim.max_speed_m_s, lim.max_acc_m_s2, lim.max_acc_feedforward_m_s2,
            lim.max_jerk_m_s3, lim.max_acc_jump_m_s2) == ((0.0,), (0.0,), (5.0,), (0.0,), (0.0,))


def test_motion_limits_keeps_vehicle_order_and_limits():
    a = line([0, 0, -2], [1.0, 0, 0])
    b = line([0, 5, -2], [0, 2.0, 0])
    lim = motion_limits([a, b], vmax_m_s=1.5, amax_m_s2=0.5)
    assert lim.max_speed_m_s == pytest.approx((1.0, 2.0))
    assert (lim.vmax_m_s, lim.amax_m_s2) == (1.5, 0.5)
    assert lim.violations == (1,)


def test_violations_by_speed_or_by_either_acceleration_with_relative_tolerance():
    lim = MotionLimits((1.0, 2.0, 1.0, 1.0), (3.0, 1.0, 1.0, 1.0), (0.5, 1.0, 4.0, 1.0),
                       (0.0,) * 4, (0.0,) * 4, vmax_m_s=1.5, amax_m_s2=3.5)
    assert lim.violations == (1, 2)  # 1: speed 2 > 1.5; 2: feed-forward 4 > 3.5
    edge = MotionLimits((1.5 * (1 + 5e-10),), (3.5 * (1 + 5e-10),), (0.0,), (0.0,), (0.0,),
                        vmax_m_s=1.5, amax_m_s2=3.5)
    assert edge.violations == ()  # within the relative tolerance 1e-9
    over = MotionLimits((1.5 * (1 + 2e-9),), (0.0,), (0.0,), (0.0,), (0.0,), vmax_m_s=1.5)
    assert over.violations == (0,)
    over_a = MotionLimits((0.0,), (3.5 * (1 + 2e-9),), (0.0,), (0.0,), (0.0,), amax_m_s2=3.5)
    assert over_a.violations == (0,)
    unchecked = MotionLimits((9.0,), (9.0,), (9.0,), (0.0,), (0.0,))
    assert unchecked.violations == ()
    assert MotionLimits((1.0,), (0.0,), (0.0,), (0.0,), (0.0,)).rel_tolerance == 1e-9


def test_motion_summary_field_by_field():
    lim = MotionLimits((1.0, 2.0), (3.0, 1.0), (0.5, 4.0), (7.0, 8.0), (0.1, 0.2),
                       vmax_m_s=1.5, amax_m_s2=3.5)
    assert lim.summary() == {
        "vmax_m_s": 1.5, "amax_m_s2": 3.5, "limit_violation_vehicles": [1],
        "max_speed_m_s": 2.0, "max_acc_m_s2": 3.0, "max_acc_feedforward_m_s2": 4.0,
        "max_jerk_m_s3": 8.0, "max_acc_jump_m_s2": 0.2,
        "per_vehicle": {"max_speed_m_s": [1.0, 2.0], "max_acc_m_s2": [3.0, 1.0],
                        "max_jerk_m_s3": [7.0, 8.0], "max_acc_jump_m_s2": [0.1, 0.2]},
    }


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


def test_motion_limits_are_checked_when_given():
    a = line([0, 0, -2], [3.0, 0, 0])
    b = line([0, 5, -2], [1.0, 0, 0])
    v = verify([a, b], SPEC, WORLD, vmax_m_s=2.0, amax_m_s2=1.0)
    assert v.limits is not None
    assert (v.limits.vmax_m_s, v.limits.amax_m_s2) == (2.0, 1.0)
    assert v.limits.violations == (0,)
    assert not v.ok
    free = verify([a, b], SPEC, WORLD)
    assert free.limits.violations == ()
    assert free.ok


# -- second round: the survivors of the first mutation run ---------------------------------------

def _numeric_piece(tr: Trajectory, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Acceleration at both ends and the jerk of piece k, from ``positions_at`` alone: a
    central second difference is exact on a cubic (no 4th derivative), and the acceleration is
    linear in the piece, so two interior points give its ends (rounding ~1e-10 here)."""
    t0, t1 = tr.t_s[k], tr.t_s[k + 1]
    h = t1 - t0
    e = 0.01 * h

    def acc(u: float) -> np.ndarray:
        t = t0 + u * h
        p = tr.positions_at(np.array([t - e, t, t + e]))
        return (p[0] - 2 * p[1] + p[2]) / e**2

    a1, a3 = acc(0.25), acc(0.75)
    return 1.5 * a1 - 0.5 * a3, 1.5 * a3 - 0.5 * a1, (a3 - a1) / (0.5 * h)


def test_motion_maxima_match_a_numeric_oracle_on_uneven_pieces():
    rng = np.random.default_rng(11)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.4, 1.6, 5)])
    tr = Trajectory(t, rng.normal(0, 2, (6, 3)), rng.normal(0, 2, (6, 3)),
                    rng.normal(0, 1, (6, 3)))
    pieces = [_numeric_piece(tr, k) for k in range(5)]
    acc_max = max(max(np.linalg.norm(a0), np.linalg.norm(a1)) for a0, a1, _ in pieces)
    jerk_max = max(np.linalg.norm(j) for _, _, j in pieces)
    jump_max = max(np.linalg.norm(pieces[k + 1][0] - pieces[k][1]) for k in range(4))
    # speed bound: per piece, the largest of 65 evenly spaced (numeric) speeds + |acc|·h/128
    speed = []
    for k, (a0, a1, _) in enumerate(pieces):
        h = t[k + 1] - t[k]
        u = np.linspace(0, 1, 65)
        e = 1e-5 * h
        tt = t[k] + u * h
        v = (tr.positions_at(tt + e) - tr.positions_at(tt - e)) / (2 * e)
        # the samples at u = 0 / 1 sit on a joint: take the one-sided velocity there
        v[0] = (tr.positions_at(tt[:1] + e) - tr.positions_at(tt[:1]))[0] / e
        v[-1] = (tr.positions_at(tt[-1:]) - tr.positions_at(tt[-1:] - e))[0] / e
        slack = max(np.linalg.norm(a0), np.linalg.norm(a1)) * h / 128
        speed.append(np.linalg.norm(v, axis=1).max() + slack)
    lim = motion_limits([tr])
    assert lim.max_acc_m_s2[0] == pytest.approx(acc_max, rel=1e-6)
    assert lim.max_jerk_m_s3[0] == pytest.approx(jerk_max, rel=1e-6)
    assert lim.max_acc_jump_m_s2[0] == pytest.approx(jump_max, rel=1e-6)
    # one-sided differences at the ends: error ≈ e·|acc|/2 ≈ 1e-5 m/s here
    assert lim.max_speed_m_s[0] == pytest.approx(max(speed), abs=1e-4)
    assert lim.max_acc_feedforward_m_s2[0] == pytest.approx(
        np.linalg.norm(tr.acc_ned_m_s2, axis=1).max(), rel=1e-12)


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


def test_two_samples_already_give_a_rate_bound():
    a = line([0, 0, -2], [2.0, 0, 0], t1=0.1, n=2)
    b = line([0, 3, -2], [0.0, 0, 0], t1=0.1, n=2)
    v = verify([a, b], SPEC, WORLD, sample_dt_s=0.1)
    assert v.n_samples == 2
    assert v.min_ratio_lower_bound == pytest.approx(v.min_ratio - (2 * 2.0 / 0.8) * 0.1 / 2)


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


def test_speed_bound_adds_each_pieces_own_slack():
    """Piece A: y = 3t − 0.01t³ on [−1, 1], speed peak 3 m/s inside, |acc| ≤ 0.06 (slack
    0.06·2/128). Piece B (0.1 s): brakes at a constant 29.7 m/s² from 2.97 m/s to 0 (slack
    29.7·0.1/128). The bound is A's peak + A's slack, not the peak + B's larger slack."""
    t = np.array([-1.0, 1.0, 1.1])
    pos = np.array([[0.0, -2.99, -2.0], [0.0, 2.99, -2.0], [0.0, 2.99 + 0.1485, -2.0]])
    vel = np.array([[0.0, 2.97, 0.0], [0.0, 2.97, 0.0], [0.0, 0.0, 0.0]])
    acc = np.array([[0.0, 0.06, 0.0], [0.0, -0.06, 0.0], [0.0, -29.7, 0.0]])
    lim = motion_limits([Trajectory(t, pos, vel, acc)])
    assert lim.max_acc_m_s2[0] == pytest.approx(29.7, rel=1e-9)
    assert lim.max_speed_m_s[0] == pytest.approx(3.0 + 0.06 * 2 / 128, rel=1e-9)
