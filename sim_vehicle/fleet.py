"""sim-fleet: N vehicles as processes of K vehicles each, on one clock, stopped together.

The launcher picks one epoch and speedup for the whole run, lays the spawn points out, starts
``ceil(N / K)`` processes of ``python -m sim_vehicle.cli`` (each with ``--count K`` vehicles in
one batched bank, each vehicle with its own ports and sysid), waits for every process to
report its bound ports, and on SIGINT/SIGTERM stops every child by PID (SIGTERM, then SIGKILL
after a grace period). A child that dies early (e.g. a port clash) stops the whole fleet with
its error message; so does one that dies later with a non-zero code. Children that exit 0 by
themselves (``--run-for``, ``--exit-without-gcs``: sim_vehicle/lifetime.py) end the fleet once
all of them have.
"""

from __future__ import annotations

import json
import math
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

START_TIMEOUT_S = 30.0
STOP_GRACE_S = 5.0


class FleetError(Exception):
    """Bad fleet options or a child that failed to start (one-line message)."""


@dataclass(frozen=True)
class ProcessPlan:
    """One child process: its first instance and the spawn points of its vehicles."""

    first_instance: int
    homes_ned_m: np.ndarray  # (K, 3)

    @property
    def instances(self) -> list[int]:
        return list(range(self.first_instance, self.first_instance + len(self.homes_ned_m)))


def layout(count: int, kind: str, spacing_m: float) -> np.ndarray:
    """Spawn points (count, 3), NED, on the ground plane (down = 0).

    ``grid``: a square grid, row-major, ``spacing_m`` apart (north rows, east columns);
    ``line``: along east; ``csv:PATH``: one ``north,east,down`` row per vehicle.
    """
    if count < 1:
        raise FleetError(f"--count {count}: must be >= 1")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise FleetError(f"--spacing {spacing_m!r}: must be > 0 metres")
    k = np.arange(count)
    if kind == "grid":
        side = math.ceil(math.sqrt(count))
        return np.stack([(k // side) * spacing_m, (k % side) * spacing_m, 0.0 * k], axis=1)
    if kind == "line":
        return np.stack([0.0 * k, k * spacing_m, 0.0 * k], axis=1)
    if kind.startswith("csv:"):
        return _layout_csv(Path(kind[4:]), count)
    raise FleetError(f"--layout {kind!r}: expected grid, line or csv:PATH")


def _layout_csv(path: Path, count: int) -> np.ndarray:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise FleetError(f"--layout csv:{path}: cannot read: {exc.strerror}") from exc
    rows = []
    for n, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text or text[0].isalpha():  # blank, comment or header
            continue
        try:
            row = [float(v) for v in text.split(",")]
        except ValueError as exc:
            raise FleetError(f"{path}: line {n}: {text!r}: expected north,east,down") from exc
        if len(row) != 3 or not all(map(math.isfinite, row)):
            raise FleetError(f"{path}: line {n}: {text!r}: expected 3 finite numbers")
        rows.append(row)
    if len(rows) < count:
        raise FleetError(f"{path}: {len(rows)} spawn points for --count {count}")
    return np.array(rows[:count], float)


def auto_per_process(count: int, cpus: int | None = None) -> int:
    """Default K: one vehicle per process for tiny fleets, else about 2 processes per core."""
    cpus = cpus or os.cpu_count() or 1
    if count <= 2 * cpus:
        return 1
    return math.ceil(count / (2 * cpus))


def plan(count: int, per_process: int, homes_ned_m: np.ndarray) -> list[ProcessPlan]:
    if per_process < 1:
        raise FleetError(f"--per-process {per_process}: must be >= 1")
    return [ProcessPlan(first, homes_ned_m[first:first + per_process])
            for first in range(0, count, per_process)]


def child_command(p: ProcessPlan, epoch_s: float, speedup: float, extra: list[str]) -> list[str]:
    cmd = [sys.executable, "-m", "sim_vehicle.cli", "--instance", str(p.first_instance),
           "--count", str(len(p.homes_ned_m)), "--epoch", repr(epoch_s),
           "--speedup", repr(speedup)]
    for home in p.homes_ned_m:
        cmd += ["--home-ned", ",".join(repr(float(c)) for c in home)]
    return cmd + extra


class Fleet:
    """The running children (started by :meth:`start`, stopped by :meth:`stop`)."""

    def __init__(self, plans: list[ProcessPlan], epoch_s: float, speedup: float,
                 extra_args: list[str]) -> None:
        self.plans = plans
        self.epoch_s = epoch_s
        self.speedup = speedup
        self.extra_args = extra_args
        self.children: list[subprocess.Popen] = []
        self._stderr: list = []
        self.vehicles: list[dict[str, object]] = []

    def start(self) -> None:
        for p in self.plans:
            # stderr goes to a file, not a pipe: nobody reads it after the start, and a full
            # pipe would block the child.
            err = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (closed in stop())
            self._stderr.append(err)
            # Each process in a session of its own: it stands for separate vehicle hardware,
            # so it gets its own scheduling group (Linux autogroup) rather than sharing one
            # CPU share with every other vehicle process and the terminal's jobs. Stopping
            # stays by PID (stop()); a terminal's Ctrl-C reaches sim-fleet, which stops them.
            self.children.append(subprocess.Popen(
                child_command(p, self.epoch_s, self.speedup, self.extra_args),
                stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True))
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise

    def _wait_ready(self) -> None:
        sel = selectors.DefaultSelector()
        for child in self.children:
            sel.register(child.stdout, selectors.EVENT_READ, child)
        pending = set(self.children)
        deadline = time.monotonic() + START_TIMEOUT_S
        while pending:
            left = deadline - time.monotonic()
            if left <= 0:
                raise FleetError(f"{len(pending)} vehicle process(es) not ready after "
                                 f"{START_TIMEOUT_S:.0f} s")
            for key, _ in sel.select(min(left, 0.5)):
                child = key.data
                line = child.stdout.readline()
                if not line:  # EOF: the child died
                    sel.unregister(child.stdout)
                    child.wait(STOP_GRACE_S)
                    stream = self._stderr[self.children.index(child)]
                    stream.seek(0)
                    err = stream.read().strip().splitlines()
                    raise FleetError(f"vehicle process {child.pid} exited: "
                                     f"{err[-1] if err else 'no message'}")
                info = json.loads(line)
                if info.get("event") == "ready":
                    faults = {"fault_port": info["fault_port"]} if "fault_port" in info else {}
                    self.vehicles += [{**v, "pid": child.pid, **faults}
                                      for v in info["vehicles"]]
                    pending.discard(child)
                    sel.unregister(child.stdout)
        sel.close()
        self.vehicles.sort(key=lambda v: v["instance"])

    def alive(self) -> bool:
        return all(c.poll() is None for c in self.children)

    def stop(self) -> None:
        """SIGTERM every child by PID, then SIGKILL whatever is left after the grace period."""
        for child in self.children:
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for child in self.children:
            try:
                child.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        for child in self.children:
            child.stdout.close()
        for stream in self._stderr:
            stream.close()


if __name__ == "__main__":  # python -m sim_vehicle.fleet == sim-fleet
    from sim_vehicle.cli import fleet_main

    sys.exit(fleet_main())
