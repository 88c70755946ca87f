"""Inverse mixer with saturation, and the sqrt-shaped position law (pure logic, hypothesis).

Budget: ~2 s.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle.control.allocation import Allocator
from sim_vehicle.control.position import sqrt_shaped
from sim_vehicle.dynamics.model import QuadModel
from sim_vehicle.params import load_airframe

P = load_airframe()
MODEL = QuadModel(P)
ALLOC = Allocator(P.k_f_n_s2, P.k_tau_n_m_s2, P.omega_min_rad_s, P.omega_max_rad_s)
WEIGHT = P.mass_kg * P.gravity_m_s2

u_any = st.tuples(st.floats(0.0, 40.0), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0),
                  st.floats(-2.0, 2.0)).map(lambda t: np.array([t]))


@settings(max_examples=300, deadline=None)
@given(u_any)
def test_commands_always_within_motor_limits(u):
    out = ALLOC.allocate(u)
    assert out.omega_cmd_rad_s.min() >= P.omega_min_rad_s - 1e-9
    assert out.omega_cmd_rad_s.max() <= P.omega_max_rad_s + 1e-9


@settings(max_examples=300, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.05, 0.05))
def test_feasible_demands_are_met_exactly(u2, u3, u4):
    u = np.array([[WEIGHT, u2, u3, u4]])
    out = ALLOC.allocate(u)
    assert not out.saturated[0]
    np.testing.assert_allclose(MODEL.inputs(out.omega_cmd_rad_s), u, atol=1e-9)


def test_yaw_gives_way_before_roll_and_thrust():
    u = np.array([[WEIGHT, 3.0, 0.0, 5.0]])  # a yaw demand far beyond the motors
    out = ALLOC.allocate(u)
    got = MODEL.inputs(out.omega_cmd_rad_s)[0]
    assert out.saturated[0]
    np.testing.assert_allclose(got[:3], u[0, :3], atol=1e-9)  # thrust and roll kept
    assert 0.0 < got[3] < 5.0  # yaw got what was left


def test_roll_pitch_beyond_the_motor_range_is_scaled_not_clipped():
    u = np.array([[WEIGHT, 40.0, 20.0, 0.0]])
    got = MODEL.inputs(ALLOC.allocate(u).omega_cmd_rad_s)[0]
    assert abs(got[1] / got[2] - 2.0) < 1e-9  # direction kept
    assert got[1] < 40.0


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 100.0), st.floats(0.5, 5.0), st.floats(0.5, 10.0))
def test_sqrt_law_is_continuous_monotone_and_brakeable(err, k, a):
    e = np.array([err, err + 1e-6])
    v = sqrt_shaped(e, k, a)
    assert v[1] >= v[0]
    assert v[1] - v[0] <= k * 1e-6 * (1 + 1e-6) + 1e-12  # slope never above k: continuous
    assert v[0] <= k * err + 1e-12
    # Speed from which the remaining distance suffices to stop at deceleration a.
    assert v[0] ** 2 <= 2 * a * err + 1e-9
