"""Closed-loop local planning: the paper's Fig 7 crossing obstacle (linear model and sim_vehicle
physics in-process) and two vehicles head-on (reciprocal halves).

Budget: ~20 s (the sim_vehicle run is ~12 s of 500 Hz physics).
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.params import ApfParams, MpcParams
from gcs.local_planning.planes import NeighbourObservation, ObstacleObservation
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import MovingObstacle, PathMode

CONTROL_DT_S = 0.05  # 20 Hz MPC, as the worker runs it
SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def _line(start, end, t0_s, duration_s):
    """Constant-velocity reference from start to end over [t0, t0 + duration], then hold."""
    t = np.linspace(t0_s, t0_s + duration_s, 41)
    start, end = np.asarray(start, float), np.asarray(end, float)
    pos = start + (end - start) * ((t - t0_s) / duration_s)[:, None]
    vel = np.tile((end - start) / duration_s, (len(t), 1))
    vel[-1] = 0.0
    return Trajectory(np.append(t, t[-1] + 5), np.vstack([pos, end]), np.vstack([vel, [0, 0, 0]]),
                      np.zeros((len(t) + 1, 3)))


def _crossing_obstacle(t0_s):
    """Fig 7: a sphere crossing the vehicle's path, reaching the crossing point 0.5 s before
    the vehicle's reference does (so the vehicle is on course for its flank)."""
    return MovingObstacle("crosser", 0.5, np.array([[5.0, -10.0, -2.0], [5.0, 10.0, -2.0]]),
                          speed_m_s=1.0, mode=PathMode.STOP, start_time_s=t0_s - 0.5)


# Measured sizes below: these runs are deterministic (same figures in 3 runs each, 2026-12-18;
# printed from the test's own variables).
# The linear-model runs end 2 s after the reference stops (t = 22 s vs 20 s): the vehicle is
# still settling from its swerve onto the end point. Measured 0.011 m; bar ~3x that.
END_SETTLE_M = 0.035
# Inside the safety distance at a 20 Hz grid point: OSQP solves to eps_abs = eps_rel = 1e-3
# and the planes' normals are only re-aimed past normal_update_deg. Measured 3.9 mm inside
# (APF off; APF on stays 9.4 mm outside); bar ~3x that.
SOLVER_INSIDE_M = 0.012
# The head-on pair ends 2 s after the references stop (t = 14 s vs 12 s), still settling onto
# the end points from the swerve. Measured 0.012 m; bar ~3x that.
HEAD_ON_SETTLE_M = 0.04


def _safe_distance():
    return 0.5 + SPEC.vehicle_radius_m + MpcParams().obstacle_margin_m


@pytest.mark.parametrize("apf_on", [False, True])
def test_crossing_obstacle_avoided_with_safety_distance_on_linear_model(apf_on):
    ref = _line([-5, 0, -2], [15, 0, -2], 0.0, 20.0)  # 1 m/s; at x = 5 when t = 10
    obstacle = _crossing_obstacle(0.0)  # at (5, 0) when t = 10
    planner = LocalPlanner(SPEC, apf=ApfParams(enabled=apf_on))
    model = DoubleIntegrator(CONTROL_DT_S)
    x = np.r_[ref.pos_ned_m[0], ref.vel_ned_m_s[0]]
    min_dist, planes_seen, fallbacks = np.inf, 0, 0
    for i in range(int(22 / CONTROL_DT_S)):
        t = i * CONTROL_DT_S
        plan = planner.step(t, x[:3], x[3:], ref, [ObstacleObservation.of(obstacle, t)])
        planes_seen = max(planes_seen, plan.stats.active_planes)
        fallbacks += plan.status.is_fallback
        x = model.rollout(x, plan.first_acc_ned_m_s2[None])[1]
        min_dist = min(min_dist, np.linalg.norm(x[:3] - obstacle.position_at(t + CONTROL_DT_S)))
    # Without avoidance they would collide (centres 0.45 m apart at t = 10).
    gap = min(np.linalg.norm(ref.sample(t).pos_ned_m - obstacle.position_at(t))
              for t in np.arange(8, 12, 0.05))
    assert gap < 0.5 + SPEC.vehicle_radius_m
    assert planes_seen > 0
    assert fallbacks == 0
    assert min_dist >= _safe_distance() - SOLVER_INSIDE_M
    assert np.linalg.norm(x[:3] - np.array([15.0, 0, -2])) < END_SETTLE_M  # it still gets there


