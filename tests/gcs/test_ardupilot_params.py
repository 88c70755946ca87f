"""PARAM_VALUE / PARAM_SET encodings of the autopilot profiles, as property tests written from
the MAVLink parameter protocol (mavlink.io "Parameter Protocol", "Parameter Encoding"):

- Bytewise (PX4, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): the integer's little-endian
  bytes are copied into the low bytes of the float field (the rest zero), so a reader
  reinterprets the float's memory.
- C cast (ArduPilot, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST): the float field holds the
  value converted to float32 (``(float)value``); exact up to 2^24.

The oracle below builds the expected four bytes with int.to_bytes and reads them with
numpy's float32, sharing nothing with gcs.link.autopilots.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.link.autopilots import PX4Profile
from gcs.link.autopilots.ardupilot import ArduPilotCopterProfile
from gcs.link.mavlink_env import mavlink

PX4 = PX4Profile()
ARDUPILOT = ArduPilotCopterProfile()
# MAV_PARAM_TYPE -> (bytes, signed)
INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: (1, False), mavlink.MAV_PARAM_TYPE_INT8: (1, True),
    mavlink.MAV_PARAM_TYPE_UINT16: (2, False), mavlink.MAV_PARAM_TYPE_INT16: (2, True),
    mavlink.MAV_PARAM_TYPE_UINT32: (4, False), mavlink.MAV_PARAM_TYPE_INT32: (4, True),
}
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


def int_range(param_type: int) -> tuple[int, int]:
    n, signed = INT_TYPES[param_type]
    return (-(1 << (8 * n - 1)), (1 << (8 * n - 1)) - 1) if signed else (0, (1 << (8 * n)) - 1)


def float32_bytes(x: float) -> bytes:
    return np.array([x], dtype="<f4").tobytes()


def float32_of(raw: bytes) -> float:
    return float(np.frombuffer(raw, dtype="<f4")[0])


def signalling_nan(raw: bytes) -> bool:
    b = int.from_bytes(raw, "little")
    exponent, mantissa = (b >> 23) & 0xFF, b & 0x7FFFFF
    return exponent == 0xFF and mantissa != 0 and not mantissa >> 22


@st.composite
def typed_ints(draw):
    param_type = draw(st.sampled_from(sorted(INT_TYPES)))
    lo, hi = int_range(param_type)
    return param_type, draw(st.integers(lo, hi))


@settings(max_examples=400, deadline=None, derandomize=True)
@given(typed_ints())
def test_bytewise_puts_the_integer_bytes_in_the_low_bytes(case):
    param_type, value = case
    n, signed = INT_TYPES[param_type]
    raw = value.to_bytes(n, "little", signed=signed) + b"\0" * (4 - n)
    if signalling_nan(raw):  # only 32-bit values can form one
        with pytest.raises(ValueError, match="signalling NaN"):
            PX4.encode_param(value, param_type)
        return
    wire = PX4.encode_param(value, param_type)
    assert float32_bytes(wire) == raw
    assert PX4.decode_param(wire, param_type) == value


@settings(max_examples=300, deadline=None, derandomize=True)
@given(param_type=st.sampled_from(sorted(INT_TYPES)), raw=st.binary(min_size=4, max_size=4))
def test_bytewise_decode_reads_the_low_bytes_of_any_float(param_type, raw):
    """A vehicle may leave the high bytes of a small type non-zero: only the low ones count."""
    if signalling_nan(raw):
        return  # no Python float holds it (see the encoder's refusal)
    n, signed = INT_TYPES[param_type]
    wire = float32_of(raw)
    assert PX4.decode_param(wire, param_type) == int.from_bytes(raw[:n], "little", signed=signed)


def test_bytewise_known_values():
    i32 = mavlink.MAV_PARAM_TYPE_INT32
    assert PX4.encode_param(0, i32) == 0.0
    assert float32_bytes(PX4.encode_param(1, i32)) == b"\x01\0\0\0"  # a denormal, not 1.0
    assert PX4.encode_param(1, i32) == pytest.approx(1.401298464324817e-45)
    assert PX4.decode_param(PX4.encode_param(-1, i32), i32) == -1  # 0xFFFFFFFF: a quiet NaN
    assert float32_bytes(PX4.encode_param(-2, mavlink.MAV_PARAM_TYPE_INT8)) == b"\xfe\0\0\0"
    with pytest.raises(ValueError, match="signalling NaN"):
        PX4.encode_param(0x7F800001, i32)  # changed by a float32 -> double conversion
    with pytest.raises(ValueError, match="not an integer"):
        PX4.encode_param(1.5, i32)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(x=st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_real32_is_carried_as_is_by_both(x):
    for profile in (PX4, ARDUPILOT):
        wire = profile.encode_param(x, REAL32)
        assert float32_bytes(wire) == float32_bytes(x)
        assert profile.decode_param(wire, REAL32) == x


@settings(max_examples=400, deadline=None, derandomize=True)
@given(typed_ints())
def test_c_cast_holds_the_value_as_float32(case):
    param_type, value = case
    wire = ARDUPILOT.encode_param(value, param_type)
    expected = float32_bytes(float(np.float32(value)))  # (float)value, round to nearest
    assert float32_bytes(wire) == expected
    decoded = ARDUPILOT.decode_param(float32_of(float32_bytes(wire)), param_type)
    if abs(value) <= 1 << 24:
        assert decoded == value  # every integer up to 2^24 is exact in float32
    else:
        assert decoded == float(np.float32(value))  # what ArduPilot itself would hold
        assert abs(decoded - value) <= abs(value) * 2.0**-24


def test_c_cast_known_values_and_refusals():
    i32 = mavlink.MAV_PARAM_TYPE_INT32
    assert ARDUPILOT.encode_param(5, mavlink.MAV_PARAM_TYPE_INT8) == 5.0  # FS_GCS_ENABLE 5
    assert ARDUPILOT.encode_param(-1, i32) == -1.0
    on_wire = float32_of(float32_bytes(ARDUPILOT.encode_param(16777217, i32)))
    assert ARDUPILOT.decode_param(on_wire, i32) == 16777216.0  # 2^24 + 1 is not a float32
    with pytest.raises(ValueError, match="not an integer"):
        ARDUPILOT.encode_param(2.5, mavlink.MAV_PARAM_TYPE_INT8)
