"""Every Zenoh key expression of the swarm bus, in one place.

Layout (``<fleet>`` and names are single key chunks: letters, digits, ``_`` and ``-``)::

    swarm/<fleet>/vehicle/<id>/state         VehicleState of vehicle <id> (decimal sysid)
    swarm/<fleet>/vehicle/<id>/trajectory    Trajectory planned for vehicle <id> (local planner)
    swarm/<fleet>/vehicle/<id>/reference     its global reference (mission → local planner)
    swarm/<fleet>/vehicles/<source>/states   StateBatch: many vehicles' states from <source>
    swarm/<fleet>/obstacle/<name>/state      ObstacleState of moving obstacle <name>
    swarm/<fleet>/worker/<name>/alive        liveliness token of planning worker <name>
    swarm/<fleet>/worker/<name>/tick         WorkerTick: worker <name>'s report per tick
    swarm/<fleet>/mission/clock              MissionClock: plan time = shared time - offset
    swarm/<fleet>/mission/assignment         Assignment: which worker plans which vehicle

Most keys name a vehicle, obstacle, source or worker; the mission clock and the assignment are
one per fleet (four chunks, no name).

Subscriptions use ``*`` (exactly one chunk) in place of an id or name. :func:`matches`
implements that subset of Zenoh's key-expression matching for the in-memory bus.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from enum import Enum

ROOT = "swarm"
MAX_VEHICLE_ID = 0xFFFF  # the wire carries vehicle ids as uint16
_CHUNK = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class InvalidKeyError(ValueError):
    """A fleet, worker or obstacle name, vehicle id or key that the bus cannot use."""


class Topic(Enum):
    """What a key carries."""

    VEHICLE_STATE = "vehicle_state"
    TRAJECTORY = "trajectory"
    REFERENCE = "reference"
    STATE_BATCH = "state_batch"
    OBSTACLE_STATE = "obstacle_state"
    WORKER_ALIVE = "worker_alive"
    WORKER_TICK = "worker_tick"
    MISSION_CLOCK = "mission_clock"
    ASSIGNMENT = "assignment"


# (collection chunk, leaf chunk) of each topic
_LAYOUT: dict[Topic, tuple[str, str]] = {
    Topic.VEHICLE_STATE: ("vehicle", "state"),
    Topic.TRAJECTORY: ("vehicle", "trajectory"),
    Topic.REFERENCE: ("vehicle", "reference"),
    Topic.STATE_BATCH: ("vehicles", "states"),
    Topic.OBSTACLE_STATE: ("obstacle", "state"),
    Topic.WORKER_ALIVE: ("worker", "alive"),
    Topic.WORKER_TICK: ("worker", "tick"),
}
_BY_LAYOUT = {v: k for k, v in _LAYOUT.items()}
# topics with one key per fleet: (collection chunk, leaf chunk), no ident between them
_FLEET_WIDE: dict[Topic, tuple[str, str]] = {Topic.MISSION_CLOCK: ("mission", "clock"),
                                             Topic.ASSIGNMENT: ("mission", "assignment")}
_BY_FLEET_WIDE = {v: k for k, v in _FLEET_WIDE.items()}


def check_name(what: str, name: str) -> str:
    """``name`` if it is a usable key chunk, else :class:`InvalidKeyError` naming ``what``."""
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise InvalidKeyError(
            f"{what} {name!r} must be 1-64 characters of letters, digits, '_' or '-'")
    return name


def check_vehicle_id(vehicle_id: int) -> int:
    if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, int) or not (
            0 <= vehicle_id <= MAX_VEHICLE_ID):
        raise InvalidKeyError(f"vehicle id {vehicle_id!r} must be an int in 0..{MAX_VEHICLE_ID}")
    return vehicle_id


@dataclass(frozen=True)
class ParsedKey:
    """A concrete key split into its topic and the vehicle id or the name it is about."""

    topic: Topic
    vehicle_id: int | None = None
    name: str | None = None


@dataclass(frozen=True)
class SwarmKeys:
    """The keys of one fleet."""

    fleet: str

    def __post_init__(self) -> None:
        check_name("fleet name", self.fleet)

    def _key(self, topic: Topic, ident: str) -> str:
        collection, leaf = _LAYOUT[topic]
        return f"{ROOT}/{self.fleet}/{collection}/{ident}/{leaf}"

    def vehicle_state(self, vehicle_id: int) -> str:
        return self._key(Topic.VEHICLE_STATE, str(check_vehicle_id(vehicle_id)))

    def trajectory(self, vehicle_id: int) -> str:
        return self._key(Topic.TRAJECTORY, str(check_vehicle_id(vehicle_id)))

    def reference(self, vehicle_id: int) -> str:
        return self._key(Topic.REFERENCE, str(check_vehicle_id(vehicle_id)))

    def state_batch(self, source: str) -> str:
        return self._key(Topic.STATE_BATCH, check_name("batch source", source))

    def obstacle_state(self, name: str) -> str:
        return self._key(Topic.OBSTACLE_STATE, check_name("obstacle name", name))

    def worker_alive(self, name: str) -> str:
        return self._key(Topic.WORKER_ALIVE, check_name("worker name", name))

    def worker_tick(self, name: str) -> str:
        return self._key(Topic.WORKER_TICK, check_name("worker name", name))

    def mission_clock(self) -> str:
        return self._fleet_wide(Topic.MISSION_CLOCK)

    def assignment(self) -> str:
        return self._fleet_wide(Topic.ASSIGNMENT)

    def _fleet_wide(self, topic: Topic) -> str:
        collection, leaf = _FLEET_WIDE[topic]
        return f"{ROOT}/{self.fleet}/{collection}/{leaf}"

    def all_of(self, topic: Topic) -> str:
        """The subscription expression for every vehicle/obstacle/worker of ``topic`` (the
        one key of a fleet-wide topic such as the mission clock)."""
        if topic in _FLEET_WIDE:
            return self._fleet_wide(topic)
        return self._key(topic, "*")

    def parse(self, key: str) -> ParsedKey:
        """Split a concrete key of this fleet; :class:`InvalidKeyError` for anything else.
        (Memoised: a receiver parses the same few hundred keys over and over.)"""
        return _parse(self.fleet, str(key))


@functools.lru_cache(maxsize=4096)
def _parse(fleet: str, key: str) -> ParsedKey:
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[1] == fleet:
        wide = _BY_FLEET_WIDE.get((parts[2], parts[3]))
        if wide is None:
            raise InvalidKeyError(f"key {key!r} has no known topic")
        return ParsedKey(wide)
    if len(parts) != 5 or parts[0] != ROOT or parts[1] != fleet:
        raise InvalidKeyError(f"key {key!r} is not a key of fleet {fleet!r}")
    topic = _BY_LAYOUT.get((parts[2], parts[4]))
    if topic is None:
        raise InvalidKeyError(f"key {key!r} has no known topic")
    ident = parts[3]
    if _LAYOUT[topic][0] == "vehicle":
        if not ident.isdigit() or (len(ident) > 1 and ident[0] == "0"):
            raise InvalidKeyError(f"key {key!r}: vehicle id {ident!r} is not a decimal id")
        return ParsedKey(topic, vehicle_id=check_vehicle_id(int(ident)))
    return ParsedKey(topic, name=check_name(f"{parts[2]} name", ident))


def matches(expression: str, key: str) -> bool:
    """Whether concrete ``key`` matches ``expression`` where ``*`` stands for exactly one
    chunk and ``**`` for any number of chunks (the subset of Zenoh key expressions used here)."""
    return _match(expression.split("/"), key.split("/"))


def _match(expr: list[str], key: list[str]) -> bool:
    if not expr:
        return not key
    head = expr[0]
    if head == "**":
        return any(_match(expr[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _match(expr[1:], key[1:])
