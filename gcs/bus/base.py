"""The swarm bus API, :class:`SwarmBus`: what planning workers, the link and monitors share.

All behaviour — encoding, key/payload checks, latest-value caches (newest per key by its own
time stamp; the mission clock by epoch), liveliness bookkeeping (:mod:`gcs.bus.liveliness`),
isolation of bad samples and raising callbacks — lives here, on six transport primitives
(two of them, the liveliness ones, declared in :mod:`gcs.bus.liveliness`) that
:class:`~gcs.bus.memory_bus.MemoryBus` and :class:`~gcs.bus.zenoh_bus.ZenohBus` implement;
both have the semantics of docs/bus.md.

Threading: callbacks run on the transport's receive thread (Zenoh: its network thread; memory
bus: the publishing thread). Keep them short — store, signal, return — and plan on your own
thread from :meth:`SwarmBus.latest_states` and friends, which are thread-safe (one lock, held
only to copy); :meth:`SwarmBus.wait_for` blocks until a predicate over the caches holds.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from abc import abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, Self

from gcs.bus import wire
from gcs.bus.coordination import WorkerCoordination
from gcs.bus.keys import InvalidKeyError, SwarmKeys, Topic
from gcs.bus.liveliness import LivelinessHandler, WorkerLiveliness
from gcs.bus.messages import Message, ident_of, supersedes, time_of
from gcs.bus.subscription import (
    BusClosedError,
    BusError,
    BusStats,
    Closer,
    NotSubscribedError,
    Subscription,
)
from gcs.bus.wire import Kind, StateBatch, VehicleTrajectory, WireError
from gcs.model.mission_clock import MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState

log = logging.getLogger("gcs.bus")
__all__ = ["BusClosedError", "BusError", "BusStats", "Closer", "LivelinessHandler",
           "NotSubscribedError", "SampleHandler", "Subscription", "SwarmBus"]

SampleHandler = Callable[[str, bytes], None]  # (key, payload)

_KIND = {Topic.VEHICLE_STATE: Kind.VEHICLE_STATE, Topic.TRAJECTORY: Kind.TRAJECTORY,
         Topic.REFERENCE: Kind.TRAJECTORY, Topic.STATE_BATCH: Kind.STATE_BATCH,
         Topic.OBSTACLE_STATE: Kind.OBSTACLE_STATE, Topic.MISSION_CLOCK: Kind.MISSION_CLOCK,
         Topic.WORKER_TICK: Kind.WORKER_TICK, Topic.ASSIGNMENT: Kind.ASSIGNMENT}
_SUBSCRIBE_CALL = {Topic.VEHICLE_STATE: "subscribe_states",
                   Topic.TRAJECTORY: "subscribe_trajectories",
                   Topic.REFERENCE: "subscribe_references",
                   Topic.OBSTACLE_STATE: "subscribe_obstacles",
                   Topic.MISSION_CLOCK: "subscribe_mission_clock",
                   Topic.WORKER_TICK: "subscribe_worker_ticks",
                   Topic.ASSIGNMENT: "subscribe_assignment"}
_LOGGED_REJECTS = 20  # log the first rejects in full, then only count them


class SwarmBus(WorkerLiveliness, WorkerCoordination):
    """Publish/subscribe of swarm state for one fleet, plus worker liveliness, tick reports
    and the vehicle → worker assignment."""

    def __init__(self, fleet: str) -> None:
        self.keys = SwarmKeys(fleet)
        self._cond = threading.Condition(threading.RLock())
        self._caches: dict[Topic, dict[int | str | None, Message]] = {
            t: {} for t in _KIND if t is not Topic.STATE_BATCH}  # batches fill VEHICLE_STATE
        self._subscribed: dict[Topic, int] = dict.fromkeys(Topic, 0)
        self._workers: set[str] = set()
        self._own_workers: set[str] = set()
        self._counts = dict.fromkeys(("published", "received", "rejected", "stale",
                                      "callback_errors"), 0)
        self._last_error = ""
        self._open: dict[int, Subscription] = {}
        self._ids = itertools.count()
        self._closed = False

    @property
    def fleet(self) -> str:
        return self.keys.fleet

    # ------------------------------------------------------------------- transport primitives
    @abstractmethod
    def _put(self, key: str, payload: bytes, topic: Topic) -> None:
        """Send ``payload`` on concrete ``key``."""

    @abstractmethod
    def _subscribe(self, expression: str, on_sample: SampleHandler) -> Closer:
        """Call ``on_sample(key, payload)`` for every sample matching ``expression``."""

    @abstractmethod
    def _has_subscribers(self, key: str) -> bool:
        """Whether a subscription anywhere (this bus included) matches concrete ``key``."""

    @abstractmethod
    def _close_transport(self) -> None:
        """Release the transport; called once, after every subscription has closed."""

    # ---------------------------------------------------------------------------- publishing
    def publish_state(self, state: VehicleState) -> None:
        """Publish a vehicle's state on ``swarm/<fleet>/vehicle/<id>/state``."""
        self._publish(self.keys.vehicle_state(state.vehicle_id), wire.encode_state(state),
                      Topic.VEHICLE_STATE)

    def publish_states(self, states: Sequence[VehicleState], source: str = "link") -> None:
        """Publish several vehicles' states as one sample on
        ``swarm/<fleet>/vehicles/<source>/states`` (one Zenoh sample per tick instead of one
        per vehicle: much cheaper fan-in). Subscribers see them as individual states."""
        self._publish(self.keys.state_batch(source), wire.encode_states(source, states),
                      Topic.STATE_BATCH)

    def publish_trajectory(self, vehicle_id: int, trajectory: Trajectory,
                           worker: str | None = None) -> None:
        """Publish the trajectory planned for ``vehicle_id`` (by planning worker ``worker``:
        the bridge takes a vehicle's trajectories only from its assigned worker)."""
        self._publish(self.keys.trajectory(vehicle_id),
                      wire.encode_trajectory(vehicle_id, trajectory, worker), Topic.TRAJECTORY)

    def publish_reference(self, vehicle_id: int, reference: Trajectory) -> None:
        """Publish the global reference the local planner of ``vehicle_id`` should track.
        There is no history: a planner that joins later sees the next publication, so
        publish references again periodically (or on every replan)."""
        self._publish(self.keys.reference(vehicle_id),
                      wire.encode_trajectory(vehicle_id, reference), Topic.REFERENCE)

    def publish_obstacle(self, obstacle: ObstacleState) -> None:
        """Publish a moving obstacle's state on ``swarm/<fleet>/obstacle/<name>/state``."""
        self._publish(self.keys.obstacle_state(obstacle.name), wire.encode_obstacle(obstacle),
                      Topic.OBSTACLE_STATE)

    def publish_mission_clock(self, clock: MissionClock) -> None:
        """Publish the mission clock on ``swarm/<fleet>/mission/clock``. No history: publish
        it again periodically so that late subscribers get it (a higher ``epoch`` replaces
        the clock subscribers hold; the same epoch again changes nothing)."""
        self._publish(self.keys.mission_clock(), wire.encode_mission_clock(clock),
                      Topic.MISSION_CLOCK)

    def _publish(self, key: str, payload: bytes, topic: Topic) -> None:
        self._check_open()
        self._put(key, payload, topic)
        with self._cond:
            self._counts["published"] += 1

    # --------------------------------------------------------------------------- subscribing
    def subscribe_states(self, callback: Callable[[VehicleState], Any] | None = None, *,
                         vehicle_id: int | None = None) -> Subscription:
        """Receive vehicle states (all, or one vehicle's) into :meth:`latest_states` and, if
        given, ``callback(state)`` on the transport's thread — published one by one or in
        batches (:meth:`publish_states`)."""
        ident = None if vehicle_id is None else self.keys.vehicle_state(vehicle_id)
        return self._subscribe_topic(Topic.VEHICLE_STATE, ident, callback, batches=True,
                                     only=vehicle_id)

    def subscribe_trajectories(
            self, callback: Callable[[VehicleTrajectory], Any] | None = None, *,
            vehicle_id: int | None = None) -> Subscription:
        """Receive trajectories into :meth:`latest_trajectories` and ``callback``."""
        ident = None if vehicle_id is None else self.keys.trajectory(vehicle_id)
        return self._subscribe_topic(Topic.TRAJECTORY, ident, callback)

    def subscribe_references(
            self, callback: Callable[[VehicleTrajectory], Any] | None = None, *,
            vehicle_id: int | None = None) -> Subscription:
        """Receive global references into :meth:`latest_references` and ``callback``."""
        ident = None if vehicle_id is None else self.keys.reference(vehicle_id)
        return self._subscribe_topic(Topic.REFERENCE, ident, callback)

    def subscribe_obstacles(self, callback: Callable[[ObstacleState], Any] | None = None, *,
                            name: str | None = None) -> Subscription:
        """Receive obstacle states into :meth:`latest_obstacles` and ``callback``."""
        ident = None if name is None else self.keys.obstacle_state(name)
        return self._subscribe_topic(Topic.OBSTACLE_STATE, ident, callback)

    def subscribe_mission_clock(self, callback: Callable[[MissionClock], Any] | None = None
                                ) -> Subscription:
        """Receive the mission clock into :meth:`latest_mission_clock` (the highest epoch
        seen) and ``callback(clock)`` for every sample, re-publications included."""
        return self._subscribe_topic(Topic.MISSION_CLOCK, None, callback)

    def _subscribe_topic(self, topic: Topic, key: str | None,
                         callback: Callable[[Any], Any] | None, *, batches: bool = False,
                         only: int | None = None) -> Subscription:
        self._check_open()
        sources = [(topic, key if key is not None else self.keys.all_of(topic))]
        if batches:
            sources.append((Topic.STATE_BATCH, self.keys.all_of(Topic.STATE_BATCH)))
        with self._cond:
            self._subscribed[topic] += 1
        closers: list[Closer] = []
        try:
            for source_topic, expression in sources:
                closers.append(self._subscribe(
                    expression, lambda k, p, t=source_topic: self._on_sample(
                        t, k, p, callback, only)))
        except BaseException:
            for closer in closers:
                closer()
            with self._cond:
                self._subscribed[topic] -= 1
            raise
        def close_all() -> None:
            for closer in closers:
                closer()

        return self._track(close_all)

    def _on_sample(self, topic: Topic, key: str, payload: bytes,
                   callback: Callable[[Any], Any] | None, only: int | None) -> None:
        """Runs on the transport's thread: must never raise."""
        try:
            parsed = self.keys.parse(key)
            if parsed.topic is not topic:
                raise InvalidKeyError(f"{key} is not a {topic.value} key")
            message = wire.decode(payload, expect=_KIND[topic])
            ident = ident_of(message)
            expected = parsed.name if parsed.vehicle_id is None else parsed.vehicle_id
            if ident != expected:
                raise WireError(f"the payload is for {ident!r}, not {expected!r}")
        except (WireError, InvalidKeyError) as exc:
            self._count_reject(key, exc)
            return
        if isinstance(message, StateBatch):
            topic = Topic.VEHICLE_STATE
            messages = [s for s in message.states if only is None or s.vehicle_id == only]
        else:
            messages = [message]
        with self._cond:
            cache = self._caches[topic]
            for m in messages:
                ident = ident_of(m)
                if supersedes(m, cache.get(ident)):
                    cache[ident] = m
                else:
                    self._counts["stale"] += 1
            self._counts["received"] += len(messages)
            self._cond.notify_all()
        if callback is not None:
            for m in messages:
                self._run_callback(callback, (m,), key)

    def _count_reject(self, key: str, exc: Exception) -> None:
        text = f"rejected a sample on {key}: {exc}"
        with self._cond:
            self._counts["rejected"] += 1
            self._last_error = text
            count = self._counts["rejected"]
        if count <= _LOGGED_REJECTS:
            log.warning("%s%s", text, " (further rejects only counted)"
                        if count == _LOGGED_REJECTS else "")

    def _run_callback(self, callback: Callable[..., Any], args: tuple[Any, ...], key: str) -> None:
        try:
            callback(*args)
        except Exception as exc:  # a callback's bug must not kill the transport's thread
            with self._cond:
                self._counts["callback_errors"] += 1
                self._last_error = f"callback on {key} raised {exc!r}"
            log.exception("bus callback on %s raised", key)

    # ------------------------------------------------------------------------ latest values
    def latest_states(self, *, now_s: float | None = None,
                      max_age_s: float | None = None) -> dict[int, VehicleState]:
        """Newest state per vehicle id; with ``now_s`` and ``max_age_s``, only the states
        stamped within ``max_age_s`` seconds before ``now_s`` (shared clock)."""
        return self._latest(Topic.VEHICLE_STATE, now_s, max_age_s)

    def latest_trajectories(self) -> dict[int, Trajectory]:
        """Newest (by start time) trajectory per vehicle id."""
        return {k: m.trajectory for k, m in self._latest(Topic.TRAJECTORY, None, None).items()}

    def latest_references(self) -> dict[int, Trajectory]:
        """Newest (by start time) global reference per vehicle id."""
        return {k: m.trajectory for k, m in self._latest(Topic.REFERENCE, None, None).items()}

    def latest_obstacles(self, *, now_s: float | None = None,
                         max_age_s: float | None = None) -> dict[str, ObstacleState]:
        """Newest state per moving obstacle name (optionally only the fresh ones)."""
        return self._latest(Topic.OBSTACLE_STATE, now_s, max_age_s)

    def latest_mission_clock(self) -> MissionClock | None:
        """The mission clock of the highest epoch received (None before any)."""
        return self._latest(Topic.MISSION_CLOCK, None, None).get(None)

    def _latest(self, topic: Topic, now_s: float | None,
                max_age_s: float | None) -> dict[Any, Any]:
        if (now_s is None) != (max_age_s is None):
            raise ValueError("give both now_s and max_age_s, or neither")
        with self._cond:
            if self._subscribed[topic] == 0:
                raise NotSubscribedError(f"no {topic.value} subscription on this bus: call "
                                         f"{_SUBSCRIBE_CALL[topic]}() first")
            items = dict(self._caches[topic])
        if now_s is None:
            return items
        return {k: m for k, m in items.items() if time_of(m) >= now_s - max_age_s}

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Block until ``predicate()`` holds (re-checked after each received sample or
        liveliness change) or ``timeout_s`` passes; returns the predicate's last value."""
        with self._cond:
            return bool(self._cond.wait_for(predicate, timeout=timeout_s))

    def wait_subscribed(self, key: str, timeout_s: float) -> bool:
        """Wait (polling every 2 ms, at most ``timeout_s``) until some subscription matches
        concrete ``key`` (e.g. ``bus.keys.trajectory(3)``): publications before that are
        lost, as Zenoh routes only to declared subscribers."""
        self._check_open()
        if self.keys.parse(key).topic is Topic.WORKER_ALIVE:
            raise ValueError(f"{key} is a liveliness key; tokens have no subscribers to wait for")
        deadline = time.monotonic() + timeout_s
        while not self._has_subscribers(key):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.002)
        return True

    # ------------------------------------------------------------------------------ lifecycle
    def stats(self) -> BusStats:
        with self._cond:
            return BusStats(**self._counts, last_error=self._last_error)

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosedError(f"the bus of fleet {self.fleet!r} is closed")

    def _track(self, closer: Closer) -> Subscription:
        ident = next(self._ids)
        sub = Subscription(closer, lambda: self._open.pop(ident, None))
        with self._cond:
            self._open[ident] = sub
        return sub

    def close(self) -> None:
        """Undeclare every subscription and token, then release the transport (idempotent)."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            still_open = list(self._open.values())
        for sub in reversed(still_open):
            sub.close()
        self._close_transport()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
