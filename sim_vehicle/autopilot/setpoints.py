"""SET_POSITION_TARGET_LOCAL_NED (#84) -> Target, with PX4's semantics.

As PX4's ``MavlinkReceiver::handle_message_set_position_target_local_ned``:

- only for this system/component or broadcast (0);
- MAV_FRAME_LOCAL_NED (1): every ignored field (type_mask bit set) becomes NaN, per axis;
- MAV_FRAME_BODY_NED (8): position is dropped; velocity (all three or none) is rotated by the
  current yaw, acceleration by the full attitude; yaw / yaw rate are taken as given;
- any other frame: "unsupported", dropped;
- FORCE_SET together with an acceleration: "force not supported", dropped;
- nothing left of position, velocity and acceleration: "invalid", dropped.

One rule is stricter than PX4 (the project's rule: no NaN on the way to the controller): a used
field that is NaN or infinite rejects the whole message.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.core import Target
from sim_vehicle.frames import rotation_zyx

# type_mask bits (1 = ignore), MAVLink POSITION_TARGET_TYPEMASK.
_POS_BITS = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_BITS = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_BITS = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE,
             mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_FORCE_BIT = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
_YAW_BIT = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE_BIT = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


class SetpointStatus(enum.Enum):
    """What became of one SET_POSITION_TARGET_LOCAL_NED."""

    ACCEPTED = "accepted"
    NOT_FOR_US = "for another system"
    UNSUPPORTED_FRAME = "coordinate frame unsupported"
    FORCE_UNSUPPORTED = "force not supported"
    NOTHING_GIVEN = "invalid"
    NON_FINITE = "non-finite value in a used field"


@dataclass(frozen=True)
class SetpointDecode:
    """The outcome; ``target`` (fleet-frame NED) only when ACCEPTED; ``detail`` for STATUSTEXT."""

    status: SetpointStatus
    target: Target | None = None
    detail: str = ""


@dataclass(frozen=True)
class Attitude:
    """Current NED/FRD Euler angles [rad], needed for MAV_FRAME_BODY_NED."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float


def _pick(values: tuple[float, float, float], bits: tuple[int, int, int], mask: int,
          names: tuple[str, str, str]) -> tuple[np.ndarray, str]:
    """Per-axis: NaN where ignored; the name of a used non-finite field, or ''."""
    out = np.full(3, np.nan)
    for k in range(3):
        if not mask & bits[k]:
            if not math.isfinite(values[k]):
                return out, f"{names[k]} = {values[k]!r}"
            out[k] = values[k]
    return out, ""


def decode_local_ned(msg: mavlink.MAVLink_set_position_target_local_ned_message, sysid: int,
                     compid: int, attitude: Attitude, local_origin_ned_m: np.ndarray
                     ) -> SetpointDecode:
    """Decode one message; ``local_origin_ned_m`` is where the vehicle's local (0,0,0) is in the
    fleet frame (zeros unless the vehicle runs with its own origin)."""
    if msg.target_system not in (0, sysid) or msg.target_component not in (0, compid):
        return SetpointDecode(SetpointStatus.NOT_FOR_US)
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    vel_raw = (msg.vx, msg.vy, msg.vz)
    acc_raw = (msg.afx, msg.afy, msg.afz)
    if frame == mavlink.MAV_FRAME_LOCAL_NED:
        pos, bad = _pick((msg.x, msg.y, msg.z), _POS_BITS, mask, ("x", "y", "z"))
        if not bad:
            vel, bad = _pick(vel_raw, _VEL_BITS, mask, ("vx", "vy", "vz"))
        if not bad:
            acc, bad = _pick(acc_raw, _ACC_BITS, mask, ("afx", "afy", "afz"))
        if not bad:
            pos = pos + np.asarray(local_origin_ned_m, dtype=float)
    elif frame == mavlink.MAV_FRAME_BODY_NED:
        pos = np.full(3, np.nan)
        vel = np.full(3, np.nan)
        acc = np.full(3, np.nan)
        bad = ""
        if not mask & (_VEL_BITS[0] | _VEL_BITS[1] | _VEL_BITS[2]):
            v_body, bad = _pick(vel_raw, _VEL_BITS, mask, ("vx", "vy", "vz"))
            c, s = math.cos(attitude.yaw_rad), math.sin(attitude.yaw_rad)
            vel = np.array([c * v_body[0] - s * v_body[1], s * v_body[0] + c * v_body[1],
                            v_body[2]])
        if not bad and not mask & (_ACC_BITS[0] | _ACC_BITS[1] | _ACC_BITS[2]):
            a_body, bad = _pick(acc_raw, _ACC_BITS, mask, ("afx", "afy", "afz"))
            acc = rotation_zyx(attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad) @ a_body
    else:
        return SetpointDecode(SetpointStatus.UNSUPPORTED_FRAME, detail=f"coordinate frame {frame}")
    yaw = math.nan
    yaw_rate = math.nan
    if not bad and not mask & _YAW_BIT:
        yaw = float(msg.yaw)
        bad = "" if math.isfinite(yaw) else f"yaw = {yaw!r}"
    if not bad and not mask & _YAW_RATE_BIT:
        yaw_rate = float(msg.yaw_rate)
        bad = "" if math.isfinite(yaw_rate) else f"yaw_rate = {yaw_rate!r}"
    if bad:
        return SetpointDecode(SetpointStatus.NON_FINITE, detail=bad)
    has_acc = not np.isnan(acc).all()
    if has_acc and mask & _FORCE_BIT:
        return SetpointDecode(SetpointStatus.FORCE_UNSUPPORTED)
    if np.isnan(pos).all() and np.isnan(vel).all() and not has_acc:
        return SetpointDecode(SetpointStatus.NOTHING_GIVEN, detail=f"type_mask {mask}")
    target = Target(pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=yaw,
                    yaw_rate_rad_s=yaw_rate)
    return SetpointDecode(SetpointStatus.ACCEPTED, target)
