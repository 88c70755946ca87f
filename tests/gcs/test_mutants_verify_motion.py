"""Mutation-killing tests of gcs/global_planning/multi/verify.py, part 2: motion maxima and
limits; see docs/mutation.md."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.global_planning.multi.verify import (
    MotionLimits,
    motion_limits,
    verify,
)
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import Bounds, World
from tests.gcs.test_mutants_verify import cubic, line

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
WORLD = World(Bounds(np.array([-50.0, -50, -20]), np.array([50.0, 50, 0])))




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



def test_two_samples_already_give_a_rate_bound():
    a = line([0, 0, -2], [2.0, 0, 0], t1=0.1, n=2)
    b = line([0, 3, -2], [0.0, 0, 0], t1=0.1, n=2)
    v = verify([a, b], SPEC, WORLD, sample_dt_s=0.1)
    assert v.n_samples == 2
    assert v.min_ratio_lower_bound == pytest.approx(v.min_ratio - (2 * 2.0 / 0.8) * 0.1 / 2)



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
