"""Typed, pymavlink-free views of the inbound messages the link uses (made by the codec).

Units and frames are in the names: positions in the vehicle's *own* local NED frame
(``*_own_ned_m``; :mod:`gcs.link.frames` maps them into the fleet frame), vehicle-side time
stamps in seconds since the vehicle booted (``time_boot_s``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.model.vehicle import LandedState


@dataclass(frozen=True, slots=True)
class Heartbeat:
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    armed: bool


@dataclass(frozen=True, slots=True)
class LocalPosition:
    time_boot_s: float
    pos_own_ned_m: np.ndarray  # (3,)
    vel_ned_m_s: np.ndarray  # (3,)


@dataclass(frozen=True, slots=True)
class Attitude:
    time_boot_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class Battery:
    voltage_v: float  # NaN when the vehicle does not report it
    remaining_frac: float  # 0..1, NaN when unknown


@dataclass(frozen=True, slots=True)
class ExtendedState:
    landed: LandedState


@dataclass(frozen=True, slots=True)
class GeodeticPosition:
    """WGS-84 latitude/longitude (degrees) and altitude AMSL (metres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    time_boot_s: float
    geo: GeodeticPosition
    relative_alt_m: float


@dataclass(frozen=True, slots=True)
class HomePosition:
    geo: GeodeticPosition
    pos_own_ned_m: np.ndarray  # home in the vehicle's own local frame


@dataclass(frozen=True, slots=True)
class CommandAck:
    command: int
    result: int  # MAV_RESULT
    progress: int
    target_system: int  # 0 = broadcast
    target_component: int


@dataclass(frozen=True, slots=True)
class ParamValue:
    name: str
    wire_value: float  # as carried; decode with the autopilot profile
    param_type: int
    index: int
    count: int


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int
    text: str


Sample = (
    Heartbeat
    | LocalPosition
    | Attitude
    | Battery
    | ExtendedState
    | GlobalPosition
    | HomePosition
    | CommandAck
    | ParamValue
    | StatusText
)
