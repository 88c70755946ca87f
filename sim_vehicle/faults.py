"""Fault inputs of a vehicle process: a dead radio, a vehicle gone, lossy or slow links.

``sim-vehicle --fault-port PORT`` (0 = any free port; bound on 127.0.0.1 only, reported as
``fault_port`` in the "ready" line) takes one JSON object per UDP datagram and answers each
with one JSON datagram ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}`` naming the
field and value it refused. Durations and delays are **simulated** seconds (the fleet clock):

- ``{"op": "silence", "instance": 3, "duration_s": 3.0}``: nothing out, nothing in for that
  vehicle; it flies on and runs its failsafes, as a real vehicle with a dead radio would.
- ``{"op": "kill", "instance": 3}``: the vehicle is gone for good: its motors stop, its
  socket closes, it never sends again (``clear`` cannot undo it).
- ``{"op": "drop", "instance": 3, "share": 0.2, "duration_s": 30}``: each outbound and inbound
  datagram of that vehicle is dropped with probability ``share`` (seeded: ``--fault-seed``
  and the instance).
- ``{"op": "delay", "instance": 3, "delay_s": 0.2, "duration_s": 30}``: each of its datagrams,
  both ways, is held ``delay_s`` before it goes on (order kept; released on the process's
  tick, so to within one tick).
- ``{"op": "clear", "instance": 3}``: ends every fault of that vehicle but a kill.

A new fault of a kind replaces the running one of that kind; kinds combine (drop + delay).
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim_vehicle.autopilot.ports import PortError

Peer = tuple[str, int]
FAULT_HOST = "127.0.0.1"
MAX_DELAY_S = 30.0  # simulated; a longer hold is a silence
MAX_REQUEST_BYTES = 4096
OPS = ("silence", "kill", "drop", "delay", "clear")
FIELDS = {"silence": {"duration_s"}, "kill": set(), "drop": {"share", "duration_s"},
          "delay": {"delay_s", "duration_s"}, "clear": set()}


class FaultRequestError(ValueError):
    """A fault request that names a bad field or value (the message says which)."""


@dataclass
class VehicleFaults:
    """The faults of one vehicle, on simulated time ``t_s``; pure logic (no sockets)."""

    instance: int
    rng: np.random.Generator
    killed: bool = False
    silent_until_s: float = -math.inf
    drop_share: float = 0.0
    drop_until_s: float = -math.inf
    delay_s: float = 0.0
    delay_until_s: float = -math.inf
    held_out: deque = field(default_factory=deque)  # (release t_s, data, peer)
    held_in: deque = field(default_factory=deque)  # (release t_s, data, sender)
    dropped_out: int = 0
    dropped_in: int = 0

    def silent(self, t_s: float) -> bool:
        return self.killed or t_s < self.silent_until_s

    def _pass(self, t_s: float, inbound: bool) -> bool:
        """Whether one datagram gets through the silence and drop faults."""
        if self.silent(t_s):
            lost = True
        else:
            lost = t_s < self.drop_until_s and self.rng.random() < self.drop_share
        if lost:
            if inbound:
                self.dropped_in += 1
            else:
                self.dropped_out += 1
        return not lost

    def _hold(self, t_s: float) -> float:
        return self.delay_s if t_s < self.delay_until_s else 0.0

    def outbound(self, t_s: float, data: bytes, peer: Peer) -> list[tuple[bytes, Peer]]:
        """Datagrams to send now for one datagram the vehicle wants to send."""
        if not self._pass(t_s, inbound=False):
            return []
        hold = self._hold(t_s)
        if hold > 0.0 or self.held_out:  # behind a held one: keep the order
            self.held_out.append((t_s + hold, bytes(data), peer))
            return self.release_out(t_s)
        return [(data, peer)]

    def inbound(self, t_s: float, data: bytes, sender: Peer) -> list[tuple[bytes, Peer]]:
        """Datagrams to hand to the vehicle now for one received datagram."""
        if not self._pass(t_s, inbound=True):
            return []
        hold = self._hold(t_s)
        if hold > 0.0 or self.held_in:
            self.held_in.append((t_s + hold, data, sender))
            return self.release_in(t_s)
        return [(data, sender)]

    def release_out(self, t_s: float) -> list[tuple[bytes, Peer]]:
        return _release(self.held_out, t_s, self)

    def release_in(self, t_s: float) -> list[tuple[bytes, Peer]]:
        return _release(self.held_in, t_s, self)

    def apply(self, request: dict, t_s: float) -> dict:
        """Apply a validated request (see :func:`parse_request`); the ack's extra fields."""
        op = request["op"]
        if self.killed:
            raise FaultRequestError(f"instance {self.instance}: was killed (a kill is final)")
        if op == "kill":
            self.killed = True
            self.held_out.clear()
            self.held_in.clear()
            return {}
        if op == "clear":
            self.silent_until_s = self.drop_until_s = self.delay_until_s = -math.inf
            self.drop_share = self.delay_s = 0.0
            return {}  # held datagrams still leave at their release times
        until = t_s + request["duration_s"]
        if op == "silence":
            self.silent_until_s = until
        elif op == "drop":
            self.drop_share, self.drop_until_s = request["share"], until
        elif op == "delay":
            self.delay_s, self.delay_until_s = request["delay_s"], until
        return {"until_sim_s": until}


