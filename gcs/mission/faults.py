"""Fault injection: a scripted schedule of failures, run during a flight (``gcs fly --faults``).

A fault file is TOML, one ``[[fault]]`` table per fault::

    [[fault]]
    at_s = 20.0            # shared (simulated) seconds after the mission starts (takeoff)
    kind = "kill_worker"   # see KINDS
    worker = 0             # kill_worker / stop_worker / continue_worker: index in the pool
    [[fault]]
    at_s = 25.0
    kind = "drop_packets"
    vehicle = 3            # sysid: silence_vehicle / kill_vehicle / drop / delay
    share = 0.2            # drop_packets: share of its datagrams, both ways, in [0, 1]
    duration_s = 30.0      # silence / drop / delay / stall: how long (simulated s; stall: wall)

Kinds: ``kill_worker`` (SIGKILL), ``stop_worker`` (SIGSTOP), ``continue_worker`` (SIGCONT) —
a planner worker process, by the PID the pool started; ``silence_vehicle``, ``kill_vehicle``,
``drop_packets``, ``delay_packets`` (``delay_s``) — sent to the simulated vehicle's fault
input (``sim-vehicle --fault-port``); ``kill_vehicle_process`` — SIGKILL to the sim process
that runs the vehicle (with ``--per-process 1``, that vehicle alone); ``stall_gcs`` — the
ground station's event loop blocked for ``duration_s`` wall seconds (a stalled process).

Bad input is one line naming the file, the fault's index, the field and the value.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import signal
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from gcs.clock import SharedClock
from gcs.errors import UserError

log = logging.getLogger(__name__)

WORKER_KINDS = ("kill_worker", "stop_worker", "continue_worker")
VEHICLE_KINDS = ("silence_vehicle", "kill_vehicle", "drop_packets", "delay_packets",
                 "kill_vehicle_process")
SIM_FAULT_KINDS = ("silence_vehicle", "kill_vehicle", "drop_packets", "delay_packets")
KINDS = (*WORKER_KINDS, *VEHICLE_KINDS, "stall_gcs")
_NEEDS = {"kill_worker": ("worker",), "stop_worker": ("worker",),
          "continue_worker": ("worker",), "silence_vehicle": ("vehicle", "duration_s"),
          "kill_vehicle": ("vehicle",), "kill_vehicle_process": ("vehicle",),
          "drop_packets": ("vehicle", "share", "duration_s"),
          "delay_packets": ("vehicle", "delay_s", "duration_s"), "stall_gcs": ("duration_s",)}
_FIELDS = {"at_s", "kind", "worker", "vehicle", "share", "duration_s", "delay_s"}


@dataclass(frozen=True)
class Fault:
    """One scheduled fault (times in shared seconds after the mission start, except stall)."""

    at_s: float
    kind: str
    worker: int | None = None
    vehicle: int | None = None
    share: float | None = None
    duration_s: float | None = None
    delay_s: float | None = None

    def describe(self) -> str:
        what = {k: v for k, v in vars(self).items() if v is not None and k not in ("kind",
                                                                                  "at_s")}
        return f"{self.kind} at {self.at_s:g} s {what}"


def load_faults(path: Path, sysids: list[int] | None = None) -> tuple[Fault, ...]:
    """Parse and check a fault file (UserError naming file, index, field and value)."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"{path}: cannot read the fault file: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from exc
    extra = set(data) - {"fault"}
    if extra:
        raise UserError(f"{path}: unknown table {sorted(extra)[0]!r} (only [[fault]] tables)")
    rows = data.get("fault", [])
    if not isinstance(rows, list):
        raise UserError(f"{path}: fault must be an array of tables ([[fault]])")
    return tuple(sorted((_fault(path, k, row, sysids) for k, row in enumerate(rows)),
                        key=lambda f: f.at_s))


def _fault(path: Path, k: int, row: dict, sysids: list[int] | None) -> Fault:
    where = f"{path}: fault[{k}]"
    unknown = set(row) - _FIELDS
    if unknown:
        name = sorted(unknown)[0]
        raise UserError(f"{where}.{name}: unknown field (one of {', '.join(sorted(_FIELDS))})")
    kind = row.get("kind")
    if kind not in KINDS:
        raise UserError(f"{where}.kind = {kind!r}: one of {', '.join(KINDS)}")
    for name in ("at_s", *_NEEDS[kind]):
        if name not in row:
            raise UserError(f"{where}.{name}: required for kind {kind!r}")
    values = {}
    for name in ("at_s", "share", "duration_s", "delay_s"):
        if name in row:
            v = row[name]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise UserError(f"{where}.{name} = {v!r}: must be a finite number")
            if v < 0:
                raise UserError(f"{where}.{name} = {v!r}: must be ≥ 0")
            values[name] = float(v)
    if "share" in values and values["share"] > 1:
        raise UserError(f"{where}.share = {values['share']!r}: must be in [0, 1]")
    for name in ("worker", "vehicle"):
        if name in row:
            v = row[name]
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise UserError(f"{where}.{name} = {v!r}: must be an integer ≥ 0")
            values[name] = v
    if sysids is not None and "vehicle" in values and values["vehicle"] not in sysids:
        raise UserError(f"{where}.vehicle = {values['vehicle']}: not a vehicle of the "
                        f"scenario (sysids {sysids})")
    return Fault(kind=kind, **values)


