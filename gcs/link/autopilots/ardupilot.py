"""ArduPilot Copter profile: custom_mode is the Copter mode number (``ArduCopter/mode.h``).

GUIDED (4) follows SET_POSITION_TARGET_LOCAL_NED; takeoff is NAV_TAKEOFF in GUIDED with
param7 = altitude above home (metres); LAND is 9; hold uses BRAKE (17), which stops in place
without needing a pilot. ArduPilot casts integer parameters into the float field ("C cast").
"""

from __future__ import annotations

from gcs.link.autopilots.base import (
    AutopilotProfile,
    CommandSpec,
    Intent,
    Step,
    TakeoffSite,
    UnknownModeError,
    is_integer_type,
)
from gcs.link.mavlink_env import mavlink

MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "DRIFT": 11,
    "SPORT": 13,
    "POSHOLD": 16,
    "BRAKE": 17,
    "SMART_RTL": 21,
}
_BY_CODE = {code: name for name, code in MODES.items()}

_INTENTS = {
    Intent.OFFBOARD: "GUIDED",
    Intent.HOLD: "BRAKE",
    Intent.TAKEOFF: "GUIDED",
    Intent.LAND: "LAND",
    Intent.RETURN: "RTL",
}


class ArduPilotCopterProfile(AutopilotProfile):
    name = "ardupilot"
    mav_autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def decode_mode(self, base_mode: int, custom_mode: int) -> str:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "UNKNOWN"
        return _BY_CODE.get(custom_mode, f"COPTER({custom_mode})")

    def mode_name(self, intent: Intent) -> str:
        return _INTENTS[intent]

    def set_mode_command(self, mode: str) -> CommandSpec:
        if mode not in MODES:
            raise UnknownModeError(f"ArduCopter has no mode {mode!r} (known: {sorted(MODES)})")
        return CommandSpec.of(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES[mode]
        )

    def takeoff_steps(self, height_m: float, site: TakeoffSite | None = None) -> list[Step]:
        if not height_m > 0:
            raise ValueError(f"takeoff height_m must be > 0, got {height_m!r}")
        return [
            self.set_mode_command("GUIDED"),
            CommandSpec.of(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float(height_m)),
        ]

    def encode_param(self, value: float, param_type: int) -> float:
        if is_integer_type(param_type) and value != int(value):
            raise ValueError(f"parameter value {value!r} is not an integer (type {param_type})")
        return float(value)

    def decode_param(self, wire_value: float, param_type: int) -> float:
        return float(wire_value)
