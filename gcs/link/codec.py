"""MAVLink message ↔ typed values. The only module in gcs that reads or writes message fields.

Inbound: :func:`decode` turns a parsed pymavlink message into a :mod:`gcs.link.samples` value
(or ``None`` for messages the link does not use). Outbound: ``encode_*`` build messages from
model types; every float is checked finite before packing (:class:`NonFiniteError`), so no
NaN ever reaches the wire. The header (sysid, compid, seq) is framing and read by the
transport/network through pymavlink's accessor methods.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from gcs.link.autopilots.base import CommandSpec
from gcs.link.mavlink_env import mavlink
from gcs.link.samples import (
    Attitude,
    Battery,
    CommandAck,
    ExtendedState,
    GeodeticPosition,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LocalPosition,
    ParamValue,
    Sample,
    StatusText,
)
from gcs.model.trajectory import Setpoint
from gcs.model.vehicle import LandedState

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (1 = ignore that field).
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048
IGNORE_POSITION = IGNORE_PX | IGNORE_PY | IGNORE_PZ
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACCELERATION = IGNORE_AX | IGNORE_AY | IGNORE_AZ
#: position + velocity + acceleration feed-forward + yaw (yaw rate ignored) = 2048
MASK_POS_VEL_ACC_YAW = IGNORE_YAW_RATE
#: the same without yaw (the vehicle keeps its heading) = 3072, ArduPilot's pos+vel+acc
MASK_POS_VEL_ACC = IGNORE_YAW_RATE | IGNORE_YAW

MSG_ID_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_COMMAND_ACK = mavlink.MAVLINK_MSG_ID_COMMAND_ACK
MSG_ID_PARAM_VALUE = mavlink.MAVLINK_MSG_ID_PARAM_VALUE
MSG_ID_HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
MSG_ID_GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_ID_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
MSG_ID_EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_ID_STATUSTEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT

_LANDED = {
    mavlink.MAV_LANDED_STATE_UNDEFINED: LandedState.UNKNOWN,
    mavlink.MAV_LANDED_STATE_ON_GROUND: LandedState.ON_GROUND,
    mavlink.MAV_LANDED_STATE_IN_AIR: LandedState.IN_AIR,
    mavlink.MAV_LANDED_STATE_TAKEOFF: LandedState.TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING: LandedState.LANDING,
}


class NonFiniteError(ValueError):
    """An outbound value was NaN or infinite; the message was not packed."""


# ---------------------------------------------------------------- inbound


def _heartbeat(m) -> Heartbeat:
    return Heartbeat(m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status,
                     bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))


def _local_position(m) -> LocalPosition:
    return LocalPosition(m.time_boot_ms * 1e-3, np.array((m.x, m.y, m.z)),
                         np.array((m.vx, m.vy, m.vz)))


def _attitude(m) -> Attitude:
    return Attitude(m.time_boot_ms * 1e-3, m.roll, m.pitch, m.yaw)


def _sys_status(m) -> Battery:
    volts = math.nan if m.voltage_battery == 0xFFFF else m.voltage_battery * 1e-3
    frac = math.nan if m.battery_remaining < 0 else m.battery_remaining / 100.0
    return Battery(volts, frac)


def _extended_state(m) -> ExtendedState:
    return ExtendedState(_LANDED.get(m.landed_state, LandedState.UNKNOWN))


def _global_position(m) -> GlobalPosition:
    geo = GeodeticPosition(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
    return GlobalPosition(m.time_boot_ms * 1e-3, geo, m.relative_alt * 1e-3)


def _home_position(m) -> HomePosition:
    geo = GeodeticPosition(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
    return HomePosition(geo, np.array((m.x, m.y, m.z)))


def _command_ack(m) -> CommandAck:
    return CommandAck(m.command, m.result, m.progress, m.target_system, m.target_component)


def _param_value(m) -> ParamValue:
    name = m.param_id
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    return ParamValue(name.rstrip("\0"), m.param_value, m.param_type, m.param_index,
                      m.param_count)


def _statustext(m) -> StatusText:
    text = m.text
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    return StatusText(m.severity, text.rstrip("\0"))


DECODERS: dict[int, Callable[[mavlink.MAVLink_message], Sample]] = {
    MSG_ID_HEARTBEAT: _heartbeat,
    MSG_ID_LOCAL_POSITION_NED: _local_position,
    MSG_ID_ATTITUDE: _attitude,
    MSG_ID_SYS_STATUS: _sys_status,
    MSG_ID_EXTENDED_SYS_STATE: _extended_state,
    MSG_ID_GLOBAL_POSITION_INT: _global_position,
    MSG_ID_HOME_POSITION: _home_position,
    MSG_ID_COMMAND_ACK: _command_ack,
    MSG_ID_PARAM_VALUE: _param_value,
    MSG_ID_STATUSTEXT: _statustext,
}


def decode(msg: mavlink.MAVLink_message) -> Sample | None:
    """The typed value of ``msg``, or ``None`` when the link has no use for it."""
    fn = DECODERS.get(msg.get_msgId())
    return None if fn is None else fn(msg)


def is_gcs_heartbeat(msg: mavlink.MAVLink_message) -> bool:
    """True for a HEARTBEAT from another ground station (not a vehicle)."""
    return msg.get_msgId() == MSG_ID_HEARTBEAT and msg.type == mavlink.MAV_TYPE_GCS


# ---------------------------------------------------------------- outbound


def _check_finite(what: str, values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise NonFiniteError(f"{what}: non-finite value {v!r} refused before packing")


def encode_setpoint(sp: Setpoint, target_system: int, target_component: int,
                    time_boot_ms: int) -> mavlink.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) with position, velocity,
    acceleration feed-forward and yaw (``MASK_POS_VEL_ACC_YAW``), or without yaw when
    ``sp.yaw_rad`` is NaN (``MASK_POS_VEL_ACC``). ``sp`` must be in the vehicle's own frame."""
    values = [*np.asarray(sp.pos_ned_m, float).tolist(),
              *np.asarray(sp.vel_ned_m_s, float).tolist(),
              *np.asarray(sp.acc_ned_m_s2, float).tolist()]
    if len(values) != 9:
        raise ValueError(f"setpoint needs (3,) position, velocity, acceleration: {sp}")
    _check_finite("setpoint", values)
    yaw = sp.yaw_rad
    if math.isnan(yaw):
        mask, yaw = MASK_POS_VEL_ACC, 0.0
    else:
        _check_finite("setpoint yaw_rad", (yaw,))
        mask = MASK_POS_VEL_ACC_YAW
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms & 0xFFFFFFFF, target_system, target_component, mavlink.MAV_FRAME_LOCAL_NED,
        mask, *values, yaw, 0.0)


