"""Frame conversions NED/FRD <-> NWU/FLU: round trips and rotation semantics (hypothesis).

Budget: ~2 s.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle import frames

T = np.diag([1.0, -1.0, -1.0])
finite = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.5, 1.5, allow_nan=False)  # away from gimbal lock
euler = st.tuples(angle, pitch, angle).map(np.array)


@settings(max_examples=200, deadline=None)
@given(vec3)
def test_vector_conversions_round_trip(v):
    np.testing.assert_array_equal(frames.vec_nwu_to_ned(frames.vec_ned_to_nwu(v)), v)
    np.testing.assert_array_equal(frames.rates_flu_to_frd(frames.rates_frd_to_flu(v)), v)
    # north stays north, east is minus west, down is minus up
    n = frames.vec_ned_to_nwu(v)
    assert (n[0], n[1], n[2]) == (v[0], -v[1], -v[2])


@settings(max_examples=200, deadline=None)
@given(euler)
def test_euler_conversion_round_trips_and_preserves_the_rotation(e_ned):
    e_nwu = frames.euler_ned_to_nwu(e_ned)
    np.testing.assert_allclose(frames.euler_nwu_to_ned(e_nwu), e_ned)
    r_ned = frames.rotation_zyx(*e_ned)
    r_nwu = frames.rotation_zyx(*e_nwu)
    # The same physical attitude: R_nwu_flu = T R_ned_frd T.
    np.testing.assert_allclose(r_nwu, T @ r_ned @ T, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(euler, vec3)
def test_rotating_then_converting_equals_converting_then_rotating(e_ned, v_frd):
    """A body vector mapped to the world gives the same physical vector in both frame pairs."""
    world_ned = frames.rotation_zyx(*e_ned) @ v_frd
    world_nwu = frames.rotation_zyx(*frames.euler_ned_to_nwu(e_ned)) @ frames.rates_frd_to_flu(
        v_frd)
    np.testing.assert_allclose(frames.vec_ned_to_nwu(world_ned), world_nwu, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(euler)
def test_euler_from_rotation_inverts_rotation_zyx(e):
    back = frames.euler_zyx_from_rotation(frames.rotation_zyx(*e))
    np.testing.assert_allclose(frames.rotation_zyx(*back), frames.rotation_zyx(*e), atol=1e-12)
    np.testing.assert_allclose(back[1], e[1], atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(angle)
def test_yaw_sign_and_heading(yaw_ned):
    """NED yaw is clockwise from north: the nose points (cos, sin) in (north, east)."""
    nose_ned = frames.rotation_zyx(0.0, 0.0, yaw_ned)[:, 0]
    np.testing.assert_allclose(nose_ned, [math.cos(yaw_ned), math.sin(yaw_ned), 0.0], atol=1e-12)
    yaw_nwu = frames.yaw_ned_to_nwu(yaw_ned)
    nose_nwu = frames.rotation_zyx(0.0, 0.0, yaw_nwu)[:, 0]
    np.testing.assert_allclose(nose_nwu, frames.vec_ned_to_nwu(nose_ned), atol=1e-12)
    assert frames.yaw_nwu_to_ned(yaw_nwu) == yaw_ned


def test_named_cases():
    # Yaw 90 deg NED = facing east = yaw -90 deg in NWU (east is -west).
    np.testing.assert_allclose(frames.euler_ned_to_nwu([0.0, 0.0, math.pi / 2]),
                               [0.0, 0.0, -math.pi / 2])
    # Pitch up (nose up) is positive in NED/FRD and negative about FLU's left-pointing y axis.
    r = frames.rotation_zyx(*frames.euler_ned_to_nwu([0.0, 0.2, 0.0]))
    assert r[2, 0] > 0.0  # nose (body x) has a positive up component in NWU
    # Positive FRD yaw rate (clockwise from above) is negative about FLU's up axis.
    np.testing.assert_allclose(frames.rates_frd_to_flu([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
