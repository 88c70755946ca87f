"""An in-process swarm bus for unit tests of pure logic (no sockets, no threads).

Buses attached to the same :class:`MemoryNetwork` see each other exactly as Zenoh sessions
do (same keys, same wire bytes, same caches, same liveliness rules); the difference is
timing: delivery is synchronous, on the publishing thread, before ``publish_*`` returns.
Closing a bus withdraws its worker tokens, as a process exit does on Zenoh.
"""

from __future__ import annotations

import itertools
import threading

from gcs.bus.base import Closer, LivelinessHandler, SampleHandler, SwarmBus
from gcs.bus.config import DEFAULT_FLEET
from gcs.bus.keys import Topic, matches


class MemoryNetwork:
    """The shared medium of several :class:`MemoryBus` instances (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._ids = itertools.count()
        self._subscribers: dict[int, tuple[str, SampleHandler]] = {}
        self._watchers: dict[int, tuple[str, LivelinessHandler]] = {}
        self._tokens: dict[int, str] = {}

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            targets = [h for expr, h in self._subscribers.values() if matches(expr, key)]
        for handler in targets:
            handler(key, payload)

    def has_subscribers(self, key: str) -> bool:
        with self._lock:
            return any(matches(expr, key) for expr, _ in self._subscribers.values())

    def subscribe(self, expression: str, handler: SampleHandler) -> Closer:
        ident = next(self._ids)
        with self._lock:
            self._subscribers[ident] = (expression, handler)
        return lambda: self._drop(self._subscribers, ident)

    def declare_token(self, key: str) -> Closer:
        ident = next(self._ids)
        with self._lock:
            self._tokens[ident] = key
        self._notify(key, alive=True)

        def undeclare() -> None:
            with self._lock:
                present = self._tokens.pop(ident, None) is not None
            if present:
                self._notify(key, alive=False)

        return undeclare

    def subscribe_liveliness(self, expression: str, handler: LivelinessHandler) -> Closer:
        ident = next(self._ids)
        with self._lock:
            self._watchers[ident] = (expression, handler)
            existing = [k for k in self._tokens.values() if matches(expression, k)]
        for key in existing:
            handler(key, True)
        return lambda: self._drop(self._watchers, ident)

    def _notify(self, key: str, *, alive: bool) -> None:
        with self._lock:
            targets = [h for expr, h in self._watchers.values() if matches(expr, key)]
        for handler in targets:
            handler(key, alive)

    def _drop(self, table: dict, ident: int) -> None:
        with self._lock:
            table.pop(ident, None)


class MemoryBus(SwarmBus):
    """A :class:`SwarmBus` on a :class:`MemoryNetwork` (a private one if none is given)."""

    def __init__(self, network: MemoryNetwork | None = None, fleet: str = DEFAULT_FLEET) -> None:
        super().__init__(fleet)
        self.network = network if network is not None else MemoryNetwork()

    def _put(self, key: str, payload: bytes, topic: Topic) -> None:
        self.network.put(key, payload)

    def _subscribe(self, expression: str, on_sample: SampleHandler) -> Closer:
        return self.network.subscribe(expression, on_sample)

    def _declare_token(self, key: str) -> Closer:
        return self.network.declare_token(key)

    def _subscribe_liveliness(self, expression: str, on_change: LivelinessHandler) -> Closer:
        return self.network.subscribe_liveliness(expression, on_change)

    def _has_subscribers(self, key: str) -> bool:
        return self.network.has_subscribers(key)

    def _close_transport(self) -> None:
        """Nothing to release: subscriptions and tokens closed with the bus."""
