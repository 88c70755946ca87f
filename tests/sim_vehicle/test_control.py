"""Closed-loop control on the full nonlinear dynamics (eq.10 + motor lag, RK4 at 500 Hz).

Settling time: the first time after which the error stays within 2 % of the step size until the
end of the observation window (4.5 s); overshoot: the largest excursion past the target along the
step direction, as a fraction of the step. Budget: ~10 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.core import ControlLimits, Target, VehicleBank
from sim_vehicle.params import load_airframe

PARAMS = load_airframe()
CONTROL_DT = 1.0 / 250.0
WINDOW_S = 4.5


def _hovering_bank(starts_ned: list[list[float]]) -> VehicleBank:
    """Vehicles spawned on the ground below each start, armed, flown to the start, settled."""
    starts = np.array(starts_ned, dtype=float)
    home = starts.copy()
    home[:, 2] = 0.0
    bank = VehicleBank(PARAMS, home)
    for i, start in enumerate(starts):
        bank.set_armed(i, True)
        bank.set_target(i, Target(pos_ned_m=start))
    bank.step(1.5 + float(np.max(-starts[:, 2])) / 2.5)  # climb at <= 3 m/s, then settle
    for i, start in enumerate(starts):
        np.testing.assert_allclose(bank.snapshot(i).pos_ned_m, start, atol=0.05)
    return bank


def _record(bank: VehicleBank, seconds: float, fields=("pos_ned_m",)) -> dict[str, np.ndarray]:
    """Snapshots of every vehicle at each control period: the given fields, motors and tilt."""
    out = {f: [] for f in (*fields, "omega", "tilt")}
    for _ in range(round(seconds / CONTROL_DT)):
        bank.step(CONTROL_DT)
        snaps = [bank.snapshot(i) for i in range(bank.count)]
        for f in fields:
            out[f].append([getattr(s, f) for s in snaps])
        out["omega"].append([s.motor_omega_rad_s for s in snaps])
        out["tilt"].append([math.acos(math.cos(s.roll_rad) * math.cos(s.pitch_rad))
                            for s in snaps])
    return {k: np.array(v) for k, v in out.items()}


def _step_metrics(track: np.ndarray, start: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """(settling time [s], overshoot fraction) of a (N, 3) track for a step start -> goal."""
    step = goal - start
    size = float(np.linalg.norm(step))
    along = (track - goal) @ (step / size)  # < 0 before the goal, > 0 past it
    err = np.linalg.norm(track - goal, axis=1)
    outside = np.flatnonzero(err > 0.02 * size)
    settle = (outside[-1] + 1) * CONTROL_DT if outside.size else 0.0
    return settle, max(0.0, float(along.max())) / size


def test_five_metre_steps_settle_within_3_s_without_overshoot():
    starts = [[0, 0, -3.0], [20, 0, -3.0], [40, 0, -3.0], [60, 0, -8.0], [80, 0, -3.0]]
    goals = [[5, 0, -3.0], [20, 5, -3.0], [40, 0, -8.0], [60, 0, -3.0],
             [80 + 5 / math.sqrt(2), 5 / math.sqrt(2), -3.0]]
    bank = _hovering_bank(starts)
    # Going down 5 m in 3 s needs more than PX4's default 1.5 m/s descent limit.
    bank.set_limits(3, ControlLimits(z_vel_max_dn_m_s=3.0))
    for i, goal in enumerate(goals):
        bank.set_target(i, Target(pos_ned_m=np.array(goal)))
    rec = _record(bank, WINDOW_S)
    for i, (start, goal) in enumerate(zip(starts, goals, strict=True)):
        settle, overshoot = _step_metrics(rec["pos_ned_m"][:, i], np.array(start), np.array(goal))
        assert settle < 3.0, f"vehicle {i} {start}->{goal}: settled after {settle:.2f} s"
        assert overshoot < 0.10, f"vehicle {i}: overshoot {overshoot:.1%}"


def test_velocity_setpoint_is_tracked_and_altitude_held():
    bank = _hovering_bank([[0, 0, -4.0], [0, 50, -4.0]])
    nan = math.nan
    bank.set_target(0, Target(pos_ned_m=np.array([nan, nan, -4.0]),
                              vel_ned_m_s=np.array([3.0, -2.0, nan])))
    bank.set_target(1, Target(vel_ned_m_s=np.array([0.0, 0.0, -1.0])))  # climb at 1 m/s
    rec = _record(bank, 4.0, fields=("vel_ned_m_s", "pos_ned_m"))
    late = rec["vel_ned_m_s"][round(2.0 / CONTROL_DT):]
    np.testing.assert_allclose(late[:, 0, :2], np.broadcast_to([3.0, -2.0], late[:, 0, :2].shape),
                               atol=0.1)
    np.testing.assert_allclose(rec["pos_ned_m"][:, 0, 2], -4.0, atol=0.15)
    np.testing.assert_allclose(late[:, 1], np.broadcast_to([0, 0, -1.0], late[:, 1].shape),
                               atol=0.05)


def test_velocity_tilt_and_motor_limits_hold():
    bank = _hovering_bank([[0, 0, -4.0], [0, 100, -4.0], [0, 200, -4.0]])
    bank.set_limits(0, ControlLimits(xy_vel_max_m_s=4.0))
    bank.set_limits(1, ControlLimits(tilt_max_rad=math.radians(15.0)))
    bank.set_target(0, Target(pos_ned_m=np.array([60.0, 0, -4.0])))
    bank.set_target(1, Target(pos_ned_m=np.array([60.0, 100, -4.0])))
    # An absurd acceleration demand: the motors and the tilt limit must bound it.
    bank.set_target(2, Target(acc_ned_m_s2=np.array([80.0, 0.0, -80.0])))
    rec = _record(bank, 4.0, fields=("vel_ned_m_s",))
    speed_xy = np.linalg.norm(rec["vel_ned_m_s"][:, :, :2], axis=2)
    # The velocity loop limits the setpoint, not the state: the flown speed overshoots it
    # (measured 4.100 m/s, 2.5 %), the tilt reaches its limit from below (measured 14.98°).
    assert speed_xy[:, 0].max() <= 4.0 * 1.03
    assert speed_xy[:, 0].max() > 3.8  # it does fly at the limit
    assert rec["tilt"][:, 1].max() <= math.radians(15.0) + math.radians(1.0)
    assert rec["tilt"][:, 1].max() > math.radians(13.0)
    omega = rec["omega"]
    assert omega.min() >= PARAMS.omega_min_rad_s - 1e-9
    assert omega.max() <= PARAMS.omega_max_rad_s + 1e-9
    # Vehicle 2 is at the limit: the collective thrust is capped at thrust_max_frac of all
    # four motors at omega_max (headroom for attitude), so they spin at omega_max·√frac.
    at_cap = PARAMS.omega_max_rad_s * math.sqrt(PARAMS.gains.thrust_max_frac)
    assert omega[:, 2].max() == pytest.approx(at_cap, rel=1e-6)
    assert rec["tilt"][:, 2].max() <= PARAMS.limits.tilt_max_rad + math.radians(2.0)


def test_armed_on_ground_without_target_stays_idle_and_disarmed_motors_stop():
    bank = VehicleBank(PARAMS, np.array([[0.0, 0.0, 0.0], [5.0, 5.0, -2.0]]))
    assert (bank.snapshot(0).motor_omega_rad_s == 0.0).all()
    bank.set_armed(0, True)
    bank.step(3.0)
    s0, s1 = bank.snapshot(0), bank.snapshot(1)
    assert s0.landed
    assert s0.armed
    np.testing.assert_array_equal(s0.pos_ned_m, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(s0.motor_omega_rad_s, PARAMS.omega_min_rad_s)
    assert s1.landed
    assert not s1.armed
    np.testing.assert_array_equal(s1.pos_ned_m, [5.0, 5.0, -2.0])  # ground at home height
    np.testing.assert_array_equal(s1.motor_omega_rad_s, 0.0)
    assert s1.energy_j == 0.0
    assert s0.energy_j > 0.0
    bank.set_armed(0, False)
    bank.step(1.0)
    np.testing.assert_array_equal(bank.snapshot(0).motor_omega_rad_s, 0.0)


def test_take_off_hold_yaw_and_land():
    bank = VehicleBank(PARAMS, np.zeros((1, 3)))
    bank.set_armed(0, True)
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, -3.0]), yaw_rad=math.pi / 2))
    bank.step(5.0)
    s = bank.snapshot(0)
    assert not s.landed
    np.testing.assert_allclose(s.pos_ned_m, [0.0, 0.0, -3.0], atol=0.03)
    assert abs(s.yaw_rad - math.pi / 2) < 0.01  # facing east
    # Without yaw the vehicle keeps the yaw it has; descend to below the ground: it lands.
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, 1.0])))
    bank.step(6.0)
    s = bank.snapshot(0)
    assert s.landed
    assert bank.landed()[0]
    assert s.pos_ned_m[2] == 0.0
    assert abs(s.yaw_rad - math.pi / 2) < 0.02
    np.testing.assert_allclose(s.motor_omega_rad_s, PARAMS.omega_min_rad_s)


def test_yaw_rate_target_turns_at_that_rate():
    bank = _hovering_bank([[0, 0, -2.0]])
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, -2.0]), yaw_rate_rad_s=0.5))
    bank.step(1.0)
    y0 = bank.snapshot(0).yaw_rad
    bank.step(2.0)
    turned = (bank.snapshot(0).yaw_rad - y0 + math.pi) % (2 * math.pi) - math.pi
    assert turned == pytest.approx(1.0, abs=0.03)  # clockwise from above, as NED says


def test_disarm_in_flight_falls_and_lands():
    bank = _hovering_bank([[0, 0, -3.0]])
    bank.set_armed(0, False)
    bank.step(0.3)
    assert bank.snapshot(0).vel_ned_m_s[2] > 1.0  # falling (NED down is +)
    bank.step(2.0)
    s = bank.snapshot(0)
    assert s.landed
    assert s.pos_ned_m[2] == 0.0
    np.testing.assert_array_equal(s.motor_omega_rad_s, 0.0)