@dataclass
class FaultTargets:
    """Where faults land; each is looked up when its fault fires (workers may be restarted)."""

    worker_pids: Callable[[], list[int]]
    vehicle_pid: Callable[[int], int | None]  # sysid -> pid of its sim process
    vehicle_fault_port: Callable[[int], tuple[int, int] | None]  # sysid -> (port, instance)


class FaultRunner:
    """Applies ``faults`` on the event loop, each at mission start + ``at_s`` shared seconds."""

    def __init__(self, faults: tuple[Fault, ...], clock: SharedClock,
                 targets: FaultTargets) -> None:
        self.faults, self.clock, self.targets = faults, clock, targets
        self.applied: list[dict] = []
        self._task: asyncio.Task | None = None

    def start(self, mission_start_s: float) -> None:
        self._task = asyncio.ensure_future(self._run(mission_start_s))

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)

    async def _run(self, start_s: float) -> None:
        for fault in self.faults:
            delay = self.clock.wall_seconds(start_s + fault.at_s - self.clock.now_s())
            if delay > 0:
                await asyncio.sleep(delay)
            record = {"kind": fault.kind, "at_s": fault.at_s,
                      "t_s": round(self.clock.now_s() - start_s, 3), "ok": True}
            try:
                detail = await self._apply(fault)
                if detail:
                    record.update(detail)
            except (OSError, FaultError, TimeoutError) as exc:
                record.update(ok=False, error=str(exc))
            log.warning("fault %s: %s", fault.describe(), "applied" if record["ok"]
                        else record["error"])
            self.applied.append(record)

    async def _apply(self, fault: Fault) -> dict:
        if fault.kind in WORKER_KINDS:
            pids = self.targets.worker_pids()
            if fault.worker >= len(pids):
                raise FaultError(f"no worker {fault.worker} (the pool has {len(pids)})")
            sig = {"kill_worker": signal.SIGKILL, "stop_worker": signal.SIGSTOP,
                   "continue_worker": signal.SIGCONT}[fault.kind]
            os.kill(pids[fault.worker], sig)
            return {"pid": pids[fault.worker]}
        if fault.kind == "stall_gcs":
            time.sleep(fault.duration_s)  # on purpose: the whole loop stops, as a stall does
            return {}
        if fault.kind == "kill_vehicle_process":
            pid = self.targets.vehicle_pid(fault.vehicle)
            if pid is None:
                raise FaultError(f"vehicle {fault.vehicle}: no simulated process known")
            os.kill(pid, signal.SIGKILL)
            return {"pid": pid, "vehicle": fault.vehicle}
        where = self.targets.vehicle_fault_port(fault.vehicle)
        if where is None:
            raise FaultError(f"vehicle {fault.vehicle}: no fault input (simulated vehicles "
                             "only)")
        port, instance = where
        op = {"silence_vehicle": "silence", "kill_vehicle": "kill", "drop_packets": "drop",
              "delay_packets": "delay"}[fault.kind]
        payload = {"op": op, "instance": instance}
        for name, key in (("duration_s", "duration_s"), ("share", "share"),
                          ("delay_s", "delay_s")):
            value = getattr(fault, name)
            if value is not None:
                payload[key] = value
        ack = await send_vehicle_fault(port, payload)
        if not ack.get("ok"):
            raise FaultError(f"vehicle {fault.vehicle}: refused: {ack.get('error')}")
        return {"vehicle": fault.vehicle}


class FaultError(RuntimeError):
    """A fault could not be applied (named in the summary, the flight goes on)."""


ACK_TIMEOUT_S = 2.0  # wall seconds for the simulator's answer on loopback


async def send_vehicle_fault(port: int, payload: dict, timeout_s: float = ACK_TIMEOUT_S) -> dict:
    """One JSON datagram to a simulator's fault input on 127.0.0.1, and its JSON answer."""
    loop = asyncio.get_running_loop()
    answer: asyncio.Future = loop.create_future()

    class _Proto(asyncio.DatagramProtocol):
        def datagram_received(self, data: bytes, addr) -> None:
            if not answer.done():
                try:
                    answer.set_result(json.loads(data))
                except ValueError:
                    answer.set_result({"ok": False, "error": "unreadable answer"})

    transport, _ = await loop.create_datagram_endpoint(_Proto, remote_addr=("127.0.0.1", port))
    try:
        transport.sendto(json.dumps(payload).encode())
        async with asyncio.timeout(timeout_s):
            return await answer
    finally:
        transport.close()
