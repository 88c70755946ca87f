"""Dynamics: eq.1 / eq.6, analytic oracles, ground contact (eq.10 vs an independent
model and solve_ivp: test_dynamics_oracle.py).

Budget: ~3 s.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sim_vehicle.dynamics.ground import apply_ground_contact
from sim_vehicle.dynamics.integrator import rk4_step
from sim_vehicle.dynamics.model import QuadModel
from sim_vehicle.dynamics.propeller import (
    MOTOR_POSITION_FLU_UNIT,
    MOTOR_SPIN_CCW,
    mix,
    mixer_matrix,
    rotor_forces,
)
from sim_vehicle.dynamics.state import QuadState, StateIndex
from sim_vehicle.params import load_airframe

PARAMS = load_airframe()
DT = 1.0 / 500.0


def _run(model: QuadModel, x: np.ndarray, cmd: np.ndarray, seconds: float) -> np.ndarray:
    for _ in range(round(seconds / DT)):
        x = rk4_step(lambda s: model.derivative(s, cmd), x, DT)
    return x


def test_eq1_thrust_and_torque_are_quadratic_in_speed():
    f, tau = rotor_forces(np.array([0.0, 100.0, 200.0, 1100.0]), PARAMS.k_f_n_s2,
                          PARAMS.k_tau_n_m_s2)
    np.testing.assert_allclose(f, PARAMS.k_f_n_s2 * np.array([0.0, 1e4, 4e4, 1.21e6]))
    np.testing.assert_allclose(tau[1:] / f[1:], PARAMS.k_tau_n_m_s2 / PARAMS.k_f_n_s2)


def test_eq6_signs_match_the_physical_motor_layout():
    """l*U2, l*U3, U4 equal the torque sum_i r_i x (0, 0, f_i) - s_i tau_i e_z (FLU, CCW = +)."""
    rng = np.random.default_rng(1)
    arm = PARAMS.arm_length_m
    for _ in range(20):
        f = rng.uniform(0.0, 7.0, 4)
        tau = rng.uniform(0.0, 0.4, 4)
        u = mix(f, tau)
        torque = np.zeros(3)
        for i in range(4):
            torque += np.cross(arm * MOTOR_POSITION_FLU_UNIT[i], [0.0, 0.0, f[i]])
            torque[2] += -MOTOR_SPIN_CCW[i] * tau[i]  # reaction opposes the rotor's spin
        np.testing.assert_allclose([u[0], arm * u[1], arm * u[2], u[3]],
                                   [f.sum(), *torque], atol=1e-12)


def test_mixer_matrix_is_eq6_of_eq1():
    w = np.array([[500.0, 600.0, 700.0, 800.0]])
    f, tau = rotor_forces(w, PARAMS.k_f_n_s2, PARAMS.k_tau_n_m_s2)
    np.testing.assert_allclose(np.square(w) @ mixer_matrix(PARAMS.k_f_n_s2,
                                                           PARAMS.k_tau_n_m_s2).T, mix(f, tau))


def test_hover_needs_u1_equal_weight_and_stays_put():
    model = QuadModel(PARAMS)
    s = QuadState.zeros(1)
    s.pos[:] = [1.0, 2.0, 10.0]
    s.omega[:] = PARAMS.hover_omega_rad_s
    u = model.inputs(s.omega)
    np.testing.assert_allclose(u[0], [PARAMS.mass_kg * PARAMS.gravity_m_s2, 0, 0, 0], atol=1e-12)
    x = _run(model, s.data.copy(), s.omega.copy(), 2.0)
    np.testing.assert_allclose(QuadState(x).pos, [[1.0, 2.0, 10.0]], atol=1e-9)
    np.testing.assert_allclose(QuadState(x).vel, 0.0, atol=1e-9)
    # 1 % less thrust and it sinks, as z'' = U1/m - g says.
    s.omega[:] = PARAMS.hover_omega_rad_s * np.sqrt(0.99)
    x = _run(model, s.data.copy(), s.omega.copy(), 1.0)
    np.testing.assert_allclose(QuadState(x).pos[0, 2], 10.0 - 0.5 * 0.01 * 9.81, atol=1e-9)


def test_pure_yaw_torque_only_changes_yaw():
    model = QuadModel(PARAMS)
    u4 = 0.05  # N m
    a_f = mixer_matrix(PARAMS.k_f_n_s2, PARAMS.k_tau_n_m_s2)
    w2 = np.linalg.solve(a_f, [PARAMS.mass_kg * PARAMS.gravity_m_s2, 0.0, 0.0, u4])
    s = QuadState.zeros(1)
    s.pos[:] = [0.0, 0.0, 5.0]
    s.omega[:] = np.sqrt(w2)
    x = QuadState(_run(model, s.data.copy(), s.omega.copy(), 2.0))
    np.testing.assert_allclose(x.att[0, 2], 0.5 * u4 / PARAMS.inertia_kg_m2[2] * 4.0, rtol=1e-9)
    np.testing.assert_allclose(x.att_rate[0, 2], u4 / PARAMS.inertia_kg_m2[2] * 2.0, rtol=1e-9)
    np.testing.assert_allclose(x.att[0, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(x.pos, [[0.0, 0.0, 5.0]], atol=1e-9)
    np.testing.assert_allclose(x.vel, 0.0, atol=1e-9)


def test_free_fall_with_motors_off():
    model = QuadModel(PARAMS)
    s = QuadState.zeros(1)
    s.pos[:] = [3.0, -1.0, 100.0]
    s.vel[:] = [1.0, 0.0, 0.0]
    s.att[:] = [0.1, 0.2, 0.3]
    x = QuadState(_run(model, s.data.copy(), np.zeros((1, 4)), 2.0))
    np.testing.assert_allclose(x.pos, [[5.0, -1.0, 100.0 - 0.5 * 9.81 * 4.0]], atol=1e-9)
    np.testing.assert_allclose(x.vel, [[1.0, 0.0, -9.81 * 2.0]], atol=1e-9)
    np.testing.assert_allclose(x.att, [[0.1, 0.2, 0.3]], atol=1e-12)
    assert x.energy[0] == 0.0


def test_motor_lag_is_first_order_and_energy_is_integral_of_k_tau_w3():
    model = QuadModel(PARAMS)
    s = QuadState.zeros(1)
    s.pos[:] = [0.0, 0.0, 1e3]
    cmd = np.full((1, 4), 800.0)
    tc = PARAMS.motor_time_constant_s
    x = QuadState(_run(model, s.data.copy(), cmd, 5 * tc))
    np.testing.assert_allclose(x.omega, 800.0 * (1 - np.exp(-5.0)), rtol=1e-6)
    # Energy of w(t) = W (1 - e^{-t/T}): integral of 4 k_tau w^3 over [0, t], in closed form.
    t, w = 5 * tc, 800.0
    e = np.exp(-t / tc)
    integral = w**3 * (t - 3 * tc * (1 - e) + 1.5 * tc * (1 - e**2) - tc / 3 * (1 - e**3))
    # RK4 truncation at dt / T = 0.1 is ~2e-7 relative here.
    np.testing.assert_allclose(x.energy, 4 * PARAMS.k_tau_n_m_s2 * integral, rtol=1e-6)


def test_gyroscopic_term_is_minus_omega_cross_rotor_momentum():
    params = dataclasses.replace(PARAMS, gyroscopic=True)
    on, off = QuadModel(params), QuadModel(PARAMS)
    s = QuadState.zeros(1)
    s.att_rate[:] = [0.7, -0.4, 0.2]
    s.omega[:] = [900.0, 850.0, 600.0, 700.0]
    cmd = s.omega.copy()
    rates = StateIndex.ATT_RATE
    extra = on.derivative(s.data, cmd)[0, rates] - off.derivative(s.data, cmd)[0, rates]
    h = np.array([0.0, 0.0, params.rotor_inertia_kg_m2 * (MOTOR_SPIN_CCW @ s.omega[0])])
    torque = -np.cross(s.att_rate[0], h)
    np.testing.assert_allclose(extra, torque / np.array(params.inertia_kg_m2), rtol=1e-12)


def test_batched_rows_equal_single_vehicle_runs():
    model = QuadModel(PARAMS)
    rng = np.random.default_rng(7)
    k = 5
    s = QuadState.zeros(k)
    s.pos[:] = rng.uniform(-5, 5, (k, 3)) + np.array([0.0, 0.0, 50.0])
    s.att[:] = rng.uniform(-0.3, 0.3, (k, 3))
    s.omega[:] = rng.uniform(600, 900, (k, 4))
    cmd = rng.uniform(600, 900, (k, 4))
    batched = _run(model, s.data.copy(), cmd, 0.2)
    for i in range(k):
        single = _run(model, s.data[i:i + 1].copy(), cmd[i:i + 1], 0.2)
        np.testing.assert_allclose(batched[i], single[0], rtol=1e-13, atol=1e-13)


def test_ground_holds_a_falling_vehicle_and_reports_resting():
    model = QuadModel(PARAMS)
    s = QuadState.zeros(2)
    s.pos[:] = [[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]]  # second one's ground is at z = 2
    s.att[:] = [0.2, -0.1, 0.5]
    ground = np.array([0.0, 2.0])
    x = s.data.copy()
    lowest = np.inf * np.ones(2)
    resting = np.zeros(2, dtype=bool)
    idle = np.full((2, 4), PARAMS.omega_min_rad_s)
    for _ in range(round(2.0 / DT)):
        x_new = rk4_step(lambda st: model.derivative(st, idle), x, DT)
        resting = apply_ground_contact(x_new, x, ground, model)
        x = x_new
        lowest = np.minimum(lowest, QuadState(x).pos[:, StateIndex.Z] - ground)
    st = QuadState(x)
    assert resting.all()
    assert lowest.min() >= 0.0
    np.testing.assert_allclose(st.pos[:, 2], ground)
    np.testing.assert_allclose(st.vel, 0.0)
    np.testing.assert_allclose(st.att[:, :2], 0.0)  # the gear levels it
    np.testing.assert_allclose(st.att[:, 2], 0.5)  # yaw kept


def test_ground_lets_go_when_thrust_exceeds_weight():
    model = QuadModel(PARAMS)
    s = QuadState.zeros(1)
    s.omega[:] = PARAMS.hover_omega_rad_s * 1.1
    x = rk4_step(lambda st: model.derivative(st, s.omega.copy()), s.data, DT)
    resting = apply_ground_contact(x, s.data, np.zeros(1), model)
    assert not resting[0]
    assert QuadState(x).pos[0, StateIndex.Z] > 0.0
