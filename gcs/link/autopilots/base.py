"""One interface for every autopilot family: modes, takeoff/land recipes, parameter encoding.

A profile turns intents ("go offboard", "hold", "land") into MAVLink commands and decodes the
HEARTBEAT's ``(base_mode, custom_mode)`` into a mode name. It knows command numbers and
parameter names, never message fields (those live in :mod:`gcs.link.codec`).
"""

from __future__ import annotations

import math
import struct
from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum

from gcs.link.mavlink_env import mavlink

NAN = math.nan


class Intent(Enum):
    """What the ground station wants a vehicle to do, independent of the autopilot."""

    OFFBOARD = "offboard"  # follow streamed setpoints (PX4 OFFBOARD, ArduPilot GUIDED)
    HOLD = "hold"  # stop and hover where it is
    TAKEOFF = "takeoff"
    LAND = "land"
    RETURN = "return"


@dataclass(frozen=True)
class CommandSpec:
    """A COMMAND_LONG to send: command id and its seven parameters (NaN = unset)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]

    @staticmethod
    def of(command: int, *params: float) -> CommandSpec:
        """``CommandSpec.of(cmd, p1, p2, ...)``; missing trailing parameters are 0."""
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG has 7 parameters, got {len(params)}")
        padded = tuple(float(p) for p in params) + (0.0,) * (7 - len(params))
        return CommandSpec(int(command), padded)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ParamSpec:
    """A parameter to set before a command (e.g. PX4's MIS_TAKEOFF_ALT)."""

    name: str
    value: float
    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32


Step = CommandSpec | ParamSpec


@dataclass(frozen=True)
class TakeoffSite:
    """Where the vehicle stands, for takeoff commands that need absolute values."""

    home_amsl_m: float  # home altitude above mean sea level (HOME_POSITION)
    lat_deg: float  # current position (GLOBAL_POSITION_INT)
    lon_deg: float
    yaw_rad: float  # current heading (ATTITUDE)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.home_amsl_m, self.lat_deg, self.lon_deg,
                                              self.yaw_rad))


class UnknownModeError(ValueError):
    """A mode name the profile does not know."""


class AutopilotProfile(ABC):
    """Base class: subclasses give the mode table and the recipes."""

    #: Short name used in configs and the registry ("px4", "ardupilot").
    name: str = "generic"
    #: MAV_AUTOPILOT value in the HEARTBEAT this profile matches.
    mav_autopilot: int = mavlink.MAV_AUTOPILOT_GENERIC

    @abstractmethod
    def decode_mode(self, base_mode: int, custom_mode: int) -> str:
        """Mode name from a HEARTBEAT (e.g. "OFFBOARD", "AUTO.LOITER", "GUIDED")."""

    @abstractmethod
    def mode_name(self, intent: Intent) -> str:
        """The mode that implements ``intent`` on this autopilot."""

    @abstractmethod
    def set_mode_command(self, mode: str) -> CommandSpec:
        """The DO_SET_MODE that switches to ``mode``; raises :class:`UnknownModeError`."""

    @abstractmethod
    def takeoff_steps(self, height_m: float, site: TakeoffSite | None = None) -> list[Step]:
        """Steps that take an armed vehicle to ``height_m`` above home (metres, > 0).
        ``site`` (when telemetry knows it) lets a recipe give absolute values."""

    def land_steps(self) -> list[Step]:
        """Steps that land the vehicle where it is."""
        return [self.set_mode_command(self.mode_name(Intent.LAND))]

    def hold_steps(self) -> list[Step]:
        """Steps that make the vehicle hover in place."""
        return [self.set_mode_command(self.mode_name(Intent.HOLD))]

    def is_offboard(self, mode: str) -> bool:
        """True when ``mode`` is the mode that follows streamed setpoints."""
        return mode == self.mode_name(Intent.OFFBOARD)

    # Parameter values travel as a float32 field. PX4 copies integer bits into it
    # ("bytewise"); ArduPilot casts ("C cast"). The default here is bytewise.
    def encode_param(self, value: float, param_type: int) -> float:
        """The float that carries ``value`` of MAV_PARAM_TYPE ``param_type`` on the wire."""
        return _bytewise_encode(value, param_type)

    def decode_param(self, wire_value: float, param_type: int) -> float:
        """Inverse of :meth:`encode_param`."""
        return _bytewise_decode(wire_value, param_type)


_INT_FORMATS = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B",
    mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H",
    mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I",
    mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def _bytewise_encode(value: float, param_type: int) -> float:
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return float(value)
    if value != int(value):
        raise ValueError(f"parameter value {value!r} is not an integer (type {param_type})")
    raw = struct.pack(fmt, int(value)).ljust(4, b"\0")
    if _is_signalling_nan(raw):
        raise ValueError(f"parameter value {int(value)} (type {param_type}): its bytes form a "
                         "signalling NaN, which a Python float does not carry unchanged")
    return struct.unpack("<f", raw)[0]


def _is_signalling_nan(raw: bytes) -> bool:
    """Four little-endian bytes that are a float32 signalling NaN (exponent all ones, quiet
    bit clear, mantissa not zero): converting it to a double quiets it, changing the bits."""
    bits = int.from_bytes(raw, "little")
    return (bits >> 23) & 0xFF == 0xFF and not bits & (1 << 22) and bits & 0x3FFFFF != 0


def is_integer_type(param_type: int) -> bool:
    """True for the MAV_PARAM_TYPE integer types (8 to 32 bits)."""
    return param_type in _INT_FORMATS


def _bytewise_decode(wire_value: float, param_type: int) -> float:
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return float(wire_value)
    raw = struct.pack("<f", wire_value)[: struct.calcsize(fmt)]
    return float(struct.unpack(fmt, raw)[0])
