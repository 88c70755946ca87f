"""Worker liveliness on the swarm bus: tokens that planning workers declare, and who is alive.

A mixin of :class:`gcs.bus.base.SwarmBus` (which owns the lock, the counters and the
subscription bookkeeping it uses); the two liveliness transport primitives are declared here.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from gcs.bus.keys import InvalidKeyError, SwarmKeys, Topic
from gcs.bus.subscription import BusError, Closer, NotSubscribedError, Subscription

LivelinessHandler = Callable[[str, bool], None]  # (key, alive)


class WorkerLiveliness(ABC):
    """Declare planning workers and follow which are alive (part of :class:`SwarmBus`)."""

    keys: SwarmKeys
    _cond: threading.Condition
    _workers: set[str]
    _own_workers: set[str]
    _subscribed: dict[Topic, int]

    @abstractmethod
    def _declare_token(self, key: str) -> Closer:
        """Declare a liveliness token on ``key``, alive until the closer runs."""

    @abstractmethod
    def _subscribe_liveliness(self, expression: str, on_change: LivelinessHandler) -> Closer:
        """Call ``on_change(key, alive)`` for tokens matching ``expression``, the ones that
        already exist included."""

    @abstractmethod
    def _check_open(self) -> None: ...

    @abstractmethod
    def _track(self, closer: Closer) -> Subscription: ...

    @abstractmethod
    def _count_reject(self, key: str, exc: Exception) -> None: ...

    @abstractmethod
    def _run_callback(self, callback: Callable[..., Any], args: tuple[Any, ...],
                      key: str) -> None: ...

    def declare_worker(self, name: str) -> Subscription:
        """Announce planning worker ``name`` until the returned token closes, the bus closes
        or the process dies. Names must be unique in the fleet."""
        self._check_open()
        key = self.keys.worker_alive(name)
        with self._cond:
            if name in self._own_workers:
                raise BusError(f"worker {name!r} is already declared on this bus")
            self._own_workers.add(name)
        try:
            closer = self._declare_token(key)
        except BaseException:
            with self._cond:
                self._own_workers.discard(name)
            raise

        def undeclare() -> None:
            closer()
            with self._cond:
                self._own_workers.discard(name)

        return self._track(undeclare)

    def subscribe_workers(self, callback: Callable[[str, bool], Any] | None = None
                          ) -> Subscription:
        """Follow which workers are alive (:meth:`alive_workers`); ``callback(name, alive)``
        on each change. Workers alive before the call are reported too."""
        self._check_open()
        with self._cond:
            self._subscribed[Topic.WORKER_ALIVE] += 1
        closer = self._subscribe_liveliness(
            self.keys.all_of(Topic.WORKER_ALIVE),
            lambda key, alive: self._on_liveliness(key, alive, callback))
        return self._track(closer)

    def _on_liveliness(self, key: str, alive: bool,
                       callback: Callable[[str, bool], Any] | None) -> None:
        try:
            parsed = self.keys.parse(key)
            if parsed.topic is not Topic.WORKER_ALIVE or parsed.name is None:
                raise InvalidKeyError(f"{key} is not a worker liveliness key")
        except InvalidKeyError as exc:
            self._count_reject(key, exc)
            return
        name = parsed.name
        with self._cond:
            changed = (name in self._workers) != alive
            if alive:
                self._workers.add(name)
            else:
                self._workers.discard(name)
            self._cond.notify_all()
        if changed and callback is not None:
            self._run_callback(callback, (name, alive), key)

    def alive_workers(self) -> frozenset[str]:
        """Names of the workers whose tokens are alive (needs :meth:`subscribe_workers`)."""
        with self._cond:
            if self._subscribed[Topic.WORKER_ALIVE] == 0:
                raise NotSubscribedError("no worker subscription on this bus: call "
                                         "subscribe_workers() first")
            return frozenset(self._workers)
