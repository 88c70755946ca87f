"""Handles and results of the swarm bus: errors, counters, and open subscriptions/tokens."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

Closer = Callable[[], None]


class BusError(Exception):
    """The bus cannot do what was asked (closed, not subscribed, transport failure)."""


class BusClosedError(BusError):
    pass


class NotSubscribedError(BusError):
    pass


@dataclass(frozen=True)
class BusStats:
    """Counters since the bus opened (a snapshot)."""

    published: int = 0
    received: int = 0  # valid samples delivered
    rejected: int = 0  # samples that did not decode or did not match their key
    stale: int = 0  # valid samples older than the cached one (not cached)
    callback_errors: int = 0  # exceptions raised by user callbacks
    last_error: str = ""


class Subscription:
    """An open subscription or liveliness token; :meth:`close` it (idempotent) or use
    ``with``. The bus closes whatever is still open when it closes."""

    def __init__(self, closer: Closer, on_closed: Closer) -> None:
        self._closer: Closer | None = closer
        self._on_closed = on_closed
        self._lock = threading.Lock()

    @property
    def closed(self) -> bool:
        return self._closer is None

    def close(self) -> None:
        with self._lock:
            closer, self._closer = self._closer, None
        if closer is not None:
            closer()
            self._on_closed()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
