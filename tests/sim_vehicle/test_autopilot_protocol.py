"""Unit tests of the protocol layer: PX4 mode encoding, setpoint decoding, parameters, geodesy,
telemetry scheduling, framing. Pure logic, no processes; budget < 3 s."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle.autopilot.geo import GeoOrigin, OriginError
from sim_vehicle.autopilot.mav import Codec, mavlink
from sim_vehicle.autopilot.messages import quaternion_wxyz, statustext_chunks
from sim_vehicle.autopilot.parameters import (
    ParamSetStatus,
    ParamStore,
    ParamType,
    decode_wire,
    encode_wire,
    param_specs,
)
from sim_vehicle.autopilot.ports import PortBases, PortError, default_ports, parse_peer_url
from sim_vehicle.autopilot.px4_modes import (
    ModeDecodeStatus,
    NavState,
    decode_do_set_mode,
    decode_set_mode_message,
    nav_state_from_custom_mode,
)
from sim_vehicle.autopilot.setpoints import Attitude, SetpointStatus, decode_local_ned
from sim_vehicle.autopilot.telemetry import LinkMode, TelemetryScheduler
from sim_vehicle.clock import ClockError, SimClock
from sim_vehicle.control.limits import ControlLimits
from sim_vehicle.frames import rotation_zyx

M = mavlink
LEVEL = Attitude(0.0, 0.0, 0.0)
ZERO = np.zeros(3)


# --- PX4 modes ------------------------------------------------------------------------------
def test_custom_mode_words_match_px4_encoding():
    assert NavState.OFFBOARD.custom_mode == 393216 == 6 << 16
    assert NavState.POSCTL.custom_mode == 3 << 16
    assert NavState.AUTO_LOITER.custom_mode == (4 << 16) | (3 << 24)
    assert NavState.AUTO_TAKEOFF.custom_mode == (4 << 16) | (2 << 24)
    assert NavState.AUTO_LAND.custom_mode == (4 << 16) | (6 << 24)
    # pymavlink's PX4 mode table uses base mode 29 for OFFBOARD (custom|auto|guided|stabilize).
    assert NavState.OFFBOARD.base_mode(armed=False) == 29
    assert NavState.OFFBOARD.base_mode(armed=True) == 29 | M.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize("state", [s for s in NavState if s is not NavState.TERMINATION])
def test_custom_mode_round_trips(state):
    assert nav_state_from_custom_mode(state.custom_mode) is state
    assert decode_set_mode_message(1, state.custom_mode).nav_state is state


def test_do_set_mode_reads_main_and_sub_mode_params():
    assert decode_do_set_mode(1, 6, 0).nav_state is NavState.OFFBOARD
    assert decode_do_set_mode(1, 4, 6).nav_state is NavState.AUTO_LAND
    assert decode_do_set_mode(1, 4, 0).nav_state is NavState.AUTO_MISSION  # PX4: AUTO = Mission
    assert decode_do_set_mode(1, 4, 7).status is ModeDecodeStatus.UNKNOWN_AUTO_SUB
    # The pitfall: the packed word in param2 is cast to uint8 and becomes main mode 0.
    assert decode_do_set_mode(1, 393216, 0).status is ModeDecodeStatus.UNKNOWN_MAIN
    # Without CUSTOM_MODE_ENABLED PX4 reads the base-mode flags.
    assert decode_do_set_mode(M.MAV_MODE_FLAG_AUTO_ENABLED, 6, 0).nav_state \
        is NavState.AUTO_MISSION
    assert decode_do_set_mode(0, 6, 0).status is ModeDecodeStatus.NO_CHANGE
    assert decode_do_set_mode(math.nan, 6, 0).status is ModeDecodeStatus.NO_CHANGE


# --- setpoints ------------------------------------------------------------------------------
def _spt(mask: int, frame: int = M.MAV_FRAME_LOCAL_NED, pos=(1.0, 2.0, -3.0),
         vel=(0.5, -0.5, 0.1), acc=(0.2, 0.3, -0.4), yaw=0.7, yaw_rate=0.1, target=1):
    return M.MAVLink_set_position_target_local_ned_message(0, target, 1, frame, mask, *pos, *vel,
                                                           *acc, yaw, yaw_rate)


@pytest.mark.parametrize(("mask", "given"), [
    (3576, "p"), (3527, "v"), (3135, "a"), (3520, "pv"), (3072, "pva"),
])
def test_canonical_type_masks(mask, given):
    out = decode_local_ned(_spt(mask), 1, 1, LEVEL, ZERO)
    assert out.status is SetpointStatus.ACCEPTED
    t = out.target
    assert np.isfinite(t.pos_ned_m).all() == ("p" in given)
    assert np.isfinite(t.vel_ned_m_s).all() == ("v" in given)
    assert np.isfinite(t.acc_ned_m_s2).all() == ("a" in given)
    assert math.isnan(t.yaw_rad)
    assert math.isnan(t.yaw_rate_rad_s)


def test_mavsdk_position_mask_keeps_yaw():
    out = decode_local_ned(_spt(0x09F8), 1, 1, LEVEL, ZERO)
    np.testing.assert_allclose(out.target.pos_ned_m, [1.0, 2.0, -3.0])
    assert out.target.yaw_rad == pytest.approx(0.7)
    assert math.isnan(out.target.yaw_rate_rad_s)


@settings(max_examples=60, deadline=None)
@given(mask=st.integers(0, 4095).filter(lambda m: not m & 512))
def test_local_ned_ignored_axes_become_nan(mask):
    out = decode_local_ned(_spt(mask), 1, 1, LEVEL, ZERO)
    if (mask & 0b111111111) == 0b111111111:
        assert out.status is SetpointStatus.NOTHING_GIVEN
        return
    assert out.status is SetpointStatus.ACCEPTED
    got = np.concatenate([out.target.pos_ned_m, out.target.vel_ned_m_s, out.target.acc_ned_m_s2])
    for bit in range(9):
        assert math.isnan(got[bit]) == bool(mask & (1 << bit))


def test_non_finite_used_field_is_rejected_but_ignored_one_is_not():
    bad = decode_local_ned(_spt(3576, pos=(math.nan, 0.0, -2.0)), 1, 1, LEVEL, ZERO)
    assert bad.status is SetpointStatus.NON_FINITE
    assert "x" in bad.detail
    inf = decode_local_ned(_spt(3527, vel=(0.0, math.inf, 0.0)), 1, 1, LEVEL, ZERO)
    assert inf.status is SetpointStatus.NON_FINITE
    assert "vy" in inf.detail
    yaw = decode_local_ned(_spt(3576 & ~1024, yaw=math.nan), 1, 1, LEVEL, ZERO)
    assert yaw.status is SetpointStatus.NON_FINITE
    ok = decode_local_ned(_spt(3576, vel=(math.nan,) * 3), 1, 1, LEVEL, ZERO)
    assert ok.status is SetpointStatus.ACCEPTED


def test_frames_force_and_targets():
    assert decode_local_ned(_spt(3576, frame=7), 1, 1, LEVEL, ZERO).status \
        is SetpointStatus.UNSUPPORTED_FRAME
    assert decode_local_ned(_spt(3576, frame=0), 1, 1, LEVEL, ZERO).status \
        is SetpointStatus.UNSUPPORTED_FRAME
    assert decode_local_ned(_spt(3135 | 512), 1, 1, LEVEL, ZERO).status \
        is SetpointStatus.FORCE_UNSUPPORTED
    assert decode_local_ned(_spt(3576, target=2), 1, 1, LEVEL, ZERO).status \
        is SetpointStatus.NOT_FOR_US
    assert decode_local_ned(_spt(3576, target=0), 1, 1, LEVEL, ZERO).status \
        is SetpointStatus.ACCEPTED


def test_body_ned_rotates_velocity_by_yaw_and_drops_position():
    att = Attitude(0.1, -0.2, math.pi / 2)  # facing east
    out = decode_local_ned(_spt(3520, frame=M.MAV_FRAME_BODY_NED, vel=(2.0, 0.0, -1.0)), 1, 1,
                           att, ZERO)
    assert out.status is SetpointStatus.ACCEPTED
    assert np.isnan(out.target.pos_ned_m).all()
    np.testing.assert_allclose(out.target.vel_ned_m_s, [0.0, 2.0, -1.0], atol=1e-12)
    acc = decode_local_ned(_spt(3135, frame=M.MAV_FRAME_BODY_NED, acc=(1.0, 0.0, 0.0)), 1, 1,
                           att, ZERO)
    expected = rotation_zyx(0.1, -0.2, math.pi / 2) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(acc.target.acc_ned_m_s2, expected)
    only_pos = decode_local_ned(_spt(3576, frame=M.MAV_FRAME_BODY_NED), 1, 1, att, ZERO)
    assert only_pos.status is SetpointStatus.NOTHING_GIVEN


def test_own_origin_shifts_positions_into_the_fleet_frame():
    origin = np.array([10.0, -4.0, -1.0])
    out = decode_local_ned(_spt(3576), 1, 1, LEVEL, origin)
    np.testing.assert_allclose(out.target.pos_ned_m, [11.0, -2.0, -4.0])


# --- parameters -----------------------------------------------------------------------------
def test_int32_parameters_are_encoded_bytewise_like_px4():
    assert decode_wire(ParamType.INT32, encode_wire(ParamType.INT32, 5)) == 5
    assert struct.pack("<f", encode_wire(ParamType.INT32, 5)) == struct.pack("<i", 5)
    assert encode_wire(ParamType.REAL32, 2.5) == 2.5


def test_param_store_defaults_ranges_and_types():
    store = ParamStore(param_specs(ControlLimits()))
    assert store.get("COM_OF_LOSS_T") == pytest.approx(1.0)
    assert store.get("COM_OBL_RC_ACT") == 0
    assert store.get("MPC_TILTMAX_AIR") == pytest.approx(45.0)
    assert store.set("MIS_TAKEOFF_ALT", 4.0).status is ParamSetStatus.OK
    assert store.get("MIS_TAKEOFF_ALT") == 4.0
    rev = store.revision
    for name, value in (("MIS_TAKEOFF_ALT", -1.0), ("COM_OF_LOSS_T", math.nan),
                        ("COM_OBL_RC_ACT", 9), ("NAV_DLL_ACT", 4), ("COM_OBL_RC_ACT", 1.5)):
        result = store.set(name, value)
        assert result.status is ParamSetStatus.OUT_OF_RANGE, (name, value)
        assert name in result.detail
    assert store.revision == rev
    assert store.get("MIS_TAKEOFF_ALT") == 4.0
    assert store.set("NOPE", 1.0).status is ParamSetStatus.UNKNOWN
    assert store.set_from_wire("COM_OBL_RC_ACT", 5.0, M.MAV_PARAM_TYPE_REAL32).status \
        is ParamSetStatus.TYPE_MISMATCH
    wire = encode_wire(ParamType.INT32, 5)
    assert store.set_from_wire("COM_OBL_RC_ACT", wire, M.MAV_PARAM_TYPE_INT32).status \
        is ParamSetStatus.OK
    assert store.get("COM_OBL_RC_ACT") == 5
    assert all(len(s.name) <= 16 for s in store)  # PARAM_VALUE param_id is char[16]


# --- geodesy --------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(n=st.floats(-5000, 5000), e=st.floats(-5000, 5000), d=st.floats(-500, 100))
def test_geodetic_round_trip_within_a_millimetre(n, e, d):
    origin = GeoOrigin()
    lat, lon, alt = origin.to_geodetic(n, e, d)
    back = origin.to_local(lat, lon, alt)
    assert np.allclose(back, (n, e, d), atol=1e-3)


def test_geodetic_scale_and_bad_origin():
    origin = GeoOrigin(47.0, 8.0, 400.0)
    lat, lon, alt = origin.to_geodetic(1000.0, 0.0, -20.0)
    assert lat - 47.0 == pytest.approx(math.degrees(1000.0 / 6_371_000.0), rel=1e-9)
    assert lon == pytest.approx(8.0)
    assert alt == pytest.approx(420.0)
    with pytest.raises(OriginError, match="--origin"):
        GeoOrigin(95.0, 0.0, 0.0)


# --- telemetry, framing, ports, clock ------------------------------------------------------------
def test_scheduler_rates_and_message_interval():
    sched = TelemetryScheduler(LinkMode.ONBOARD, 0.0)
    counts: dict[int, int] = {}
    for k in range(1000):  # 10 s at 100 Hz
        for mid in sched.due(k * 0.01):
            counts[mid] = counts.get(mid, 0) + 1
    assert counts[M.MAVLINK_MSG_ID_HEARTBEAT] == 10
    assert counts[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(300, abs=25)
    assert sched.set_interval_us(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200_000, 10.0)
    assert sched.set_interval_us(M.MAVLINK_MSG_ID_ATTITUDE, -1, 10.0)
    assert not sched.set_interval_us(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 1000, 10.0)
    assert not sched.set_interval_us(9999, 1000, 10.0)
    later: dict[int, int] = {}
    for k in range(1000, 2000):
        for mid in sched.due(k * 0.01):
            later[mid] = later.get(mid, 0) + 1
    assert later[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(50, abs=1)
    assert M.MAVLINK_MSG_ID_ATTITUDE not in later
    assert sched.set_interval_us(M.MAVLINK_MSG_ID_ATTITUDE, 0, 20.0)  # back to the default
    assert sched.interval_s(M.MAVLINK_MSG_ID_ATTITUDE) == pytest.approx(0.01)


def test_codec_survives_garbage_bad_crc_and_truncation():
    tx, rx = Codec(7), Codec(1)
    good = tx.pack(tx.mav.heartbeat_encode(2, 12, 0, 0, 3))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    assert rx.parse_datagram(bytes(range(256)) * 3) == []
    assert rx.parse_datagram(bytes(bad_crc)) == []
    assert rx.parse_datagram(good[:7]) == []  # truncated: dropped, not kept for later
    assert rx.counters.dropped_partial_bytes > 0
    got = rx.parse_datagram(good)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    assert got[0].get_srcSystem() == 7
    assert rx.counters.bad_frames >= 1
    two = tx.pack(tx.mav.heartbeat_encode(2, 12, 0, 0, 3)) + tx.pack(
        tx.mav.system_time_encode(1, 2))
    assert [m.get_type() for m in rx.parse_datagram(two)] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert good[0] == 0xFD  # MAVLink 2


def test_statustext_chunks_long_texts():
    mav = Codec(1).mav
    assert len(statustext_chunks(mav, 6, "short", 1)) == 1
    parts = statustext_chunks(mav, 6, "x" * 120, 9)
    assert [p.chunk_seq for p in parts] == [0, 1, 2]
    assert {p.id for p in parts} == {9}
    assert b"".join(p.text if isinstance(p.text, bytes) else p.text.encode()
                    for p in parts) == b"x" * 120
    assert len(statustext_chunks(mav, 6, "y" * 100, 3)) == 3  # full last chunk: NUL chunk


def test_quaternion_matches_rotation_matrix():
    roll, pitch, yaw = 0.3, -0.4, 2.0
    w, x, y, z = quaternion_wxyz(roll, pitch, yaw)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(r, rotation_zyx(roll, pitch, yaw), atol=1e-12)


def test_port_scheme():
    assert default_ports(0) == (14580, 14540)
    assert default_ports(9) == (14589, 14549)
    assert default_ports(12) == (30012, 20012)
    assert default_ports(52) == (30052, 20052)
    assert default_ports(3, PortBases(api_bind=40000, api_peer=41000)) == (40003, 41003)
    with pytest.raises(PortError, match="instance 40000"):
        default_ports(40000)
    assert parse_peer_url("udpout:127.0.0.1:14550") == ("127.0.0.1", 14550)
    with pytest.raises(PortError, match="--gcs"):
        parse_peer_url("tcp:nowhere")


def test_clock_maps_wall_to_sim_time():
    clock = SimClock(100.0, 4.0)
    assert clock.sim_at(102.5) == pytest.approx(10.0)
    assert clock.wall_at(10.0) == pytest.approx(102.5)
    assert clock.wall_period_s(0.04) == pytest.approx(0.01)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ClockError, match="--speedup"):
            SimClock(0.0, bad)
    with pytest.raises(ClockError, match="--epoch"):
        SimClock(math.nan, 1.0)


def test_parameter_table_in_docs_matches_the_store():
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "sim_vehicle.md").read_text()
    rows = {}
    for line in doc.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and cells[1] in ("REAL32", "INT32"):
            rows[cells[0]] = (cells[1], float(cells[2]))
    store = ParamStore(param_specs(ControlLimits()))
    assert set(rows) == {s.name for s in store}
    for spec in store:
        assert rows[spec.name] == (spec.kind.name, pytest.approx(spec.default)), spec.name


def test_clock_refuses_a_wall_clock_epoch():
    import time

    with pytest.raises(ClockError, match=r"time\.monotonic\(\) reading, not time\.time\(\)"):
        SimClock.from_options(time.time(), 1.0)
    clock = SimClock.from_options(None, 2.0)
    assert clock.now_s() == pytest.approx(0.0, abs=0.05)
