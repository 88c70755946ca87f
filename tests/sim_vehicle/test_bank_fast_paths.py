"""The bank's low-overhead paths equal the plain formulas they replace (pure logic, hypothesis).

- ``Rk4`` (reused stage buffers) equals ``rk4_step`` bit for bit;
- ``Allocator.allocate`` equals the earlier formulation (np.outer, np.where, written out again
  here as the oracle) to 1e-12 relative, saturation flags identical;
- ``VehicleBank.step`` skipping the work of a bank at rest gives bit-identical states, timers
  and controller memory to computing every step, through arming, a flight, a landing and a
  disarm. Budget ~3 s.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle.control.allocation import Allocator
from sim_vehicle.core import Target, VehicleBank
from sim_vehicle.dynamics.integrator import Rk4, rk4_step
from sim_vehicle.dynamics.model import QuadModel
from sim_vehicle.dynamics.propeller import mixer_matrix
from sim_vehicle.params import load_airframe

P = load_airframe()
MODEL = QuadModel(P)
ALLOC = Allocator(P.k_f_n_s2, P.k_tau_n_m_s2, P.omega_min_rad_s, P.omega_max_rad_s)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 20), st.integers(0, 2**32 - 1), st.floats(1e-4, 1e-2))
def test_rk4_with_buffers_equals_the_plain_formula_bit_for_bit(count, seed, dt_s):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(count, 17))
    cmd = rng.uniform(0.0, P.omega_max_rad_s, size=(count, 4))
    plain = rk4_step(lambda s: MODEL.derivative(s, cmd), x, dt_s)
    rk4 = Rk4(x.shape)
    for _ in range(2):  # reused buffers do not leak between calls
        fast = rk4.step(lambda s, out: MODEL.derivative_into(s, cmd, out), x, dt_s)
        assert np.array_equal(fast, plain)


def _allocate_reference(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The allocation as first written (outer products, nested where), the oracle."""
    k_f = P.k_f_n_s2
    b = np.linalg.inv(mixer_matrix(k_f, P.k_tau_n_m_s2) / k_f)
    f_min, f_max = k_f * P.omega_min_rad_s**2, k_f * P.omega_max_rad_s**2
    span = f_max - f_min
    d = np.outer(u[:, 1], b[:, 1]) + np.outer(u[:, 2], b[:, 2])
    d_lo, d_hi = d.min(axis=1), d.max(axis=1)
    spread = d_hi - d_lo
    rp_scale = np.where(spread > span, span / np.maximum(spread, 1e-300), 1.0)
    d, d_lo, d_hi = d * rp_scale[:, None], d_lo * rp_scale, d_hi * rp_scale
    c_wanted = u[:, 0] * b[0, 0]
    c = np.minimum(np.maximum(c_wanted, f_min - d_lo), f_max - d_hi)
    base = c[:, None] + d
    y = np.outer(u[:, 3], b[:, 3])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        room = np.where(y > 0.0, (f_max - base) / y,
                        np.where(y < 0.0, (f_min - base) / y, np.inf))
    yaw_scale = np.clip(room.min(axis=1), 0.0, 1.0)
    f = np.clip(base + y * yaw_scale[:, None], f_min, f_max)
    saturated = (rp_scale < 1.0) | (c != c_wanted) | (yaw_scale < 1.0)
    return np.sqrt(f / k_f), saturated


demand = st.tuples(st.floats(0.0, 40.0), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0),
                   st.floats(-2.0, 2.0) | st.just(0.0))


@settings(max_examples=300, deadline=None)
@given(st.lists(demand, min_size=1, max_size=16))
def test_allocator_equals_its_reference_formulation(rows):
    u = np.array(rows, dtype=float)
    want_omega, want_sat = _allocate_reference(u)
    got = ALLOC.allocate(u)
    np.testing.assert_allclose(got.omega_cmd_rad_s, want_omega, rtol=1e-12, atol=0.0)
    assert np.array_equal(got.saturated, want_sat)


def _fly(skip_at_rest: bool) -> np.ndarray:
    bank = VehicleBank(P, np.array([[0.0, 0, 0], [5, 0, 0], [0, 5, 0]]))
    if not skip_at_rest:
        bank.at_rest = lambda: False  # type: ignore[method-assign]
    rows, skipped = [], 0
    for k in range(1200):
        if k == 200:
            bank.set_armed(1, True)
            bank.set_target(1, Target(pos_ned_m=np.array([5.0, 0, -2])))
        if k == 500:
            bank.set_target(1, Target(pos_ned_m=np.array([5.0, 0, 0.5])))  # into the ground
        if k == 900:
            bank.set_armed(1, False)
        skipped += bank.at_rest()
        bank.step(0.01)
        c = bank.controller
        rows.append(np.hstack([bank.t_s, bank.state.data.ravel(), bank.acc_m_s2.ravel(),
                               c.vel_integral.ravel(), c.rate_integral.ravel(), c.yaw_sp_rad,
                               bank.omega_cmd_rad_s.ravel(), bank.resting]))
    if skip_at_rest:  # the skip happened before arming and again after the disarm
        assert 400 < skipped < 600, skipped
    return np.array(rows)


def test_a_bank_at_rest_skips_its_work_with_identical_results():
    fast, full = _fly(True), _fly(False)
    assert np.array_equal(fast, full)
    assert np.ptp(full[:, 1 + 17 + 2]) > 1.9  # vehicle 1 really climbed ~2 m (NWU z)
