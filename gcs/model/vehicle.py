"""What the ground station knows of one vehicle, as pure types (local NED)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class LandedState(Enum):
    UNKNOWN = "unknown"
    ON_GROUND = "on_ground"
    IN_AIR = "in_air"
    TAKEOFF = "takeoff"
    LANDING = "landing"


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of one vehicle in the fleet's common local NED frame.

    ``t_s`` is the fleet's simulated/shared clock time of the sample (seconds).
    """

    vehicle_id: int
    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    yaw_rad: float = float("nan")
    armed: bool = False
    mode: str = ""
    landed: LandedState = LandedState.UNKNOWN
