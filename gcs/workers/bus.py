"""The publish/subscribe surface the workers need, with an in-memory and a Zenoh implementation.

Interim: ``gcs/bus`` (the SwarmBus of the bus helper) had not landed when the workers were
written; this is the smallest surface they use (``publish(key, payload)``,
``subscribe(key_expr, callback(key, payload))``, ``close()``) so that the switch is one module.

Key expressions are Zenoh's: ``*`` matches one chunk between slashes, ``**`` any number.

* :class:`MemoryBus` — one process, callbacks run synchronously in ``publish`` (unit tests).
* :class:`ZenohBus` — Zenoh sessions. The ground station opens a *router* on a loopback TCP
  endpoint (``tcp/127.0.0.1:PORT``) and every worker a *client* connecting to it, so workers on
  other machines only need that one address (use a routable one, e.g. ``tcp/10.0.0.5:7447``).
  Multicast scouting is off. Zenoh and ``fork()`` do not mix: worker processes are spawned.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from typing import Protocol

Callback = Callable[[str, bytes], None]


class Bus(Protocol):
    def publish(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, callback: Callback) -> object: ...

    def close(self) -> None: ...


def key_matches(key_expr: str, key: str) -> bool:
    """Zenoh-style match of a concrete ``key`` against ``key_expr`` (``*`` / ``**``)."""
    parts = []
    for chunk in key_expr.split("/"):
        if chunk == "**":
            parts.append(".*")
        elif chunk == "*":
            parts.append("[^/]+")
        else:
            parts.append(re.escape(chunk))
    return re.fullmatch("/".join(parts), key) is not None


class MemoryBus:
    """In-process bus: ``publish`` calls every matching subscriber before it returns."""

    def __init__(self) -> None:
        self._subs: list[tuple[str, Callback]] = []
        self._lock = threading.Lock()
        self.published = 0

    def publish(self, key: str, payload: bytes) -> None:
        with self._lock:
            subs = list(self._subs)
        self.published += 1
        for expr, callback in subs:
            if key_matches(expr, key):
                callback(key, bytes(payload))

    def subscribe(self, key_expr: str, callback: Callback) -> object:
        entry = (key_expr, callback)
        with self._lock:
            self._subs.append(entry)
        return entry

    def close(self) -> None:
        with self._lock:
            self._subs.clear()


class ZenohBus:
    """A Zenoh session (``mode`` router, peer or client) with explicit endpoints."""

    def __init__(self, mode: str = "client", listen: tuple[str, ...] = (),
                 connect: tuple[str, ...] = ()) -> None:
        import zenoh  # imported here: unit tests of pure logic need no Zenoh

        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(mode))
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
        config.insert_json5("scouting/multicast/enabled", "false")
        self._session = zenoh.open(config)
        self._subs: list[object] = []
        self._pubs: dict[str, object] = {}

    def publish(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self._session.declare_publisher(key)
        pub.put(payload)

    def subscribe(self, key_expr: str, callback: Callback) -> object:
        def handler(sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        sub = self._session.declare_subscriber(key_expr, handler)
        self._subs.append(sub)
        return sub

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        self._subs.clear()
        self._pubs.clear()
        self._session.close()
