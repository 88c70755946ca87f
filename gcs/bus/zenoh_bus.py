"""The swarm bus on Eclipse Zenoh (peer, client or router mode).

Threading: subscriber and liveliness callbacks run directly on Zenoh's network thread
(``zenoh.handlers.Callback(..., indirect=False)``). Zenoh's default would start one Python
thread per subscriber, non-daemon, that keeps the interpreter from exiting when a program
forgets :meth:`ZenohBus.close`; running on the network thread has no such thread and one
hop less latency, at the price that a slow callback holds up reception — keep callbacks
short (see :mod:`gcs.bus.base`).

Processes: Zenoh and ``fork()`` do not mix. A child forked after its parent opened a
session can open its own but then hangs in ``close``. Start workers with
``multiprocessing.get_context("spawn")`` or as subprocesses. This module refuses, with
:class:`BusForkError`, to open a bus in a forked child of a process that had one, or to use
a bus in another process than the one that opened it.

Quality of service: states and obstacle states are ``DATA`` priority, trajectories,
references, the mission clock, worker tick reports and the assignment ``INTERACTIVE_HIGH``
so that they overtake a flood of states; all use reliable transport with congestion control
``DROP`` (when a link cannot keep up, the newest value replaces the old one rather than
blocking the planner).
"""

from __future__ import annotations

import json
import os
import threading
import time

import zenoh
from zenoh.handlers import Callback

from gcs.bus.base import (
    BusClosedError,
    BusError,
    Closer,
    LivelinessHandler,
    SampleHandler,
    SwarmBus,
)
from gcs.bus.config import BusConfig
from gcs.bus.keys import Topic
from gcs.errors import UserError


class BusForkError(BusError):
    """A Zenoh bus used across ``fork()``."""


class BusOpenError(BusError, UserError):
    """The Zenoh session could not open (bad endpoint, port in use, no router)."""


_PUT_OPTIONS = {
    Topic.VEHICLE_STATE: {"priority": zenoh.Priority.DATA},
    Topic.OBSTACLE_STATE: {"priority": zenoh.Priority.DATA},
    Topic.STATE_BATCH: {"priority": zenoh.Priority.DATA},
    Topic.TRAJECTORY: {"priority": zenoh.Priority.INTERACTIVE_HIGH},
    Topic.REFERENCE: {"priority": zenoh.Priority.INTERACTIVE_HIGH},
    Topic.MISSION_CLOCK: {"priority": zenoh.Priority.INTERACTIVE_HIGH},
    Topic.WORKER_TICK: {"priority": zenoh.Priority.INTERACTIVE_HIGH},
    Topic.ASSIGNMENT: {"priority": zenoh.Priority.INTERACTIVE_HIGH},
}


class _ForkGuard:
    """Which process opened a Zenoh session, and whether this one was forked from it."""

    opened_in_pid: int | None = None

    @classmethod
    def check_can_open(cls) -> None:
        if cls.opened_in_pid is not None and cls.opened_in_pid != os.getpid():
            raise BusForkError(
                f"this process (pid {os.getpid()}) was forked from pid {cls.opened_in_pid}, "
                "which had a Zenoh session open; Zenoh does not survive fork(): start workers "
                "with multiprocessing.get_context('spawn') or as subprocesses")

    @classmethod
    def opened(cls) -> None:
        cls.opened_in_pid = os.getpid()


def zenoh_config(config: BusConfig) -> zenoh.Config:
    """The ``zenoh.Config`` of a :class:`BusConfig` (every field set explicitly)."""
    z = zenoh.Config()
    z.insert_json5("mode", json.dumps(config.mode.value))
    z.insert_json5("listen/endpoints", json.dumps(list(config.listen)))
    z.insert_json5("connect/endpoints", json.dumps(list(config.connect)))
    z.insert_json5("scouting/multicast/enabled", json.dumps(config.multicast_scouting))
    z.insert_json5("transport/link/tx/lease", json.dumps(round(config.lease_s * 1000)))
    z.insert_json5("scouting/delay", json.dumps(round(config.open_delay_s * 1000)))
    return z


class ZenohBus(SwarmBus):
    """A :class:`SwarmBus` on one Zenoh session, opened from a :class:`BusConfig`."""

    def __init__(self, config: BusConfig) -> None:
        _ForkGuard.check_can_open()
        super().__init__(config.fleet)
        self.config = config
        try:
            self._session = zenoh.open(zenoh_config(config))
        except zenoh.ZError as exc:
            raise BusOpenError(
                f"cannot open a Zenoh {config.mode.value} session (listen="
                f"{list(config.listen)}, connect={list(config.connect)}): {exc}") from None
        _ForkGuard.opened()
        self._pid = os.getpid()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._pub_lock = threading.Lock()

    @property
    def zid(self) -> str:
        """This session's Zenoh id (hex)."""
        return str(self._session.zid())

    def connected_count(self) -> int:
        """How many peers and routers this session is connected to now."""
        info = self._session.info
        return len(info.peers_zid()) + len(info.routers_zid())

    def wait_connected(self, timeout_s: float, count: int = 1) -> bool:
        """Wait (polling every 5 ms, at most ``timeout_s``) until ``count`` peers/routers
        are connected."""
        deadline = time.monotonic() + timeout_s
        while self.connected_count() < count:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True

    def _check_process(self) -> None:
        if os.getpid() != self._pid:
            raise BusForkError(f"this bus was opened in pid {self._pid}, not in this process "
                               f"({os.getpid()}): open one bus per process, after spawning")

    def _publisher(self, key: str, topic: Topic) -> zenoh.Publisher:
        publisher = self._publishers.get(key)
        if publisher is None:
            with self._pub_lock:
                publisher = self._publishers.get(key)
                if publisher is None:
                    publisher = self._session.declare_publisher(
                        key, congestion_control=zenoh.CongestionControl.DROP,
                        **_PUT_OPTIONS[topic])
                    self._publishers[key] = publisher
        return publisher

    def _put(self, key: str, payload: bytes, topic: Topic) -> None:
        self._check_process()
        try:
            self._publisher(key, topic).put(payload)
        except zenoh.ZError as exc:
            if self._session.is_closed():
                raise BusClosedError(f"the bus of fleet {self.fleet!r} is closed") from None
            raise BusError(f"publishing on {key} failed: {exc}") from None

    def _has_subscribers(self, key: str) -> bool:
        self._check_process()
        publisher = self._publisher(key, self.keys.parse(key).topic)
        return bool(publisher.matching_status.matching)

    def _subscribe(self, expression: str, on_sample: SampleHandler) -> Closer:
        self._check_process()

        def deliver(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                on_sample(str(sample.key_expr), sample.payload.to_bytes())

        sub = self._session.declare_subscriber(expression, Callback(deliver, indirect=False))
        return sub.undeclare

    def _declare_token(self, key: str) -> Closer:
        self._check_process()
        return self._session.liveliness().declare_token(key).undeclare

    def _subscribe_liveliness(self, expression: str, on_change: LivelinessHandler) -> Closer:
        self._check_process()

        def deliver(sample: zenoh.Sample) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self._session.liveliness().declare_subscriber(
            expression, Callback(deliver, indirect=False), history=True)
        return sub.undeclare

    def close(self) -> None:
        """Undeclare everything and close the session. In a forked child this only marks the
        bus closed: touching the inherited session there would hang."""
        if os.getpid() != self._pid:
            self._closed = True
            return
        super().close()

    def _close_transport(self) -> None:
        with self._pub_lock:
            publishers, self._publishers = list(self._publishers.values()), {}
        for publisher in publishers:
            publisher.undeclare()
        self._session.close()
