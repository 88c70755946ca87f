"""Integration: the sim vehicle's RTL, GET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES and
GET_HOME_POSITION handlers over real UDP with pymavlink, checked against the MAVLink spec and
PX4's behaviour; and datagrams that once killed the process (issue 13).

Expected values are written from the spec, not read from sim_vehicle:
- MESSAGE_INTERVAL.interval_us: > 0 the interval, -1 the stream is disabled, 0 not available
  (common.xml); PX4 answers GET_MESSAGE_INTERVAL with ACCEPTED and the MESSAGE_INTERVAL.
- AUTOPILOT_VERSION answers REQUEST_AUTOPILOT_CAPABILITIES (PX4 sets MAVLINK2, COMMAND_INT,
  SET_POSITION_TARGET_LOCAL_NED and PARAM_ENCODE_BYTEWISE among its capability bits).
- HOME_POSITION: PX4 sets home where the vehicle armed; x, y, z are in the local frame.
- RTL (PX4 Return mode): climb to RTL_RETURN_ALT above home when lower, fly home, land,
  disarm after COM_DISARM_LAND.
Budget: about 60 s wall on 2 cores (RTL in real time, the other flights at --speedup 2).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as v20
from pymavlink.generator.mavcrc import x25crc
from sim_integration_helpers import ACCEPTED, ARMED, connect, custom_mode, mavlink, offboard_hover

from sim_vehicle.autopilot.autopilot import Autopilot, VehicleConfig
from sim_vehicle.autopilot.commands import HANDLERS
from sim_vehicle.core import VehicleBank
from sim_vehicle.params import load_airframe

pytestmark = pytest.mark.integration

RTL_MODE = (4 << 16) | (5 << 24)  # PX4 main AUTO (4), sub RTL (5)
EARTH_RADIUS_M = 6_371_000.0  # the flat-earth oracle below is good to ~1e-6 over 10 m
ORIGIN_LAT_DEG, ORIGIN_LON_DEG = 47.397742, 8.545594  # sim-vehicle's default --origin


def _interval(c, sysid: int, msg_id: float):
    """(ACK result, MESSAGE_INTERVAL or None) of one GET_MESSAGE_INTERVAL."""
    c.last.pop("MESSAGE_INTERVAL", None)
    result = c.command(sysid, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id)
    reply = c.last.get("MESSAGE_INTERVAL") or c.recv("MESSAGE_INTERVAL", 0.5)
    return result, reply


def test_get_message_interval_follows_the_spec(vehicle, client):
    c, _, sysid = connect(vehicle, client)
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    result, reply = _interval(c, sysid, att)
    assert result == ACCEPTED
    assert (reply.message_id, reply.interval_us) == (att, 10_000)  # PX4 onboard: 100 Hz
    assert c.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 250_000) == ACCEPTED
    assert _interval(c, sysid, att)[1].interval_us == 250_000
    assert c.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == ACCEPTED
    assert _interval(c, sysid, att)[1].interval_us == -1  # disabled
    assert c.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == ACCEPTED
    assert _interval(c, sysid, att)[1].interval_us == 10_000  # 0 restores the default
    # A message id the vehicle cannot stream: "0 indicates it is not available".
    result, reply = _interval(c, sysid, 9999)
    assert result == ACCEPTED
    assert (reply.message_id, reply.interval_us) == (9999, 0)
    # Ids MESSAGE_INTERVAL (uint16) cannot carry, and NaN: refused, nothing sent, and the
    # process lives (param1 = 70000 used to raise struct.error and end it).
    for bad in (70_000, 1e30, -5, math.nan, math.inf):
        result, reply = _interval(c, sysid, bad)
        assert result == mavlink.MAV_RESULT_DENIED, bad
        assert reply is None, bad
    # An interval MESSAGE_INTERVAL's int32 cannot report is refused, not stored.
    assert c.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 1e30) \
        == mavlink.MAV_RESULT_FAILED
    assert _interval(c, sysid, att)[1].interval_us == 10_000
    assert c.heartbeat(sysid) is not None


def test_autopilot_capabilities_go_to_the_requester_only(vehicle, client):
    c, vp, sysid = connect(vehicle, client)
    other = client(source_system=254)  # a second peer: the vehicle learns it from its PING
    ping = other.mav.ping_encode(0, 0, 0, 0).pack(other.mav)
    for _ in range(5):  # a datagram can be lost on a loaded machine: ask again
        other.conn.port.sendto(ping, ("127.0.0.1", vp.bind_port()))
        if other.recv("PING", 1.0) is not None:
            break
    else:
        raise AssertionError("no PING reply: the second peer was not learned")
    other.drain()
    c.last.pop("AUTOPILOT_VERSION", None)
    assert c.command(sysid, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ACCEPTED
    version = c.last.get("AUTOPILOT_VERSION") or c.recv("AUTOPILOT_VERSION", 1)
    assert version is not None
    assert version.get_srcSystem() == sysid
    for bit in ("MAVLINK2", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
                "PARAM_ENCODE_BYTEWISE"):
        assert version.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    assert version.flight_sw_version >> 24 == 1  # PX4 v1.x
    assert other.recv("AUTOPILOT_VERSION", 0.5) is None
    assert other.recv("HEARTBEAT", 2) is not None  # telemetry still reaches it


def test_get_home_position_is_where_it_armed(vehicle, client):
    c, _, sysid = connect(vehicle, client, "--home-ned", "3,4,0", "--speedup", "2")
    c.last.pop("HOME_POSITION", None)
    assert c.command(sysid, mavlink.MAV_CMD_GET_HOME_POSITION) == ACCEPTED
    home = c.last.get("HOME_POSITION") or c.recv("HOME_POSITION", 1)
    assert (home.x, home.y, home.z) == pytest.approx((3.0, 4.0, 0.0), abs=1e-3)
    lat = ORIGIN_LAT_DEG + math.degrees(3.0 / EARTH_RADIUS_M)
    lon = ORIGIN_LON_DEG + math.degrees(4.0 / (EARTH_RADIUS_M
                                               * math.cos(math.radians(ORIGIN_LAT_DEG))))
    assert home.latitude == pytest.approx(lat * 1e7, abs=2)  # 2e-7 deg: the int rounding
    assert home.longitude == pytest.approx(lon * 1e7, abs=2)
    # Fly 2 m north in offboard, land there, arm again: home moves to the new spot.
    offboard_hover(c, sysid, (5.0, 4.0, -2.0), timeout=15.0)
    assert c.command(sysid, mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    assert c.recv("HEARTBEAT", 20, lambda m: m.get_srcSystem() == sysid
                  and not m.base_mode & ARMED) is not None
    # PX4 refuses to arm in Land mode (mode_req_prevent_arming): Hold first.
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) \
        == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == ACCEPTED
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    c.last.pop("HOME_POSITION", None)
    assert c.command(sysid, mavlink.MAV_CMD_GET_HOME_POSITION) == ACCEPTED
    home = c.last.get("HOME_POSITION") or c.recv("HOME_POSITION", 1)
    assert (home.x, home.y) == pytest.approx((5.0, 4.0), abs=0.15)  # the landing spread


def test_rtl_climbs_returns_lands_and_disarms(vehicle, client):
    c, _, sysid = connect(vehicle, client)  # real time: a loaded machine keeps up
    c.mav.param_set_send(sysid, 1, b"RTL_RETURN_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.recv("PARAM_VALUE", 2, lambda m: m.param_id == "RTL_RETURN_ALT").param_value == 4.0
    away = (6.0, -3.0, -2.0)
    offboard_hover(c, sysid, away, timeout=20.0)
    assert c.command(sysid, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED
    assert custom_mode(c, sysid, RTL_MODE) is not None
    track = []
    deadline = time.monotonic() + 30.0
    disarmed = None
    while time.monotonic() < deadline and disarmed is None:
        msg = c.recv(["LOCAL_POSITION_NED", "HEARTBEAT"], 1.0,
                     lambda m: m.get_srcSystem() == sysid)
        if msg is None:
            continue
        if msg.get_type() == "LOCAL_POSITION_NED":
            track.append((msg.x, msg.y, msg.z, math.hypot(msg.vx, msg.vy)))
        elif not msg.base_mode & ARMED:
            disarmed = msg
    assert disarmed is not None, f"not disarmed after RTL; last {track[-1:]}"
    # It climbed to RTL_RETURN_ALT before leaving and cruised there: every point 0.5 m or more
    # from where the return started and 1 m or more from home is high.
    cruise = [p for p in track if math.hypot(p[0] - away[0], p[1] - away[1]) > 0.5
              and math.hypot(p[0], p[1]) > 1.0]
    assert len(cruise) > 10
    assert max(p[2] for p in cruise) < -3.8, cruise[:5]  # measured -3.97 (4 m, climb lag)
    # The descent starts only once it has stopped near home (PX4 lands after the return
    # point is reached), not while it coasts past home: every sample below the cruise height
    # after the return is within 1 m of home (where it may start landing) plus 0.1 m (what a
    # vehicle slower than 0.5 m/s drifts while it stops; measured 0.13 m).
    last_high = max(k for k, p in enumerate(track) if p[2] < -3.8)
    descent = [p for p in track[last_high:] if p[2] > -3.7]
    assert len(descent) > 10
    wander = max(math.hypot(p[0], p[1]) for p in descent)
    assert wander < 1.1, descent[:3]
    last = track[-1]
    assert math.hypot(last[0], last[1]) < 0.3  # home: where it armed
    assert last[2] > -0.1  # on the ground


def test_bad_commands_do_not_end_a_process_of_two(vehicle, client):
    c = client()
    vp = vehicle("--count", "2", "--bind-port", "0", "--bind-port", "0",
                 "--peer-port", str(c.port), "--peer-port", str(c.port), "--speedup", "2")
    assert c.heartbeat(1) is not None
    assert c.heartbeat(2) is not None
    # Broadcast target 0 reaches both vehicles of the process; every datagram is answered.
    for param1 in (70_000, 2**32, -1e9, math.nan):
        c.mav.command_long_send(0, 0, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, param1,
                                0, 0, 0, 0, 0, 0)
    for cmd, params in ((mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (30, 1e30)),
                        (mavlink.MAV_CMD_REQUEST_MESSAGE, (1e30,)),
                        (mavlink.MAV_CMD_INJECT_FAILURE, (math.inf, math.nan)),
                        (mavlink.MAV_CMD_DO_SET_MODE, (1e30, -1e30, math.nan))):
        p = list(params) + [0.0] * (7 - len(params))
        c.mav.command_long_send(0, 0, cmd, 0, *p)
    time.sleep(0.5)
    assert vp.proc.poll() is None, "the process ended"
    for sysid in (1, 2):  # both still fly: arm and take off to MIS_TAKEOFF_ALT (2.5 m)
        assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert c.command(sysid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                         math.nan, math.nan) == ACCEPTED
    for sysid in (1, 2):
        assert c.recv("LOCAL_POSITION_NED", 10, lambda m, s=sysid: m.get_srcSystem() == s
                      and m.z < -2.0) is not None, sysid
    vp.stop()
    stats = vp.stats()
    errors = [v.get("handler_errors") for v in stats["vehicles"]]
    assert errors == [0, 0]  # each bad value is refused by its handler, not by the guard


def test_a_handler_that_raises_is_logged_counted_and_answered_failed(caplog):
    """In-process: a handler with a fault no check foresaw (injected into the dispatch table)
    is contained: one log line, one count, a FAILED COMMAND_ACK; the next message is handled."""
    ap = _autopilot()

    def broken(msg, sender, t_s):
        raise OverflowError("a value no check foresaw")

    ap._dispatch[v20.MAVLINK_MSG_ID_COMMAND_LONG] = broken
    gcs = v20.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = v20.MAVLink_command_long_message(1, 1, v20.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0)
    wire = gcs.parse_buffer(msg.pack(gcs))[0]
    ap.outbox.clear()
    with caplog.at_level("WARNING", logger="sim_vehicle.autopilot.autopilot"):
        ap.handle(wire, ("127.0.0.1", 9), 1.0)
    assert ap.counters.handler_errors == 1
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1
    assert "COMMAND_LONG" in lines[0]
    assert "OverflowError" in lines[0]
    acks = [m for frame, to in ap.outbox for m in v20.MAVLink(None).parse_buffer(frame) or []
            if m.get_type() == "COMMAND_ACK" and to == ("127.0.0.1", 9)]
    assert [(a.command, a.result, a.target_system, a.target_component) for a in acks] \
        == [(v20.MAV_CMD_NAV_TAKEOFF, v20.MAV_RESULT_FAILED, 255, 190)]
    ping = gcs.parse_buffer(v20.MAVLink_ping_message(5, 7, 0, 0).pack(gcs))[0]
    ap.outbox.clear()
    ap.handle(ping, ("127.0.0.1", 9), 1.1)  # the next message is served as usual
    replies = [m for frame, _ in ap.outbox for m in v20.MAVLink(None).parse_buffer(frame) or []]
    assert [(m.get_type(), m.seq) for m in replies] == [("PING", 7)]


_GCS = v20.MAVLink(None, srcSystem=255, srcComponent=190)
_F32 = st.floats(width=32)  # NaN, ±inf, huge and tiny included
_OTHER = [v20.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 3.0, 6),
          v20.MAVLink_param_request_read_message(1, 1, b"NAV_DLL_ACT", -1),
          v20.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, 1, 2, 3, *[0] * 8),
          v20.MAVLink_set_mode_message(1, 1, 6 << 16), v20.MAVLink_timesync_message(0, 5),
          v20.MAVLink_ping_message(1, 2, 0, 0), v20.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)]


def _handle_all(ap: Autopilot, frame: bytes) -> None:
    for msg in ap.codec.parse_datagram(frame):
        ap.handle(msg, ("127.0.0.1", 9), 1.0)
    ap.outbox.clear()


@settings(max_examples=1500, deadline=None, derandomize=True)
@given(command=st.sampled_from(sorted(HANDLERS)) | st.integers(0, 65535),
       params=st.lists(_F32, min_size=7, max_size=7), as_int=st.booleans(),
       xy=st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(-2**31, 2**31 - 1)))
def test_any_command_parameters_are_answered_not_raised(command, params, as_int, xy):
    """Bounded fuzz (issue 13): every handled command with any float32 parameters (COMMAND_LONG
    and COMMAND_INT) gets an answer from its handler; the guard is never needed."""
    if as_int:
        msg = v20.MAVLink_command_int_message(1, 1, 0, command, 0, 0, *params[:4], *xy,
                                              params[6])
    else:
        msg = v20.MAVLink_command_long_message(1, 1, command, 0, *params)
    ap = _FUZZ_AP
    before = ap.counters.handler_errors
    _handle_all(ap, bytes(msg.pack(_GCS)))
    assert ap.counters.handler_errors == before


@settings(max_examples=700, deadline=None, derandomize=True)
@given(seed=st.sampled_from(range(len(_OTHER))), payload=st.binary(min_size=1, max_size=60))
def test_any_payload_of_the_other_handled_messages_is_refused_not_raised(seed, payload):
    """Bounded fuzz: the other handled messages with arbitrary payload bytes (CRC valid)."""
    frame = bytearray(_OTHER[seed].pack(_GCS))
    body = payload[: len(frame) - 12].ljust(len(frame) - 12, b"\0")
    frame[10:-2] = body
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    crc = x25crc(bytes(frame[1:-2]))
    crc.accumulate(bytes([v20.mavlink_map[msg_id].crc_extra]))
    frame[-2:] = crc.crc.to_bytes(2, "little")
    ap = _FUZZ_AP
    before = ap.counters.handler_errors
    _handle_all(ap, bytes(frame))
    assert ap.counters.handler_errors == before


def _autopilot() -> Autopilot:
    airframe = load_airframe()
    bank = VehicleBank(airframe, np.zeros((1, 3)))
    return Autopilot(VehicleConfig(0, np.zeros(3)), airframe, bank.snapshot(0), 0.0)


_FUZZ_AP = _autopilot()
