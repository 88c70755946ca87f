"""Codec, autopilot profiles and frame offsets: pure round trips through real pymavlink
framing (pack → bytes → parse), no sockets."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.errors import UserError
from gcs.link import codec
from gcs.link.autopilots import (
    ArduPilotCopterProfile,
    CommandSpec,
    Intent,
    ParamSpec,
    PX4Profile,
    TakeoffSite,
    UnknownModeError,
    profile_for,
    profile_named,
)
from gcs.link.autopilots.px4 import MODES as PX4_MODES
from gcs.link.autopilots.px4 import pack_custom_mode
from gcs.link.frames import FrameMode, FrameOffsets, geodetic_to_ned
from gcs.link.mavlink_env import mavlink, new_parser
from gcs.link.samples import (
    CommandAck,
    GeodeticPosition,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LocalPosition,
)
from gcs.model.trajectory import Setpoint
from gcs.model.vehicle import LandedState

finite = st.floats(-1e4, 1e4, allow_nan=False, width=32)
vec = st.tuples(finite, finite, finite).map(np.array)


def wire(msg):
    """Pack as a ground station, parse back as a vehicle would."""
    buf = msg.pack(new_parser(255, 190))
    out = new_parser().parse_char(buf)
    assert out is not None
    assert out.get_type() == msg.get_type()
    return out


def test_type_mask_constants_match_the_mavlink_definition():
    assert codec.MASK_POS_VEL_ACC_YAW == mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE == 2048
    assert codec.MASK_POS_VEL_ACC == 3072  # ArduPilot's documented pos+vel+acc mask
    assert codec.IGNORE_POSITION | codec.IGNORE_VELOCITY | codec.IGNORE_ACCELERATION == 511


@settings(max_examples=60)
@given(p=vec, v=vec, a=vec, yaw=st.floats(-3.1, 3.1), t_ms=st.integers(0, 2**32 - 1))
def test_setpoint_round_trip(p, v, a, yaw, t_ms):
    sp = Setpoint(0.0, p, v, a, yaw)
    m = wire(codec.encode_setpoint(sp, 7, 1, t_ms))
    assert (m.target_system, m.target_component, m.time_boot_ms) == (7, 1, t_ms)
    assert m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert m.type_mask == codec.MASK_POS_VEL_ACC_YAW
    got = np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz])
    np.testing.assert_allclose(got, np.concatenate([p, v, a]).astype(np.float32), rtol=1e-6)
    assert m.yaw == pytest.approx(yaw, abs=1e-6)


def test_setpoint_without_yaw_masks_yaw_and_sends_no_nan():
    m = wire(codec.encode_setpoint(Setpoint(0, np.zeros(3), np.zeros(3), np.zeros(3)), 1, 1, 0))
    assert m.type_mask == codec.MASK_POS_VEL_ACC
    assert m.yaw == 0.0


@pytest.mark.parametrize("field", ["pos", "vel", "acc", "yaw"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_setpoint_is_refused_before_packing(field, bad):
    arrays = {k: np.zeros(3) for k in ("pos", "vel", "acc")}
    yaw = 0.0
    if field == "yaw":
        yaw = -bad if math.isinf(bad) else 0.0  # NaN yaw means "keep heading" (masked)
        if math.isnan(bad):
            arrays["pos"][0] = bad
    else:
        arrays[field][1] = bad
    sp = Setpoint(0, arrays["pos"], arrays["vel"], arrays["acc"], yaw)
    with pytest.raises(codec.NonFiniteError):
        codec.encode_setpoint(sp, 1, 1, 0)


def test_command_long_round_trip_and_nan_refused():
    spec = CommandSpec.of(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    m = wire(codec.encode_command_long(spec, 3, 1, confirmation=2))
    assert (m.target_system, m.command, m.confirmation) == (3, 176, 2)
    assert (m.param1, m.param2, m.param3, m.param7) == (1.0, 6.0, 0.0, 0.0)
    with pytest.raises(codec.NonFiniteError):
        codec.encode_command_long(CommandSpec.of(22, 0, 0, 0, math.nan), 1, 1)


def test_decode_local_position_heartbeat_extended_state_and_ack():
    pos = codec.decode(wire(mavlink.MAVLink_local_position_ned_message(1500, 1, -2, -3, .1, .2,
                                                                       -.3)))
    assert isinstance(pos, LocalPosition)
    assert pos.time_boot_s == 1.5
    np.testing.assert_array_equal(pos.pos_own_ned_m, [1, -2, -3])  # exact in float32
    np.testing.assert_array_equal(pos.vel_ned_m_s, np.float32([.1, .2, -.3]))  # as carried
    # Every field of the HEARTBEAT; "armed" is the SAFETY_ARMED bit (128) of base_mode alone.
    hb = codec.decode(wire(mavlink.MAVLink_heartbeat_message(2, 12, 128 | 1, 393216, 4, 3)))
    assert hb == Heartbeat(mav_type=2, autopilot=12, base_mode=129, custom_mode=393216,
                           system_status=4, armed=True)
    for base_mode in (0, 1, 64 | 16 | 8 | 4 | 1):  # every other flag set: still disarmed
        quiet = codec.decode(wire(mavlink.MAVLink_heartbeat_message(2, 12, base_mode, 0, 3, 3)))
        assert quiet.armed is False, base_mode
    # Each MAV_LANDED_STATE to its own LandedState; an unknown code is UNKNOWN.
    landed = {code: codec.decode(wire(mavlink.MAVLink_extended_sys_state_message(0, code))).landed
              for code in range(7)}
    assert landed == {0: LandedState.UNKNOWN, 1: LandedState.ON_GROUND, 2: LandedState.IN_AIR,
                      3: LandedState.TAKEOFF, 4: LandedState.LANDING, 5: LandedState.UNKNOWN,
                      6: LandedState.UNKNOWN}
    ack = codec.decode(wire(mavlink.MAVLink_command_ack_message(400, 4, 37, 0, 255, 190)))
    assert ack == CommandAck(command=400, result=4, progress=37, target_system=255,
                             target_component=190)


def test_decode_param_value_strips_padding():
    value = codec.decode(wire(mavlink.MAVLink_param_value_message(b"COM_OF_LOSS_T", 1.0, 9, 40, 3)))
    assert (value.name, value.wire_value, value.param_type, value.count, value.index) == (
        "COM_OF_LOSS_T", 1.0, 9, 40, 3)


def test_unused_message_decodes_to_none():
    assert codec.decode(wire(mavlink.MAVLink_system_time_message(1, 2))) is None


# ------------------------------------------------------------ autopilot profiles


@pytest.mark.parametrize("name", sorted(PX4_MODES))
def test_px4_mode_decode_inverts_set_mode(name):
    px4 = PX4Profile()
    spec = px4.set_mode_command(name)
    assert spec.command == mavlink.MAV_CMD_DO_SET_MODE
    assert spec.params[0] == 1  # custom mode enabled
    main, sub = int(spec.params[1]), int(spec.params[2])
    assert px4.decode_mode(1, pack_custom_mode(main, sub)) == name


def test_px4_offboard_is_main_6_and_packed_word_decodes():
    px4 = PX4Profile()
    assert px4.set_mode_command("OFFBOARD").params[:3] == (1.0, 6.0, 0.0)
    assert px4.decode_mode(29, 0x00060000) == "OFFBOARD"
    assert px4.decode_mode(1, pack_custom_mode(4, 3)) == px4.mode_name(Intent.HOLD) == "AUTO.LOITER"
    assert px4.decode_mode(0, 0x00060000) == "UNKNOWN"  # custom mode flag not set
    with pytest.raises(UnknownModeError):
        px4.set_mode_command("GUIDED")


def test_px4_takeoff_sets_altitude_then_nav_takeoff_at_amsl_or_auto_takeoff():
    px4 = PX4Profile()
    steps = px4.takeoff_steps(2.5, TakeoffSite(488.0, 47.39, 8.54, 0.7))
    assert steps[0] == ParamSpec("MIS_TAKEOFF_ALT", 2.5)
    assert steps[1] == CommandSpec.of(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0.7, 47.39, 8.54,
                                      490.5)
    steps = px4.takeoff_steps(3.0)  # site unknown: the mode switch
    assert steps[0] == ParamSpec("MIS_TAKEOFF_ALT", 3.0)
    assert steps[1] == px4.set_mode_command("AUTO.TAKEOFF")
    with pytest.raises(ValueError, match="height_m"):
        PX4Profile().takeoff_steps(0.0)


def test_ardupilot_guided_land_and_takeoff():
    ap = ArduPilotCopterProfile()
    assert ap.set_mode_command("GUIDED").params[:2] == (1.0, 4.0)
    assert ap.land_steps()[0].params[:2] == (1.0, 9.0)
    assert ap.decode_mode(1, 4) == "GUIDED"
    assert ap.is_offboard("GUIDED")
    guided, takeoff = ap.takeoff_steps(3.0)
    assert guided == ap.set_mode_command("GUIDED")
    assert takeoff.command == mavlink.MAV_CMD_NAV_TAKEOFF
    assert takeoff.params[6] == 3.0  # param7: altitude above home


def test_registry_chooses_by_autopilot_and_override_wins():
    assert isinstance(profile_for(mavlink.MAV_AUTOPILOT_PX4).profile, PX4Profile)
    assert isinstance(profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA).profile,
                      ArduPilotCopterProfile)
    assert isinstance(profile_for(mavlink.MAV_AUTOPILOT_PX4, "ardupilot").profile,
                      ArduPilotCopterProfile)
    unknown = profile_for(mavlink.MAV_AUTOPILOT_GENERIC)
    assert unknown.fallback
    assert isinstance(unknown.profile, PX4Profile)
    with pytest.raises(UserError, match="'inav'"):
        profile_named("inav")


@given(st.sampled_from([mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT8,
                        mavlink.MAV_PARAM_TYPE_INT16]), st.integers(-100, 100))
def test_px4_bytewise_param_encoding_round_trips(ptype, value):
    if ptype == mavlink.MAV_PARAM_TYPE_UINT8:
        value = abs(value)
    px4 = PX4Profile()
    wire_value = px4.encode_param(value, ptype)
    # Through pymavlink's float32 field and back (NaN bit patterns of negative ints survive).
    m = wire(codec.encode_param_set("X", wire_value, ptype, 1, 1))
    assert px4.decode_param(m.param_value, ptype) == value
    if value > 1:
        assert wire_value != value  # bytewise, not a cast


# ------------------------------------------------------------ frames


def test_geodetic_to_ned_matches_small_arc_lengths():
    ref = GeodeticPosition(52.0, 4.37, 10.0)
    d = geodetic_to_ned(GeodeticPosition(52.0 + 1e-4, 4.37 + 1e-4, 12.0), ref)
    assert d[0] == pytest.approx(math.radians(1e-4) * 6378137.0)
    assert d[1] == pytest.approx(math.radians(1e-4) * 6378137.0 * math.cos(math.radians(52)))
    assert d[2] == pytest.approx(-2.0)


def test_offsets_from_home_put_own_origin_vehicles_in_one_frame():
    ref = GeodeticPosition(52.0, 4.37, 0.0)
    frames = FrameOffsets(FrameMode.FROM_HOME, fleet_origin=ref)
    # Vehicle 2 booted 5 m north, 3 m east of the fleet origin; its home is its own origin.
    home_geo = GeodeticPosition(52.0 + math.degrees(5 / 6378137.0),
                                4.37 + math.degrees(3 / (6378137.0 * math.cos(math.radians(52)))),
                                0.0)
    assert frames.offset(2) is None
    frames.on_home(2, HomePosition(home_geo, np.zeros(3)))
    np.testing.assert_allclose(frames.offset(2), [5, 3, 0], atol=1e-6)
    # GLOBAL_POSITION_INT does not override a home-derived offset.
    frames.on_global(2, GlobalPosition(0, ref, 0.0), np.zeros(3))
    np.testing.assert_allclose(frames.offset(2), [5, 3, 0], atol=1e-6)


def test_first_vehicle_defines_the_fleet_frame_without_an_origin():
    frames = FrameOffsets(FrameMode.FROM_HOME)
    frames.on_global(1, GlobalPosition(0, GeodeticPosition(52, 4, 0), 0.0), np.array([1., 2, 0]))
    np.testing.assert_allclose(frames.offset(1), 0.0)
    assert FrameOffsets().offset(9) is not None  # SHARED: always zero
    np.testing.assert_allclose(FrameOffsets().offset(9), 0.0)
