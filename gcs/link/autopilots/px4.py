"""PX4 profile: custom_mode = main << 16 | sub << 24 (``px4_custom_mode.h``).

DO_SET_MODE takes param1 = 1 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 = main mode,
param3 = sub mode; Commander casts these to uint8, so never pass the packed word.
Takeoff: MIS_TAKEOFF_ALT is set to the height (PX4 also uses it as the minimum), then
NAV_TAKEOFF with param7 = home AMSL + height, param4 = current yaw, param5/6 = current
latitude/longitude, all finite (NaN would mean "current"/"default", but nothing non-finite
goes on our wire). Without a known site (no HOME_POSITION / GLOBAL_POSITION_INT yet) the
recipe switches to AUTO.TAKEOFF instead, which climbs to MIS_TAKEOFF_ALT where it stands.
"""

from __future__ import annotations

from gcs.link.autopilots.base import (
    AutopilotProfile,
    CommandSpec,
    Intent,
    ParamSpec,
    Step,
    TakeoffSite,
    UnknownModeError,
)
from gcs.link.mavlink_env import mavlink

# (main, sub) of PX4's modes.
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
MAIN_STABILIZED = 7
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION = 1, 2, 3, 4
SUB_AUTO_RTL, SUB_AUTO_LAND, SUB_AUTO_PRECLAND = 5, 6, 9

MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (MAIN_MANUAL, 0),
    "ALTCTL": (MAIN_ALTCTL, 0),
    "POSCTL": (MAIN_POSCTL, 0),
    "ACRO": (MAIN_ACRO, 0),
    "OFFBOARD": (MAIN_OFFBOARD, 0),
    "STABILIZED": (MAIN_STABILIZED, 0),
    "AUTO.READY": (MAIN_AUTO, SUB_AUTO_READY),
    "AUTO.TAKEOFF": (MAIN_AUTO, SUB_AUTO_TAKEOFF),
    "AUTO.LOITER": (MAIN_AUTO, SUB_AUTO_LOITER),
    "AUTO.MISSION": (MAIN_AUTO, SUB_AUTO_MISSION),
    "AUTO.RTL": (MAIN_AUTO, SUB_AUTO_RTL),
    "AUTO.LAND": (MAIN_AUTO, SUB_AUTO_LAND),
    "AUTO.PRECLAND": (MAIN_AUTO, SUB_AUTO_PRECLAND),
}
_BY_CODE = {code: name for name, code in MODES.items()}

_INTENTS = {
    Intent.OFFBOARD: "OFFBOARD",
    Intent.HOLD: "AUTO.LOITER",
    Intent.TAKEOFF: "AUTO.TAKEOFF",
    Intent.LAND: "AUTO.LAND",
    Intent.RETURN: "AUTO.RTL",
}


def pack_custom_mode(main: int, sub: int) -> int:
    """HEARTBEAT custom_mode word for (main, sub)."""
    return (main << 16) | (sub << 24)


class PX4Profile(AutopilotProfile):
    name = "px4"
    mav_autopilot = mavlink.MAV_AUTOPILOT_PX4

    def decode_mode(self, base_mode: int, custom_mode: int) -> str:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "UNKNOWN"
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main != MAIN_AUTO:
            sub = 0
        return _BY_CODE.get((main, sub), f"PX4({main}.{sub})")

    def mode_name(self, intent: Intent) -> str:
        return _INTENTS[intent]

    def set_mode_command(self, mode: str) -> CommandSpec:
        try:
            main, sub = MODES[mode]
        except KeyError:
            raise UnknownModeError(f"PX4 has no mode {mode!r} (known: {sorted(MODES)})") from None
        return CommandSpec.of(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub
        )

    def takeoff_steps(self, height_m: float, site: TakeoffSite | None = None) -> list[Step]:
        if not height_m > 0:
            raise ValueError(f"takeoff height_m must be > 0, got {height_m!r}")
        altitude = ParamSpec("MIS_TAKEOFF_ALT", float(height_m))
        if site is None or not site.is_finite():
            return [altitude, self.set_mode_command(self.mode_name(Intent.TAKEOFF))]
        return [altitude, CommandSpec.of(
            mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, site.yaw_rad, site.lat_deg, site.lon_deg,
            site.home_amsl_m + height_m)]
