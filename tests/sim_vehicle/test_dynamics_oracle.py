"""Independent oracle for eq.10: the paper's model written again here, integrated by solve_ivp.

Nothing of sim_vehicle's model is imported (no derivative, mixer, allocation or frames); the
airframe numbers are read from the TOML file directly. The oracle is eq.1 (f = k_f w^2,
tau = k_tau w^2), eq.6 as printed, eq.10 as printed (z up: NWU world, FLU body, as
docs/sim_vehicle_dynamics.md says the dynamics are written), the motor lag w' = (w_cmd - w)/T_m
and the rotor energy E' = sum k_tau w^3 (the documented additions), and, as an option, the
propeller gyroscopic torque -w x h with h = J_r (w1 + w2 - w3 - w4) e_z (motors 1, 2 CCW).

What runs is the bank's own physics step (``VehicleBank.physics_step``: RK4 at 500 Hz, then
ground contact, with the ground 100 m below), fed piecewise-constant motor commands drawn by
hypothesis. The reference is DOP853 at rtol = atol = 1e-12, restarted at every command change.

Tolerance, cause and size: the only expected difference is RK4's truncation error at
dt = 2 ms. Each example measures it by step halving: RK4 is order 4, so the error of the
dt run is (x_dt - x_dt/2) * 16/15 (Richardson). Measured on 12 random 2.5 s runs
(/tmp/oracle_meas2.py in the report of issue 17): |x_dt - oracle| / that estimate = 1.00 on
every field, e(dt) / e(dt/2) = 16.5-16.7, and the errors themselves were <= 6.8e-7 (m, m/s,
rad, rad/s) and <= 4.1e-6 rad/s on motor speeds (~800 rad/s). The assertions: the error to
the oracle is at most 1.2x the step-halving estimate plus the reference's own floor
(DOP853 at rtol = atol = 1e-12: 1e-9), and below 1e-5 absolute. A model error (a sign, a
swapped inertia, a mis-wired motor) does not shrink with dt and fails the first assertion by
orders of magnitude.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from sim_vehicle.core import VehicleBank
from sim_vehicle.dynamics.state import StateIndex as S
from sim_vehicle.params import load_airframe

AIRFRAME_TOML = Path(__file__).resolve().parents[2] / "sim_vehicle" / "airframe_450.toml"
RAW = tomllib.loads(AIRFRAME_TOML.read_text())
M = RAW["airframe"]["mass_kg"]
L = RAW["airframe"]["arm_length_m"]
IX, IY, IZ = RAW["airframe"]["inertia_kg_m2"]
G = RAW["airframe"]["gravity_m_s2"]
KF = RAW["propeller"]["k_f_n_s2"]
KT = RAW["propeller"]["k_tau_n_m_s2"]
TM = RAW["propeller"]["motor_time_constant_s"]
JR = RAW["propeller"]["rotor_inertia_kg_m2"]
W_HOVER = math.sqrt(M * G / (4.0 * KF))

DT_S = 1.0 / 500.0
SEGMENT_S = 0.1  # motor commands change every 0.1 s
ALTITUDE_M = 100.0  # start this far above the ground: no contact (free fall for 2 s is 20 m)
RICHARDSON_MARGIN = 1.2  # error / step-halving estimate measured 1.00
REF_FLOOR = 1e-9  # DOP853 at 1e-12 over ~100 m, ~800 rad/s
ABS_CAP = 1e-5  # errors measured <= 6.8e-7 (4.1e-6 on ~800 rad/s motor speeds)


def eq10_rhs(y: np.ndarray, w_cmd: np.ndarray, gyroscopic: bool) -> np.ndarray:
    """The paper's model. y = [x y z, vx vy vz, phi theta psi, phi' theta' psi', w1..w4, E]."""
    phi, theta, psi = y[6:9]
    dphi, dtheta, dpsi = y[9:12]
    w = y[12:16]
    f = KF * w**2  # eq.1
    tau = KT * w**2
    r2 = math.sqrt(2.0) / 2.0  # eq.6
    u1 = f[0] + f[1] + f[2] + f[3]
    u2 = r2 * (-f[0] + f[1] - f[2] + f[3])
    u3 = r2 * (-f[0] + f[1] + f[2] - f[3])
    u4 = -tau[0] - tau[1] + tau[2] + tau[3]
    ddphi = (L * u2 + dtheta * dpsi * (IY - IZ)) / IX  # eq.10
    ddtheta = (L * u3 + dphi * dpsi * (IZ - IX)) / IY
    ddpsi = (u4 + dphi * dtheta * (IX - IY)) / IZ
    if gyroscopic:  # -omega x (0, 0, h), omega ~ Euler rates (eq.9)
        h = JR * (w[0] + w[1] - w[2] - w[3])
        ddphi += -dtheta * h / IX
        ddtheta += dphi * h / IY
    return np.array([
        y[3], y[4], y[5],
        (math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi)) * u1 / M,
        (math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi)) * u1 / M,
        math.cos(phi) * math.cos(theta) * u1 / M - G,
        dphi, dtheta, dpsi,
        ddphi, ddtheta, ddpsi,
        *((w_cmd - w) / TM),
        KT * float(np.sum(w**3)),
    ])


def oracle(y0: np.ndarray, commands: np.ndarray, gyroscopic: bool) -> np.ndarray:
    """solve_ivp over each constant-command segment; returns the states at segment ends."""
    out = []
    y = y0.copy()
    for k, w_cmd in enumerate(commands):
        sol = solve_ivp(lambda _t, s, c=w_cmd: eq10_rhs(s, c, gyroscopic),
                        (k * SEGMENT_S, (k + 1) * SEGMENT_S), y, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def bank_run(y0: np.ndarray, commands: np.ndarray, gyroscopic: bool,
             dt_s: float = DT_S) -> np.ndarray:
    """The code under test: the bank's RK4 physics step with the motor commands held."""
    params = dataclasses.replace(load_airframe(), gyroscopic=gyroscopic)
    bank = VehicleBank(params, np.zeros(3), physics_hz=1.0 / dt_s)
    bank.state.data = y0[None].copy()
    steps = round(SEGMENT_S / dt_s)
    out = []
    for w_cmd in commands:
        bank.omega_cmd_rad_s = w_cmd[None].copy()
        for _ in range(steps):
            bank.physics_step(dt_s)
        out.append(bank.state.data[0].copy())
    return np.array(out)


