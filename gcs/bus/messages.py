"""The messages of the swarm bus (what :mod:`gcs.bus.wire` encodes) and how a latest-value
cache orders them: per key, the newest by its own time stamp; mission clocks and assignments
by epoch; worker tick reports in arrival order (one publisher per key)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from gcs.model.mission_clock import MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState


@dataclass(frozen=True)
class VehicleTrajectory:
    """A trajectory addressed to one vehicle: what a planning worker publishes. ``worker`` is
    the publishing worker's name (None: not from a worker, e.g. a global reference)."""

    vehicle_id: int
    trajectory: Trajectory
    worker: str | None = None


@dataclass(frozen=True)
class StateBatch:
    """Several vehicles' states in one message, from one publisher (e.g. a link's tick)."""

    source: str
    states: tuple[VehicleState, ...]


@dataclass(frozen=True)
class WorkerTick:
    """A planning worker's report after each tick (its heartbeat).

    ``ticks`` counts its ticks since it started; ``t_s`` is the shared time it planned at
    (the newest state time stamp; None before any state); ``epoch`` the assignment it follows
    (0: none yet); ``vehicles`` the vehicles it plans under that assignment (sorted)."""

    worker: str
    ticks: int
    t_s: float | None
    epoch: int
    vehicles: tuple[int, ...] = ()


@dataclass(frozen=True)
class Assignment:
    """Which worker plans which vehicle, from ``epoch`` on (a higher epoch replaces a lower
    one). A vehicle absent from ``owners`` has no worker: nobody may plan it."""

    epoch: int
    owners: Mapping[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "owners", dict(sorted(self.owners.items())))

    def vehicles_of(self, worker: str) -> tuple[int, ...]:
        """The vehicles ``worker`` plans (sorted)."""
        return tuple(v for v, w in self.owners.items() if w == worker)

    def replaces(self, held: Assignment | None) -> bool:
        """Whether this assignment supersedes ``held`` (none held, or a lower epoch)."""
        return held is None or self.epoch > held.epoch


Message = (VehicleState | VehicleTrajectory | ObstacleState | StateBatch | MissionClock
           | WorkerTick | Assignment)


def ident_of(message: Message) -> int | str | None:
    """What a message is about: vehicle id, obstacle name or batch source (None: the whole
    fleet, as the mission clock)."""
    if isinstance(message, MissionClock | Assignment):
        return None
    if isinstance(message, WorkerTick):
        return message.worker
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
    (:func:`time_of`); for mission clocks and assignments, a strictly higher epoch; a worker's
    tick report always (they arrive in order from their one publisher)."""
    if held is None or isinstance(message, WorkerTick):
        return True
    if isinstance(message, MissionClock | Assignment):
        return message.replaces(held)
    return time_of(message) >= time_of(held)