def encode_command_long(spec: CommandSpec, target_system: int, target_component: int,
                        confirmation: int = 0) -> mavlink.MAVLink_command_long_message:
    """COMMAND_LONG for ``spec``; ``confirmation`` counts retransmissions (0 first)."""
    _check_finite(f"command {spec.command} params", spec.params)
    return mavlink.MAVLink_command_long_message(
        target_system, target_component, spec.command, min(confirmation, 255), *spec.params)


def encode_gcs_heartbeat() -> mavlink.MAVLink_heartbeat_message:
    """A ground-station HEARTBEAT (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, active)."""
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def _param_id(name: str) -> bytes:
    raw = name.encode("ascii")
    if not 0 < len(raw) <= 16:
        raise ValueError(f"parameter name {name!r} must be 1..16 ASCII characters")
    return raw


def encode_param_request_read(name: str, target_system: int, target_component: int,
                              ) -> mavlink.MAVLink_param_request_read_message:
    """PARAM_REQUEST_READ by name (index −1)."""
    return mavlink.MAVLink_param_request_read_message(
        target_system, target_component, _param_id(name), -1)


def encode_param_set(name: str, wire_value: float, param_type: int, target_system: int,
                     target_component: int) -> mavlink.MAVLink_param_set_message:
    """PARAM_SET; ``wire_value`` already encoded by the autopilot profile. Real-valued
    parameters must be finite; an integer copied bytewise may legitimately have a NaN bit
    pattern (e.g. INT32 −1 = 0xFFFFFFFF), which is its exact encoding, not a NaN value."""
    if param_type in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64):
        _check_finite(f"parameter {name}", (wire_value,))
    return mavlink.MAVLink_param_set_message(
        target_system, target_component, _param_id(name), wire_value, param_type)
