"""The messages of the swarm bus (what :mod:`gcs.bus.wire` encodes) and how a latest-value
cache orders them: per key, the newest by its own time stamp; mission clocks by epoch."""

from __future__ import annotations

from dataclasses import dataclass

from gcs.model.mission_clock import MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState


@dataclass(frozen=True)
class VehicleTrajectory:
    """A trajectory addressed to one vehicle: what a planning worker publishes."""

    vehicle_id: int
    trajectory: Trajectory


@dataclass(frozen=True)
class StateBatch:
    """Several vehicles' states in one message, from one publisher (e.g. a link's tick)."""

    source: str
    states: tuple[VehicleState, ...]


Message = VehicleState | VehicleTrajectory | ObstacleState | StateBatch | MissionClock


def ident_of(message: Message) -> int | str | None:
    """What a message is about: vehicle id, obstacle name or batch source (None: the whole
    fleet, as the mission clock)."""
    if isinstance(message, MissionClock):
        return None
    if isinstance(message, ObstacleState):
        return message.name
    if isinstance(message, StateBatch):
        return message.source
    return message.vehicle_id


def time_of(message: VehicleState | VehicleTrajectory | ObstacleState) -> float:
    """The time that orders messages of one key: ``t_s``, or a trajectory's start."""
    if isinstance(message, VehicleTrajectory):
        return message.trajectory.t_start_s
    return message.t_s


def supersedes(message: Message, held: Message | None) -> bool:
    """Whether ``message`` replaces ``held`` in a latest-value cache: a newer or equal time
    (:func:`time_of`); for mission clocks, a strictly higher epoch."""
    if held is None:
        return True
    if isinstance(message, MissionClock):
        return message.replaces(held)
    return time_of(message) >= time_of(held)
