"""Integration: a sim-vehicle process over loopback UDP, flown by a plain pymavlink client.

Every vehicle runs in its own process (started and stopped by PID in the ``vehicle`` fixture),
bound to a kernel-chosen port and sending to the client's ephemeral port. Long flights run at
--speedup > 1; the main arm/takeoff/offboard/land flight runs in real time.
Budget: about 35 s wall for this file on a 2-core machine.
"""


from __future__ import annotations

import math
import random
import socket
import struct
import time

import pytest
from sim_integration_helpers import (
    ACCEPTED,
    ARMED,
    HOLD,
    LAND,
    NAN,
    OFFBOARD,
    POSCTL,
    REJECTED,
    assert_mean_interval,
    connect,
    custom_mode,
    mavlink,
    near,
    offboard_hover,
    stamps_of,
    stream,
)

pytestmark = pytest.mark.integration


def test_heartbeat_content_and_rate(vehicle, client):
    c, _, sysid = connect(vehicle, client)
    hb = c.heartbeat()
    assert sysid == 1
    assert hb.get_srcComponent() == 1
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & ARMED
    assert hb.custom_mode == HOLD
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    # 1 Hz of simulated time, from the simulation's stamps (not the client's wall clock).
    got = stamps_of(c, "HEARTBEAT", 6, timeout=10.0)
    assert_mean_interval(got, 1.0, stamp_lag=True)
    # Simulated time runs at wall time (speedup 1): between the first and the last LPN the
    # stamps advance as the wall clock, up to how late the sim ticked (one LPN gap) and the
    # client read (0.25 s of slack; event-loop stalls of at most 0.018 s measured at load 7).
    sim_s = got.lpn_sim_s[-1] - got.lpn_sim_s[0]
    wall_s = got.lpn_wall_s[-1] - got.lpn_wall_s[0]
    assert sim_s > 2.0
    assert abs(sim_s - wall_s) <= got.lpn_max_gap_s + 0.25, (sim_s, wall_s)