def _release(held: deque, t_s: float, faults: VehicleFaults) -> list[tuple[bytes, Peer]]:
    out = []
    while held and held[0][0] <= t_s:
        _, data, peer = held.popleft()
        if not faults.silent(t_s):  # silenced or killed while held: lost
            out.append((data, peer))
    return out


def _number(request: dict, name: str, low: float, high: float) -> float:
    value = request.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or not low <= value <= high:
        raise FaultRequestError(f"{name} = {value!r}: must be a number in [{low:g}, {high:g}]")
    return float(value)


def parse_request(data: bytes, instances: set[int]) -> dict:
    """One datagram -> a validated request dict; :class:`FaultRequestError` names the field."""
    try:
        request = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FaultRequestError(f"not a JSON object: {exc}") from exc
    if not isinstance(request, dict):
        raise FaultRequestError(f"not a JSON object: {type(request).__name__}")
    op = request.get("op")
    if op not in OPS:
        raise FaultRequestError(f"op = {op!r}: expected one of {', '.join(OPS)}")
    unknown = set(request) - {"op", "instance"} - FIELDS[op]
    if unknown:
        name = sorted(unknown)[0]
        raise FaultRequestError(f"{name} = {request[name]!r}: not a field of op {op!r}")
    instance = request.get("instance")
    if isinstance(instance, bool) or not isinstance(instance, int) or instance not in instances:
        raise FaultRequestError(f"instance = {instance!r}: not a vehicle of this process "
                                f"({sorted(instances)})")
    out: dict = {"op": op, "instance": instance}
    if "duration_s" in FIELDS[op]:
        out["duration_s"] = _number(request, "duration_s", 0.0, math.inf)
    if op == "drop":
        out["share"] = _number(request, "share", 0.0, 1.0)
    if op == "delay":
        out["delay_s"] = _number(request, "delay_s", 0.0, MAX_DELAY_S)
    return out


class FaultInput:
    """The fault socket of one process and the faults of its vehicles."""

    def __init__(self, port: int, instances: list[int], seed: int,
                 now_s: Callable[[], float]) -> None:
        self.now_s = now_s
        self.vehicles = {i: VehicleFaults(i, np.random.default_rng([seed, i])) for i in instances}
        self.on_kill: Callable[[int], None] = lambda instance: None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((FAULT_HOST, port))
        except OSError as exc:
            sock.close()
            raise PortError(f"--fault-port {port}: cannot bind UDP {FAULT_HOST}:{port}: "
                                 f"{exc.strerror}") from exc
        sock.setblocking(False)
        self.sock = sock
        self.requests = 0
        self.refused = 0

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def serve(self) -> None:
        """Answer every waiting request (one JSON ack datagram each)."""
        while True:
            try:
                data, sender = self.sock.recvfrom(MAX_REQUEST_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue
            self.requests += 1
            reply = self._answer(data)
            with contextlib.suppress(OSError):  # the requester is gone: nothing to tell
                self.sock.sendto(json.dumps(reply).encode(), sender)

    def _answer(self, data: bytes) -> dict:
        try:
            request = parse_request(data, set(self.vehicles))
            vehicle = self.vehicles[request["instance"]]
            extra = vehicle.apply(request, self.now_s())
        except FaultRequestError as exc:
            self.refused += 1
            return {"ok": False, "error": str(exc)}
        if request["op"] == "kill":
            self.on_kill(request["instance"])
        return {"ok": True, "op": request["op"], "instance": request["instance"], **extra}

    def close(self) -> None:
        self.sock.close()
