"""PX4 flight modes: navigation states, their HEARTBEAT encoding and DO_SET_MODE decoding.

``custom_mode = main_mode << 16 | sub_mode << 24`` (PX4 ``commander/px4_custom_mode.h``).
The names are PX4's ``mode_util::nav_state_names``. MAV_CMD_DO_SET_MODE carries param1 = base
mode, param2 = main mode, param3 = sub mode; Commander casts each to uint8 (Commander.cpp,
VEHICLE_CMD_DO_SET_MODE), so a packed custom_mode word in param2 truncates to 0.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from sim_vehicle.autopilot.mav import mavlink


class MainMode(enum.IntEnum):
    """PX4_CUSTOM_MAIN_MODE_*."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO_*."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


class NavState(enum.Enum):
    """The navigation states this vehicle knows: (main mode, sub mode, PX4 name, flies here)."""

    MANUAL = (MainMode.MANUAL, 0, "Manual", False)
    ACRO = (MainMode.ACRO, 0, "Acro", False)
    STAB = (MainMode.STABILIZED, 0, "Stabilized", True)
    ALTCTL = (MainMode.ALTCTL, 0, "Altitude", True)
    POSCTL = (MainMode.POSCTL, 0, "Position", True)
    AUTO_MISSION = (MainMode.AUTO, AutoSubMode.MISSION, "Mission", False)
    AUTO_LOITER = (MainMode.AUTO, AutoSubMode.LOITER, "Hold", True)
    AUTO_RTL = (MainMode.AUTO, AutoSubMode.RTL, "Return", True)
    AUTO_TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF, "Takeoff", True)
    AUTO_LAND = (MainMode.AUTO, AutoSubMode.LAND, "Land", True)
    AUTO_FOLLOW_TARGET = (MainMode.AUTO, AutoSubMode.FOLLOW_TARGET, "Follow Target", False)
    AUTO_PRECLAND = (MainMode.AUTO, AutoSubMode.PRECLAND, "Precision Landing", False)
    OFFBOARD = (MainMode.OFFBOARD, 0, "Offboard", True)
    # PX4 reports termination with the MANUAL main mode (get_px4_custom_mode).
    TERMINATION = (MainMode.MANUAL, 0, "Termination", True)

    def __init__(self, main: int, sub: int, label: str, simulated: bool) -> None:
        self.main = int(main)
        self.sub = int(sub)
        self.label = label
        self.simulated = simulated  # False: the mode needs a pilot or a mission, which we lack

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode word."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def is_auto(self) -> bool:
        return self.main == MainMode.AUTO

    @property
    def prevents_arming(self) -> bool:
        """PX4 mode_req_prevent_arming: one cannot arm while this mode is selected."""
        return self in (NavState.AUTO_RTL, NavState.AUTO_LAND, NavState.AUTO_FOLLOW_TARGET,
                        NavState.AUTO_PRECLAND, NavState.TERMINATION)

    def base_mode(self, armed: bool) -> int:
        """HEARTBEAT base_mode flags as PX4 sets them (custom mode always enabled)."""
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self not in (NavState.MANUAL, NavState.ACRO, NavState.TERMINATION):
            flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.is_auto or self is NavState.OFFBOARD:
            flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self in (NavState.MANUAL, NavState.ACRO, NavState.STAB, NavState.ALTCTL,
                    NavState.POSCTL):
            flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags


_BY_MAIN_SUB = {(s.main, s.sub): s for s in NavState if s is not NavState.TERMINATION}


def nav_state_from_custom_mode(custom_mode: int) -> NavState | None:
    """Decode a HEARTBEAT/SET_MODE custom_mode word; None if PX4 has no such mode here."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    return decode_main_sub(main, sub).nav_state


class ModeDecodeStatus(enum.Enum):
    """Outcome of decoding a mode request."""

    OK = "ok"
    NO_CHANGE = "no mode requested"       # base mode without a mode PX4 maps (PX4: accepted)
    UNKNOWN_MAIN = "unsupported mode"
    UNKNOWN_AUTO_SUB = "unsupported auto mode"


@dataclass(frozen=True)
class ModeDecode:
    status: ModeDecodeStatus
    nav_state: NavState | None = None


def decode_main_sub(main: int, sub: int) -> ModeDecode:
    """PX4 Commander's mapping of (main, sub) to a navigation state."""
    if main == MainMode.AUTO:
        if sub == 0:  # PX4: AUTO without a sub mode means Mission
            return ModeDecode(ModeDecodeStatus.OK, NavState.AUTO_MISSION)
        state = _BY_MAIN_SUB.get((main, sub))
        if state is None:
            return ModeDecode(ModeDecodeStatus.UNKNOWN_AUTO_SUB)
        return ModeDecode(ModeDecodeStatus.OK, state)
    state = _BY_MAIN_SUB.get((main, 0))
    if state is None:
        return ModeDecode(ModeDecodeStatus.UNKNOWN_MAIN)
    return ModeDecode(ModeDecodeStatus.OK, state)


def _as_uint8(value: float) -> int:
    """C's (uint8_t) cast of a float command parameter (NaN and out-of-range -> 0 here)."""
    if not math.isfinite(value) or value < 0.0 or value >= 256.0:
        return 0
    return int(value)


def decode_do_set_mode(param1: float, param2: float, param3: float) -> ModeDecode:
    """MAV_CMD_DO_SET_MODE(base mode, main mode, sub mode) as PX4's Commander reads it."""
    base = _as_uint8(param1)
    if base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return decode_main_sub(_as_uint8(param2), _as_uint8(param3))
    if base & mavlink.MAV_MODE_FLAG_AUTO_ENABLED:
        return ModeDecode(ModeDecodeStatus.OK, NavState.AUTO_MISSION)
    if base & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        if base & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
            return ModeDecode(ModeDecodeStatus.OK, NavState.POSCTL)
        if base & mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED:
            return ModeDecode(ModeDecodeStatus.OK, NavState.STAB)
        return ModeDecode(ModeDecodeStatus.OK, NavState.MANUAL)
    return ModeDecode(ModeDecodeStatus.NO_CHANGE)


def decode_set_mode_message(base_mode: int, custom_mode: int) -> ModeDecode:
    """SET_MODE (#11): PX4 turns it into DO_SET_MODE(base, main, sub) of the packed word."""
    return decode_do_set_mode(float(base_mode), float((custom_mode >> 16) & 0xFF),
                              float((custom_mode >> 24) & 0xFF))
