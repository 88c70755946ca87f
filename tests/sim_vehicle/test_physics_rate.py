"""The 250 Hz physics rate (4 ms steps as PX4 SITL's Gazebo and jMAVSim; the default, see
sim_vehicle/core.py) against an exact integration of eq.10, over a closed-loop manoeuvre
flown by the bank's own cascade.

The oracle is ``eq10_rhs`` of test_dynamics_oracle.py (eq.1/6/10 written again from the paper;
nothing of sim_vehicle's model), integrated by DOP853 at rtol = atol = 1e-12 over each 4 ms
control period with the motor command the bank held in that period. The replay is open loop:
an attitude error integrates twice into position, so its drift is an upper bound on what the
step size costs in position. Measured (this manoeuvre, 10 s): 4.34 mm at 250 Hz, 0.254 mm at
500 Hz (ratio 17.1, RK4's 2^4); the two rates flown closed-loop differ by 0.002 mm.

Budget: ~25 s (two replays of 2500 segments).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from test_dynamics_oracle import W_HOVER, eq10_rhs

from sim_vehicle.autopilot.runner import Rates
from sim_vehicle.core import Target, VehicleBank
from sim_vehicle.params import load_airframe

CONTROL_HZ = 250.0
DURATION_S = 10.0
ALTITUDE_M = 100.0  # far above the ground: the oracle has no ground contact
# (time s, NED position target): hold, climb 5 m, transit 10.8 m, descend 3 m.
PLAN = ((0.0, (0.0, 0.0, -100.0)), (0.5, (0.0, 0.0, -105.0)), (3.5, (10.0, 4.0, -105.0)),
        (7.0, (10.0, 4.0, -102.0)))
MAX_DRIFT_250_M = 5e-3  # measured 4.34e-3 m (open-loop replay, see above)
MAX_CLOSED_LOOP_DIFF_M = 1e-5  # measured 2e-6 m between 250 and 500 Hz


def fly(physics_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Initial state, the motor command of each control period, the state after each."""
    bank = VehicleBank(load_airframe(), np.zeros((1, 3)), physics_hz=physics_hz,
                       control_hz=CONTROL_HZ)
    bank.state.data[0, 2] = ALTITUDE_M  # NWU z up
    bank.state.data[0, 12:16] = W_HOVER
    bank.resting[:] = False
    bank.set_armed(0, True)
    y0 = bank.state.data[0].copy()
    plan = {round(t_s * CONTROL_HZ): pos for t_s, pos in PLAN}
    commands, states = [], []
    for k in range(round(DURATION_S * CONTROL_HZ)):
        if k in plan:
            bank.set_target(0, Target(pos_ned_m=np.array(plan[k])))
        bank.step(1.0 / CONTROL_HZ)
        commands.append(bank.omega_cmd_rad_s[0].copy())
        states.append(bank.state.data[0].copy())
    return y0, np.array(commands), np.array(states)


def replay(y0: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """The oracle fed the same piecewise-constant commands (open loop)."""
    y, out = y0.copy(), []
    for w_cmd in commands:
        y = solve_ivp(lambda _t, s, c=w_cmd: eq10_rhs(s, c, False), (0.0, 1.0 / CONTROL_HZ), y,
                      method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        out.append(y)
    return np.array(out)


def test_250_hz_physics_stays_within_millimetres_of_eq10_over_a_10_s_manoeuvre():
    assert Rates().physics_hz == VehicleBank(load_airframe(), np.zeros(3)).physics_hz == 250.0
    y0, cmd_250, x_250 = fly(250.0)
    _, cmd_500, x_500 = fly(500.0)
    # The manoeuvre is not trivial: it travels on every axis and tilts far.
    assert (np.ptp(x_250[:, 0:3], axis=0) > 3.9).all()
    assert np.abs(x_250[:, 6:8]).max() > 0.5
    drift_250 = np.linalg.norm(x_250[:, 0:3] - replay(y0, cmd_250)[:, 0:3], axis=1).max()
    drift_500 = np.linalg.norm(x_500[:, 0:3] - replay(y0, cmd_500)[:, 0:3], axis=1).max()
    assert drift_250 <= MAX_DRIFT_250_M, drift_250
    # The difference is RK4's truncation error (order 4), not a model error, which would
    # not shrink with the step: halving it divides the drift by about 2^4 (measured 17.1).
    assert 14.0 <= drift_250 / drift_500 <= 20.0, (drift_250, drift_500)
    closed_loop = np.linalg.norm(x_250[:, 0:3] - x_500[:, 0:3], axis=1).max()
    assert closed_loop <= MAX_CLOSED_LOOP_DIFF_M, closed_loop
