"""How long the simulated vehicle takes to fly a commanded acceleration: the delay the ground
station's safety supervisor assumes (``SupervisorParams.response_s`` = 0.2 s with
``accel_error_m_s2`` = 1 m/s² in gcs/safety; the two packages share no imports, so the
figures are written here).

From hover, the bank gets setpoints as the supervisor sends an override: every 50 ms, the
state 25 ms ahead of its own state under u, with u as feed-forward (PX4's
trajectory_setpoint with position, velocity and acceleration). Each manoeuvre changes u at
given times. From the state at a change (t0: old command u₀, new u₁), the supervisor predicts
v(t0 + h) = v(t0) + u₀·min(h, τ) + u₁·max(h − τ, 0), with no allowance for error (its
delay bounds cover the measurement's age only). The test checks that over h ≤ 0.5 s the
vehicle is never further along its old command than that: the side on which the prediction
would be unsafe.

Measured (2026-12-25, 250 and 500 Hz physics alike): holds with τ = 0.15, 0.2 and 0.25 s at
every change of both manoeuvres, with no allowance; with no delay, the reversal is 0.47–0.48
m/s beyond it and braking from the limit 1.13–1.14 m/s, even allowing 1 m/s² of error.

Budget: < 5 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_vehicle.core import Target, VehicleBank
from sim_vehicle.params import load_airframe

SUPERVISOR_RESPONSE_S = 0.2  # gcs.safety.supervisor.SupervisorParams.response_s
PERIOD_S, LEAD_S = 0.05, 0.025
HORIZON_S = 0.5
# (time s, north acceleration m/s²) from which each command holds; the last runs 0.6 s.
MANOEUVRES = {
    "reversal": ((0.0, 3.0), (0.6, -3.0), (1.2, 0.0)),
    # The supervisor's first override of a vehicle its autopilot drives at its own limit
    # (TrackingModel.a_max_m_s2 = 8): braking from a 39° tilt.
    "from_the_limit": ((0.0, 8.0), (0.6, -3.0), (1.2, 0.0)),
}


def command(schedule, t_s: float) -> float:
    return [u for t, u in schedule if t <= t_s + 1e-12][-1]


def fly(schedule, physics_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Bank times (s from the first change) and north velocities, every 5 ms."""
    bank = VehicleBank(load_airframe(), np.zeros((1, 3)), physics_hz=physics_hz)
    bank.set_armed(0, True)
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, -3.0]), yaw_rad=0.0))
    bank.step(10.0)  # climb and settle
    t0 = bank.t_s
    ts, vs = [], []
    for _ in range(round((schedule[-1][0] + 0.6) / PERIOD_S)):
        s = bank.snapshot(0)
        u = np.array([command(schedule, s.t_s - t0), 0.0, 0.0])
        p, v = s.pos_ned_m, s.vel_ned_m_s
        bank.set_target(0, Target(p + v * LEAD_S + 0.5 * u * LEAD_S**2, v + u * LEAD_S, u,
                                  yaw_rad=0.0))
        for _ in range(10):
            s = bank.snapshot(0)
            ts.append(s.t_s - t0)
            vs.append(s.vel_ned_m_s[0])
            bank.step(PERIOD_S / 10)
    return np.array(ts), np.array(vs)


def worst_unsafe_error(ts, vs, schedule, tau_s: float, e_m_s2: float) -> float:
    """Largest (v − v_predicted)·sign(u₀ − u₁) − e·h over every change and h ≤ HORIZON_S."""
    worst = -np.inf
    for (_t_old, u0), (t_new, u1) in zip(((-1.0, 0.0), *schedule[:-1]), schedule,
                                        strict=True):
        k0 = int(np.searchsorted(ts, t_new - 1e-9))
        h = ts[k0:] - ts[k0]
        keep = h <= HORIZON_S
        h = h[keep]
        predicted = vs[k0] + u0 * np.minimum(h, tau_s) + u1 * np.maximum(h - tau_s, 0.0)
        err = (vs[k0:][keep] - predicted) * np.sign(u0 - u1) - e_m_s2 * h
        worst = max(worst, float(np.max(err)))
    return worst


@pytest.mark.parametrize("physics_hz", [250.0, 500.0])
@pytest.mark.parametrize("name", sorted(MANOEUVRES))
def test_the_vehicle_is_never_further_along_an_old_command_than_the_supervisor_assumes(
        name, physics_hz):
    schedule = MANOEUVRES[name]
    ts, vs = fly(schedule, physics_hz)
    assert abs(vs[0]) < 1e-3  # settled in hover
    # 1e-9: float noise at h = 0, where the prediction is the measured velocity itself.
    assert worst_unsafe_error(ts, vs, schedule, SUPERVISOR_RESPONSE_S, 0.0) <= 1e-9
    # and the delay is real: a supervisor that assumed none would be wrong on the unsafe side,
    # even allowing the filter's acceleration error (BarrierParams.accel_error_m_s2 = 1)
    assert worst_unsafe_error(ts, vs, schedule, 0.0, 1.0) > 0.1
