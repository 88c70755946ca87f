"""Autopilot profiles and the registry that picks one from a HEARTBEAT's autopilot field.

``profile_for(mav_autopilot, override=None)``: an explicit override name ("px4",
"ardupilot") wins; otherwise the HEARTBEAT's MAV_AUTOPILOT value chooses; an unknown
autopilot falls back to PX4 (the commands we use are the common ones) and the caller is told
via :attr:`Choice.fallback`.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.errors import UserError
from gcs.link.autopilots.ardupilot import ArduPilotCopterProfile
from gcs.link.autopilots.base import (
    AutopilotProfile,
    CommandSpec,
    Intent,
    ParamSpec,
    Step,
    TakeoffSite,
    UnknownModeError,
)
from gcs.link.autopilots.px4 import PX4Profile

PROFILES: dict[str, type[AutopilotProfile]] = {
    PX4Profile.name: PX4Profile,
    ArduPilotCopterProfile.name: ArduPilotCopterProfile,
}
_BY_AUTOPILOT = {cls.mav_autopilot: cls for cls in PROFILES.values()}
DEFAULT_PROFILE = PX4Profile.name


@dataclass(frozen=True)
class Choice:
    profile: AutopilotProfile
    fallback: bool  # True when the autopilot was not recognised and the default was used


def profile_named(name: str) -> AutopilotProfile:
    """Profile by registry name; :class:`UserError` naming the value otherwise."""
    try:
        return PROFILES[name]()
    except KeyError:
        raise UserError(f"autopilot profile {name!r} unknown (known: {sorted(PROFILES)})") from None


def profile_for(mav_autopilot: int, override: str | None = None) -> Choice:
    """Choose the profile for a vehicle whose HEARTBEAT says ``mav_autopilot``."""
    if override is not None:
        return Choice(profile_named(override), fallback=False)
    cls = _BY_AUTOPILOT.get(mav_autopilot)
    if cls is None:
        return Choice(PROFILES[DEFAULT_PROFILE](), fallback=True)
    return Choice(cls(), fallback=False)


__all__ = [
    "PROFILES",
    "ArduPilotCopterProfile",
    "AutopilotProfile",
    "Choice",
    "CommandSpec",
    "Intent",
    "PX4Profile",
    "ParamSpec",
    "Step",
    "TakeoffSite",
    "UnknownModeError",
    "profile_for",
    "profile_named",
]