def test_crossing_obstacle_avoided_on_sim_vehicle_dynamics():
    from sim_vehicle.core import Target, VehicleBank
    from sim_vehicle.params import load_airframe

    bank = VehicleBank(load_airframe(), np.array([[-5.0, 0.0, 0.0]]))
    bank.set_armed(0, True)
    bank.set_target(0, Target(np.array([-5.0, 0.0, -2.0]), np.zeros(3), np.zeros(3)))
    bank.step(4.0)  # take off and settle at 2 m
    t0 = bank.t_s
    ref = _line([-5, 0, -2], [10, 0, -2], t0, 15.0)  # at x = 5 at t0 + 10
    obstacle = _crossing_obstacle(t0)
    planner = LocalPlanner(SPEC)
    substeps = 5  # the link re-samples the newest plan at 100 Hz
    min_dist, fallbacks = np.inf, 0
    for _ in range(int(13 / CONTROL_DT_S)):
        snap = bank.snapshot(0)
        t = snap.t_s
        plan = planner.step(t, snap.pos_ned_m, snap.vel_ned_m_s, ref,
                            [ObstacleObservation.of(obstacle, t)])
        fallbacks += plan.status.is_fallback
        for j in range(substeps):
            sp = plan.trajectory.sample(t + j * CONTROL_DT_S / substeps)
            bank.set_target(0, Target(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2))
            bank.step(CONTROL_DT_S / substeps)
            pos = bank.snapshot(0).pos_ned_m
            min_dist = min(min_dist, np.linalg.norm(pos - obstacle.position_at(bank.t_s)))
    assert fallbacks == 0
    # The attitude loop lags the acceleration feed-forward: allow 5 cm of the 0.55 m margin
    # (measured: it stayed 0.022 m outside, 3 deterministic runs, 2026-12-18, sim_vehicle of
    # that day; the allowance is kept for the lag of a changed airframe or integrator).
    assert min_dist >= _safe_distance() - 0.05
    assert min_dist < _safe_distance() + 0.3  # it did have to swerve (measured +0.022 m)
    assert bank.snapshot(0).pos_ned_m[0] > 7.0  # past the crossing point (x = 5), on its way


def test_two_vehicles_head_on_each_swerve_about_half():
    ra = _line([-6, 0.05, -3], [6, 0.05, -3], 0.0, 12.0)
    rb = _line([6, -0.05, -3], [-6, -0.05, -3], 0.0, 12.0)
    pa, pb = LocalPlanner(SPEC, vehicle_id=1), LocalPlanner(SPEC, vehicle_id=2)
    model = DoubleIntegrator(CONTROL_DT_S)
    xa = np.r_[ra.pos_ned_m[0], ra.vel_ned_m_s[0]]
    xb = np.r_[rb.pos_ned_m[0], rb.vel_ned_m_s[0]]
    ta = tb = None
    min_ratio, dev_a, dev_b = np.inf, 0.0, 0.0
    for i in range(int(14 / CONTROL_DT_S)):
        t = i * CONTROL_DT_S
        plan_a = pa.step(t, xa[:3], xa[3:], ra, [], [NeighbourObservation(2, xb[:3], xb[3:], tb)])
        plan_b = pb.step(t, xb[:3], xb[3:], rb, [], [NeighbourObservation(1, xa[:3], xa[3:], ta)])
        ta, tb = plan_a.trajectory, plan_b.trajectory  # what each publishes
        xa = model.rollout(xa, plan_a.first_acc_ned_m_s2[None])[1]
        xb = model.rollout(xb, plan_b.first_acc_ned_m_s2[None])[1]
        min_ratio = min(min_ratio, float(SPEC.ratio(xa[:3], xb[:3])))
        dev_a = max(dev_a, float(np.hypot(xa[1] - 0.05, xa[2] + 3.0)))
        dev_b = max(dev_b, float(np.hypot(xb[1] + 0.05, xb[2] + 3.0)))
    full = SPEC.horizontal_m + MpcParams().neighbour_margin_m  # 0.9 m: one vehicle alone
    assert min_ratio >= 1.0
    # "About half" each: neither takes more than 70 % of a lone swerve (measured 45 % each).
    assert dev_a < 0.7 * full
    assert dev_b < 0.7 * full
    # Together they open the gap, less the 0.1 m the references are already apart
    # (measured: 0.087 m short of full).
    assert dev_a + dev_b >= full - 0.1
    np.testing.assert_allclose(xa[:3], [6, 0.05, -3], atol=HEAD_ON_SETTLE_M)
    np.testing.assert_allclose(xb[:3], [-6, -0.05, -3], atol=HEAD_ON_SETTLE_M)
