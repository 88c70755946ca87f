"""Frozen results of loading a scenario. All positions are local NED metres (down = −height).

Arrays are read-only copies, so a loaded :class:`Scenario` cannot be changed by accident.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from gcs.errors import UserError
from gcs.model.separation import SeparationSpec
from gcs.model.world import World


def frozen_array(values: object, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
    """A read-only float copy of ``values`` (checked against ``shape_tail`` if given)."""
    arr = np.array(values, dtype=float)
    if shape_tail and arr.shape[-len(shape_tail):] != shape_tail:
        raise ValueError(f"expected shape (..., {shape_tail}), got {arr.shape}")
    arr.setflags(write=False)
    return arr


class Autopilot(Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    AUTO = "auto"  # chosen from the HEARTBEAT autopilot field


class LinkScheme(Enum):
    PER_VEHICLE = "per_vehicle"
    SHARED = "shared"
    EXPLICIT = "explicit"


@dataclass(frozen=True)
class FleetSpec:
    """The vehicles: vehicle k spawns at ``spawn_ned_m[k]`` and speaks on ``urls[k]``
    as ``sysids[k]`` (sim instance ``instances[k]``)."""

    count: int
    spawn_ned_m: np.ndarray  # (N, 3)
    urls: tuple[str, ...]
    sysids: tuple[int, ...]
    instances: tuple[int, ...]
    autopilot: Autopilot
    scheme: LinkScheme
    gcs_sysid: int = 255


@dataclass(frozen=True)
class PlanningSpec:
    """Global planning parameters (metres, m/s, m/s², seconds)."""

    voxel_m: float = 0.25
    margin_m: float = 0.15
    vmax_m_s: float = 2.0
    amax_m_s2: float = 2.0
    planner: str = "astar"
    multi: str = "sipp"
    assignment: str = "hungarian"
    seed: int = 0
    time_budget_s: float = 30.0


@dataclass(frozen=True)
class FormationSpec:
    """A pattern placed in a vertical plane.

    ``pattern_xz_m`` is the file's (M, 2) points (x across, z height above the origin);
    ``x_axis_ned`` is the unit NED vector x runs along; ``slots_ned_m`` (M, 3) are the slots.
    """

    name: str
    pattern_path: Path
    pattern_xz_m: np.ndarray
    x_axis: str
    x_axis_ned: np.ndarray
    origin_ned_m: np.ndarray
    slots_ned_m: np.ndarray


@dataclass(frozen=True)
class WaypointSet:
    """Fixed per-vehicle targets: vehicle k flies to ``positions_ned_m[k]``."""

    name: str
    positions_ned_m: np.ndarray  # (N, 3)


class PhaseKind(Enum):
    TAKEOFF = "takeoff"
    FORMATION = "formation"
    WAYPOINTS = "waypoints"
    HOLD = "hold"
    LAND = "land"


@dataclass(frozen=True)
class Phase:
    """One mission phase.

    ``target`` names the formation or waypoint set (None otherwise). For TAKEOFF,
    ``targets_ned_m`` are the climb points above the spawn points; for LAND the landing spots
    on the ground (z = 0) — or None for "below" (land straight down from wherever the fleet is).
    """

    kind: PhaseKind
    hold_s: float = 0.0
    target: str | None = None
    height_m: float | None = None
    targets_ned_m: np.ndarray | None = None
    spots: str | None = None


class OnVehicleLost(Enum):
    """What the mission does when a vehicle goes silent past the liveness timeout."""

    CONTINUE = "continue"  # the others fly on around its last known position
    LAND_ALL = "land_all"  # the mission stops; every vehicle still heard lands


@dataclass(frozen=True)
class MissionSpec:
    phases: tuple[Phase, ...]
    on_vehicle_lost: OnVehicleLost = OnVehicleLost.CONTINUE


@dataclass(frozen=True)
class ClockSpec:
    speedup: float = 1.0


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario (everything in local NED, metres)."""

    name: str
    version: int
    path: Path
    description: str
    fleet: FleetSpec
    world: World
    separation: SeparationSpec
    planning: PlanningSpec
    formations: tuple[FormationSpec, ...]
    waypoints: tuple[WaypointSet, ...]
    mission: MissionSpec
    clock: ClockSpec

    @property
    def ceiling_ned_m(self) -> float:
        """NED z of the ceiling (negative)."""
        return float(self.world.bounds.min_ned_m[2])

    def formation(self, name: str) -> FormationSpec:
        """The formation called ``name`` (UserError naming the file if there is none)."""
        return self._by_name(self.formations, name, "formation")

    def waypoint_set(self, name: str) -> WaypointSet:
        """The waypoint set called ``name`` (UserError naming the file if there is none)."""
        return self._by_name(self.waypoints, name, "waypoint set")

    def _by_name(self, items, name: str, what: str):
        for item in items:
            if item.name == name:
                return item
        have = ", ".join(item.name for item in items) or "none"
        raise UserError(f"{self.path}: no {what} named {name!r} (have: {have})")
