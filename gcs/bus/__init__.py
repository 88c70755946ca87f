"""The swarm bus: vehicle states, trajectories, obstacle states, the mission clock, worker
liveliness, tick reports and the vehicle → worker assignment, shared between the ground
station's processes (and machines) over Zenoh — see docs/bus.md.

``MemoryBus`` is the in-process stand-in for unit tests; ``ZenohBus`` (imported from
:mod:`gcs.bus.zenoh_bus`) is the real one.
"""

from gcs.bus.base import (
    BusClosedError,
    BusError,
    BusStats,
    NotSubscribedError,
    Subscription,
    SwarmBus,
)
from gcs.bus.config import BusConfig, BusConfigError, BusMode
from gcs.bus.keys import InvalidKeyError, SwarmKeys, Topic
from gcs.bus.memory_bus import MemoryBus, MemoryNetwork
from gcs.bus.wire import Assignment, StateBatch, VehicleTrajectory, WireError, WorkerTick

__all__ = [
    "Assignment", "BusClosedError", "BusConfig", "BusConfigError", "BusError", "BusMode",
    "BusStats",
    "InvalidKeyError", "MemoryBus", "MemoryNetwork", "NotSubscribedError", "StateBatch",
    "Subscription", "SwarmBus", "SwarmKeys", "Topic", "VehicleTrajectory", "WireError",
    "WorkerTick",
]
