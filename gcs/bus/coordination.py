"""Worker coordination on the swarm bus: tick reports and the vehicle → worker assignment.

A mixin of :class:`gcs.bus.base.SwarmBus` (which owns the publishing, the subscriptions and
the latest-value caches it uses). Every planning worker publishes a :class:`WorkerTick` after
each tick on ``swarm/<fleet>/worker/<name>/tick`` (its heartbeat); the ground station's
supervisor publishes the :class:`Assignment` on ``swarm/<fleet>/mission/assignment`` and
re-publishes it periodically (no history, as for the mission clock).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from gcs.bus import wire_workers
from gcs.bus.keys import SwarmKeys, Topic
from gcs.bus.messages import Assignment, WorkerTick
from gcs.bus.subscription import Subscription


class WorkerCoordination(ABC):
    """Tick reports and the assignment (part of :class:`SwarmBus`)."""

    keys: SwarmKeys

    @abstractmethod
    def _publish(self, key: str, payload: bytes, topic: Topic) -> None: ...

    @abstractmethod
    def _subscribe_topic(self, topic: Topic, key: str | None,
                         callback: Callable[[Any], Any] | None) -> Subscription: ...

    @abstractmethod
    def _latest(self, topic: Topic, now_s: float | None,
                max_age_s: float | None) -> dict[Any, Any]: ...

    def publish_worker_tick(self, tick: WorkerTick) -> None:
        """Publish worker ``tick.worker``'s report of its latest tick."""
        self._publish(self.keys.worker_tick(tick.worker), wire_workers.encode_worker_tick(tick),
                      Topic.WORKER_TICK)

    def publish_assignment(self, assignment: Assignment) -> None:
        """Publish which worker plans which vehicle. No history: publish it again
        periodically so that late (or resumed) workers get it; a higher epoch replaces the
        assignment subscribers hold, the same epoch again changes nothing."""
        self._publish(self.keys.assignment(), wire_workers.encode_assignment(assignment),
                      Topic.ASSIGNMENT)

    def subscribe_worker_ticks(self, callback: Callable[[WorkerTick], Any] | None = None
                               ) -> Subscription:
        """Receive every worker's tick reports into :meth:`latest_worker_ticks` and
        ``callback(tick)`` on the transport's thread."""
        return self._subscribe_topic(Topic.WORKER_TICK, None, callback)

    def subscribe_assignment(self, callback: Callable[[Assignment], Any] | None = None
                             ) -> Subscription:
        """Receive the assignment into :meth:`latest_assignment` (the highest epoch seen) and
        ``callback(assignment)`` for every sample, re-publications included."""
        return self._subscribe_topic(Topic.ASSIGNMENT, None, callback)

    def latest_worker_ticks(self) -> dict[str, WorkerTick]:
        """The newest tick report per worker name (in arrival order)."""
        return self._latest(Topic.WORKER_TICK, None, None)

    def latest_assignment(self) -> Assignment | None:
        """The assignment of the highest epoch received (None before any)."""
        return self._latest(Topic.ASSIGNMENT, None, None).get(None)