def initial_state(vel: list[float], att: list[float], rate: list[float],
                  omega_frac: float) -> np.ndarray:
    y0 = np.zeros(17)
    y0[0:3] = [0.0, 0.0, ALTITUDE_M]
    y0[3:6] = vel
    y0[6:9] = att
    y0[9:12] = rate
    y0[12:16] = omega_frac * W_HOVER
    return y0


FIELDS = (("pos", S.POS), ("vel", S.VEL), ("att", S.ATT), ("att_rate", S.ATT_RATE),
          ("omega", S.OMEGA), ("energy", slice(S.ENERGY, S.ENERGY + 1)))


def assert_matches_oracle(y0: np.ndarray, commands: np.ndarray, gyroscopic: bool) -> None:
    """The bank at 500 Hz equals the oracle up to its RK4 error, measured by step halving."""
    ref = oracle(y0, commands, gyroscopic)
    got = bank_run(y0, commands, gyroscopic)
    half = bank_run(y0, commands, gyroscopic, dt_s=DT_S / 2.0)
    for name, sl in FIELDS:
        err = np.abs(got[:, sl] - ref[:, sl]).max()
        rk4_err = np.abs(got[:, sl] - half[:, sl]).max() * 16.0 / 15.0
        scale = max(1.0, np.abs(ref[:, sl]).max()) if name == "energy" else 1.0
        assert err <= RICHARDSON_MARGIN * rk4_err + REF_FLOOR * scale, (name, err, rk4_err)
        assert err <= ABS_CAP * scale, (name, err)


small = st.floats(-0.3, 0.3, allow_nan=False)
# Per segment, each motor at hover +- 60 rad/s (about +-15 % thrust): enough differential
# thrust to reach large angles and rates within 2 s, not so much that eq.10's quadratic
# couplings blow up.
command_segments = st.lists(
    st.lists(st.floats(-60.0, 60.0, allow_nan=False), min_size=4, max_size=4),
    min_size=20, max_size=20)


@settings(max_examples=8, deadline=None)
@given(vel=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
       att=st.lists(small, min_size=3, max_size=3),
       rate=st.lists(small, min_size=3, max_size=3),
       omega_frac=st.floats(0.9, 1.1),
       deltas=command_segments,
       gyroscopic=st.booleans())
def test_bank_physics_matches_eq10_written_from_the_paper(vel, att, rate, omega_frac, deltas,
                                                          gyroscopic):
    """2 s of varied motor commands: the bank's trajectory equals the paper's model's."""
    y0 = initial_state(vel, att, rate, omega_frac)
    assert_matches_oracle(y0, W_HOVER + np.array(deltas), gyroscopic)


def _profile(n: int) -> np.ndarray:
    k = np.arange(n)[:, None]
    return W_HOVER + np.hstack([50 * np.sin(0.7 * k), 45 * np.cos(1.1 * k),
                                -40 * np.sin(0.5 * k + 1), 35 * np.cos(0.3 * k)])


Y0 = initial_state([1.0, 0.5, -0.2], [0.05, -0.03, 0.2], [0.5, -0.4, 0.6], 1.0)


@pytest.mark.parametrize("gyroscopic", [False, True])
def test_a_profile_with_large_angles_matches_and_is_non_trivial(gyroscopic):
    """A fixed profile that really rolls, pitches and yaws far (so eq.10's couplings matter)."""
    ref = oracle(Y0, _profile(20), gyroscopic)
    assert np.abs(ref[:, S.ATT]).max() > 1.0  # large angles and rates
    assert np.abs(ref[:, S.ATT_RATE]).max() > 1.0
    assert np.ptp(ref[:, S.POS], axis=0).min() > 0.5  # it moved on every axis
    assert_matches_oracle(Y0, _profile(20), gyroscopic)


@pytest.mark.parametrize("gyroscopic", [False, True])
def test_rk4_error_shrinks_as_dt_to_the_fourth(gyroscopic):
    """The difference to the oracle is truncation error: halving dt divides it by 2^4.

    A model error would not shrink with dt. Measured: e(4 ms) / e(2 ms) = 17.0-17.4 on every
    field of this profile; asserted within [14, 20].
    """
    ref = oracle(Y0, _profile(20), gyroscopic)[-1]
    coarse = bank_run(Y0, _profile(20), gyroscopic, dt_s=1.0 / 250.0)[-1]
    fine = bank_run(Y0, _profile(20), gyroscopic, dt_s=1.0 / 500.0)[-1]
    for name, sl in FIELDS[:5]:
        e_coarse = np.abs(coarse[sl] - ref[sl]).max()
        e_fine = np.abs(fine[sl] - ref[sl]).max()
        assert e_coarse < 1e-4, (name, e_coarse)
        assert 14.0 <= e_coarse / e_fine <= 20.0, (name, e_coarse, e_fine)