def test_arm_takeoff_offboard_fly_and_land_real_time(vehicle, client):
    c, _, sysid = connect(vehicle, client)
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    hb = c.recv("HEARTBEAT", 3, lambda m: m.base_mode & ARMED)
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert c.command(sysid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED
    assert c.recv("EXTENDED_SYS_STATE", 3,
                  lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF) is not None
    # Takeoff to MIS_TAKEOFF_ALT (2.5 m), then PX4 switches to Hold.
    assert custom_mode(c, sysid, HOLD, timeout=8.0) is not None
    top = c.position(sysid)
    assert top.z == pytest.approx(-2.5, abs=0.3)
    target = (2.0, -1.0, -3.0)
    c.setpoint(sysid, *target)
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == ACCEPTED
    assert stream(c, sysid, target, lambda m: True, 1.0) is not None
    assert custom_mode(c, sysid, OFFBOARD) is not None
    got = stream(c, sysid, target, near(target, 0.1), timeout=12.0)
    assert near(target, 0.1)(got), got
    errors = []  # it stays there: every report for 1 s within 0.1 m
    stream(c, sysid, target, lambda m: errors.append(math.dist((m.x, m.y, m.z), target)) and False,
           timeout=1.0)
    assert errors
    assert max(errors) < 0.1
    assert c.command(sysid, mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    assert c.recv("EXTENDED_SYS_STATE", 3,
                  lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_LANDING) is not None
    ground = c.recv("EXTENDED_SYS_STATE", 12,
                    lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)
    assert ground is not None
    down = c.position(sysid)
    assert down.z == pytest.approx(0.0, abs=0.05)
    assert (down.x, down.y) == pytest.approx(target[:2], abs=0.3)
    # COM_DISARM_LAND = 2 s after touchdown.
    assert c.recv("HEARTBEAT", 4, lambda m: not m.base_mode & ARMED) is not None
    assert c.wait_text("Disarmed by landing") is not None


def test_offboard_refused_without_a_fresh_setpoint(vehicle, client):
    c, _, sysid = connect(vehicle, client, "--speedup", "2")
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == REJECTED
    assert c.wait_text("Switching to Offboard is currently not available") is not None
    assert custom_mode(c, sysid, HOLD) is not None
    c.setpoint(sysid, 0.0, 0.0, -2.0)  # one setpoint is enough (PX4's offboardCheck)
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == ACCEPTED
    assert custom_mode(c, sysid, OFFBOARD) is not None
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == ACCEPTED
    time.sleep(1.2)  # 2.4 s of simulated time: older than COM_OF_LOSS_T = 1 s
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == REJECTED
    # The packed custom_mode word in param2 truncates to main mode 0: refused, mode unchanged.
    c.setpoint(sysid, 0.0, 0.0, -2.0)
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, OFFBOARD, 0) \
        == mavlink.MAV_RESULT_DENIED
    assert custom_mode(c, sysid, HOLD) is not None


def test_offboard_loss_holds_position_then_resumes_or_lands(vehicle, client):
    c, _, sysid = connect(vehicle, client, "--speedup", "4")
    hover = (1.0, 1.0, -3.0)
    offboard_hover(c, sysid, hover, timeout=6.0)
    # Stop streaming: after COM_OF_LOSS_T the default COM_OBL_RC_ACT = 0 (Position) holds.
    assert custom_mode(c, sysid, POSCTL, timeout=2.0) is not None
    assert c.wait_text("no offboard signal") is not None
    drift = []
    t_end = time.monotonic() + 1.0  # 4 s of simulated time
    while time.monotonic() < t_end:
        m = c.position(sysid)
        drift.append(math.dist((m.x, m.y, m.z), hover))
    assert max(drift) < 0.25  # holds, neither lands nor drifts
    hb = c.heartbeat(sysid)
    assert hb.base_mode & ARMED
    # Setpoints come back: PX4's mode fallback clears, Offboard resumes.
    nxt = (3.0, 1.0, -3.0)

    def in_offboard(_lpn) -> bool:  # the newest HEARTBEAT seen while streaming says OFFBOARD
        hb = c.last.get("HEARTBEAT")
        return hb is not None and hb.get_srcSystem() == sysid and hb.custom_mode == OFFBOARD

    # Keep streaming while waiting: at speedup 4, COM_OF_LOSS_T is 0.25 s of wall time, so a
    # client that stops to wait for the heartbeat can lose Offboard again before it sees it.
    stream(c, sysid, nxt, in_offboard, 3.0)
    assert in_offboard(None)
    assert near(nxt, 0.15)(stream(c, sysid, nxt, near(nxt, 0.15), 6.0))
    # COM_OBL_RC_ACT = 4: Land on offboard loss.
    c.mav.param_set_send(sysid, 1, b"COM_OBL_RC_ACT", _int_wire(4), mavlink.MAV_PARAM_TYPE_INT32)
    assert c.recv("PARAM_VALUE", 3, lambda m: m.param_id == "COM_OBL_RC_ACT") is not None
    assert custom_mode(c, sysid, LAND, timeout=2.0) is not None
    low = c.recv("LOCAL_POSITION_NED", 3, lambda m: m.z > -2.0)
    assert low is not None
    assert low.vz > 0.3


def _int_wire(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def test_nan_setpoints_are_rejected_and_are_no_proof_of_life(vehicle, client):
    c, vp, sysid = connect(vehicle, client, "--speedup", "2")
    hover = (0.0, 2.0, -2.0)
    offboard_hover(c, sysid, hover, timeout=8.0)
    c.texts.clear()
    worst = 0.0
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:  # valid stream + NaN/inf setpoints that would move it away
        c.setpoint(sysid, *hover)
        c.setpoint(sysid, NAN, 10.0, -2.0)
        c.setpoint(sysid, 0.0, 0.0, 0.0, mask=3527, vel=(0.0, math.inf, 0.0))
        m = c.position(sysid, timeout=0.1)
        if m is not None:
            worst = max(worst, math.dist((m.x, m.y, m.z), hover))
    assert worst < 0.1
    text = c.wait_text("Setpoint rejected: non-finite x = nan")
    assert text is not None
    # Only rejected setpoints: no proof of life, so the offboard-loss failsafe engages.
    deadline = time.monotonic() + 2.0
    lost = None
    while lost is None and time.monotonic() < deadline:
        c.setpoint(sysid, NAN, 0.0, -2.0)
        lost = custom_mode(c, sysid, POSCTL, timeout=0.05)
    assert lost is not None
    vp.stop()
    counts = vp.stats()["vehicles"][0]["setpoints"]
    assert counts["NON_FINITE"] >= 40  # both kinds, every one counted (texts are rate-limited)
    assert counts["ACCEPTED"] >= 20


def test_garbage_bad_crc_truncated_and_foreign_frames_are_ignored(vehicle, client):
    c, vp, sysid = connect(vehicle, client, "--speedup", "2")
    hover = (0.0, 0.0, -2.0)
    offboard_hover(c, sysid, hover, timeout=8.0)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dest = ("127.0.0.1", vp.bind_port())
    rng = random.Random(7)
    far = c.mav.set_position_target_local_ned_encode(0, sysid, 1, 1, 3576, 50.0, 50.0, -20.0,
                                                     0, 0, 0, 0, 0, 0, 0, 0).pack(c.mav)
    bad_crc = bytearray(far)
    bad_crc[-1] ^= 0x5A
    foreign = c.mav.set_position_target_local_ned_encode(0, 99, 1, 1, 3576, 50.0, 50.0, -20.0,
                                                         0, 0, 0, 0, 0, 0, 0, 0).pack(c.mav)
    unknown_id = bytes([0xFD, 2, 0, 0, 0, 255, 190, 0x60, 0xEA, 0x00, 1, 2, 0x12, 0x34])
    worst = 0.0
    t_end = time.monotonic() + 1.5
    try:
        while time.monotonic() < t_end:
            c.setpoint(sysid, *hover)
            raw.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))), dest)
            raw.sendto(bytes(bad_crc), dest)
            raw.sendto(far[: rng.randrange(3, len(far) - 1)], dest)  # truncated
            raw.sendto(foreign, dest)
            raw.sendto(unknown_id, dest)
            m = c.position(sysid, timeout=0.1)
            if m is not None:
                worst = max(worst, math.dist((m.x, m.y, m.z), hover))
    finally:
        raw.close()
    assert worst < 0.1
    c.last.pop("AUTOPILOT_VERSION", None)
    assert c.command(sysid, mavlink.MAV_CMD_REQUEST_MESSAGE,
                     mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACCEPTED
    version = c.last.get("AUTOPILOT_VERSION") or c.recv("AUTOPILOT_VERSION", 2)
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    vp.stop()
    counts = vp.stats()["vehicles"][0]
    assert counts["bad_frames"] >= 10
    assert counts["dropped_partial_bytes"] > 0
    assert counts["unknown_ids"] >= 10
    assert counts["ignored_other_system"] >= 10


def test_parameters_read_set_and_take_effect(vehicle, client):
    c, _, sysid = connect(vehicle, client, "--speedup", "3")
    c.mav.param_request_list_send(sysid, 1)
    values = {}
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        m = c.recv("PARAM_VALUE", 0.5)
        if m is None:
            break
        values[m.param_id] = m
    required = {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "NAV_DLL_ACT", "COM_DL_LOSS_T",
                "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN",
                "MPC_TILTMAX_AIR", "COM_DISARM_LAND"}
    assert required <= set(values)
    count = next(iter(values.values())).param_count
    assert count == len(values)
    assert sorted(m.param_index for m in values.values()) == list(range(count))
    assert values["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert values["COM_OF_LOSS_T"].param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert values["COM_OBL_RC_ACT"].param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert values["COM_DL_LOSS_T"].param_value == _int_wire(10)  # bytewise, as PX4
    c.mav.param_request_read_send(sysid, 1, b"MIS_TAKEOFF_ALT", -1)
    assert c.recv("PARAM_VALUE", 2).param_value == pytest.approx(2.5)
    c.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.recv("PARAM_VALUE", 2, lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == 4.0
    c.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", -5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    unchanged = c.recv("PARAM_VALUE", 2, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert unchanged.param_value == 4.0
    assert c.wait_text("value out of range") is not None
    c.mav.param_set_send(sysid, 1, b"COM_OBL_RC_ACT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.wait_text("param types mismatch") is not None
    c.mav.param_set_send(sysid, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert c.wait_text("unknown param: NO_SUCH_PARAM") is not None
    # The new MIS_TAKEOFF_ALT is used by the next takeoff.
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert c.command(sysid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED
    assert custom_mode(c, sysid, HOLD, timeout=6.0) is not None
    assert c.position(sysid).z == pytest.approx(-4.0, abs=0.3)


def test_commands_answer_truthfully(vehicle, client):
    c, _, sysid = connect(vehicle, client, "--speedup", "2")
    assert c.command(sysid, 31000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) \
        == mavlink.MAV_RESULT_FAILED
    assert c.command(sysid, mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) == mavlink.MAV_RESULT_DENIED
    c.last.pop("HOME_POSITION", None)
    assert c.command(sysid, mavlink.MAV_CMD_REQUEST_MESSAGE,
                     mavlink.MAVLINK_MSG_ID_HOME_POSITION) == ACCEPTED
    home = c.last.get("HOME_POSITION") or c.recv("HOME_POSITION", 2)
    assert home.latitude == pytest.approx(473977420, abs=2)
    # SET_MESSAGE_INTERVAL: ALTITUDE at 2 Hz of simulated time -> 4 Hz of wall time here.
    assert c.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                     mavlink.MAVLINK_MSG_ID_ALTITUDE, 500_000) == ACCEPTED
    c.recv("ALTITUDE", 1)  # the first at the new interval
    got = stamps_of(c, "ALTITUDE", 11)  # its time_usec is simulated time
    assert_mean_interval(got, 0.5)
    # Disarming in the air needs the force code; PX4 answers TEMPORARILY_REJECTED otherwise.
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert c.command(sysid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED
    assert c.recv("LOCAL_POSITION_NED", 5, lambda m: m.z < -1.5) is not None
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == REJECTED
    assert c.wait_text("Disarming denied: not landed") is not None
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED  # no change
    # SET_MODE (the message) is acknowledged as DO_SET_MODE, like PX4.
    c.mav.set_mode_send(sysid, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL)
    ack = c.recv("COMMAND_ACK", 2, lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
    assert ack.result == ACCEPTED
    assert custom_mode(c, sysid, POSCTL) is not None
    # Arming is refused in flight... after a forced disarm it falls; it lands on the ground.
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ACCEPTED
    c.texts.clear()
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == REJECTED
    assert c.wait_text("Arming denied") is not None
    assert c.recv("LOCAL_POSITION_NED", 4, lambda m: m.z > -0.01) is not None


def test_self_check_failure_blocks_arming(vehicle, client):
    c, _, sysid = connect(vehicle, client)
    inject = mavlink.MAV_CMD_INJECT_FAILURE
    assert c.command(sysid, inject, mavlink.FAILURE_UNIT_SENSOR_GPS,
                     mavlink.FAILURE_TYPE_OFF) == mavlink.MAV_RESULT_DENIED  # SYS_FAILURE_EN=0
    c.mav.param_set_send(sysid, 1, b"SYS_FAILURE_EN", _int_wire(1), mavlink.MAV_PARAM_TYPE_INT32)
    assert c.recv("PARAM_VALUE", 2, lambda m: m.param_id == "SYS_FAILURE_EN") is not None
    assert c.command(sysid, inject, mavlink.FAILURE_UNIT_SENSOR_GPS,
                     mavlink.FAILURE_TYPE_OFF) == ACCEPTED
    status = c.recv("SYS_STATUS", 2)
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert status.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == REJECTED
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == REJECTED
    assert "GPS" in c.wait_text("Arming denied")
    assert c.command(sysid, inject, mavlink.FAILURE_UNIT_SENSOR_GPS,
                     mavlink.FAILURE_TYPE_OK) == ACCEPTED
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED


def test_own_origin_reports_in_the_vehicle_frame(vehicle, client):
    c, _, sysid = connect(vehicle, client, "--home-ned", "10,-5,0", "--own-origin",
                          "--speedup", "3")
    here = c.position(sysid)
    assert (here.x, here.y, here.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    origin = c.recv("GPS_GLOBAL_ORIGIN", 4)
    fleet0 = (473977420, 85455940)
    assert origin.latitude > fleet0[0]
    assert origin.longitude < fleet0[1]
    gpi = c.recv("GLOBAL_POSITION_INT", 2)
    assert (gpi.lat, gpi.lon) == pytest.approx((origin.latitude, origin.longitude), abs=3)
    target = (1.0, 1.0, -2.0)  # local frame of this vehicle
    offboard_hover(c, sysid, target, timeout=6.0)
    gpi = c.recv("GLOBAL_POSITION_INT", 2)
    assert gpi.lat - origin.latitude == pytest.approx(1.0 / 6_371_000 * 180 / math.pi * 1e7,
                                                      abs=3)
