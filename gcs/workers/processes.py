"""Worker processes: ``gcs worker`` subprocesses (never forked: Zenoh), each stopped by PID.

:class:`WorkerPool` splits the fleet's sysids into ``count`` contiguous groups, starts one
``gcs worker`` per group in its own session (stdin a pipe: its lifeline, ``--stdin-lifeline``),
waits for each one's ``loaded`` line, then — once the mission clock is on the bus, where the
workers take it from — for each one's ``ready`` line, and on
:meth:`stop` sends SIGTERM to each PID it started (SIGKILL to that process's own group after a
grace period) and collects each one's ``stopped`` statistics line.

With ``assigned=True`` every worker loads the whole fleet's plan and plans the vehicles that
the assignment on the bus gives to its name (``gcs worker --assigned --name w<k>``; the
groups are only the initial assignment, :meth:`WorkerPool.initial_owners`), and
:meth:`WorkerPool.restart` starts a replacement for a dead worker under a new name
(``w<k>-r<n>``), which rejoins from the bus. ``failovers`` collects the failover supervisor's
records (``gcs.workers.failover``) for the summary.
"""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcs.errors import UserError

READY_TIMEOUT_S = 30.0
STOP_GRACE_S = 5.0


class WorkerStartError(UserError):
    """A worker process did not come up (its last error line is in the message)."""


def split_ids(sysids: list[int], count: int) -> list[list[int]]:
    """``count`` contiguous, non-empty groups of nearly equal size (fewer if too few ids)."""
    groups = np.array_split(np.asarray(sorted(sysids), int), max(1, min(count, len(sysids))))
    return [g.tolist() for g in groups if len(g)]


@dataclass
class WorkerProcess:
    vehicles: list[int]  # the vehicles it loads (with assigned=True: the whole fleet)
    proc: subprocess.Popen
    stderr_path: Path
    name: str = ""  # its name on the bus
    stats: dict = field(default_factory=dict)
    pending: bytes = b""  # stdout read past the last expected line

    @property
    def pid(self) -> int:
        return self.proc.pid


@dataclass
class WorkerPool:
    scenario_path: Path
    plan_path: Path
    groups: list[list[int]]
    endpoint: str
    rate_hz: float
    speedup: float = 1.0
    lifeline: bool = True  # the workers stop when their stdin (our pipe) closes
    assigned: bool = False  # every worker loads all vehicles and follows the bus assignment
    workers: list[WorkerProcess] = field(default_factory=list)
    failovers: list[dict] = field(default_factory=list)  # the supervisor's records

    @property
    def names(self) -> list[str]:
        """The initial workers' bus names, one per group."""
        if self.assigned:
            return [f"w{k}" for k in range(len(self.groups))]
        return [f"local-{g[0]}-{g[-1]}" for g in self.groups]

    @property
    def sysids(self) -> list[int]:
        return sorted(v for g in self.groups for v in g)

    def initial_owners(self) -> dict[int, str]:
        """Vehicle → worker name of the groups (the first assignment)."""
        return {v: name for g, name in zip(self.groups, self.names, strict=True) for v in g}

    def command(self, vehicles: list[int], name: str | None = None) -> list[str]:
        exe = Path(sys.executable).with_name("gcs")
        return [str(exe), "worker", str(self.scenario_path), "--plan", str(self.plan_path),
                "--vehicles", ",".join(str(v) for v in vehicles), "--connect", self.endpoint,
                "--rate", repr(self.rate_hz), "--speedup", repr(self.speedup),
                *(["--stdin-lifeline"] if self.lifeline else []),
                *(["--assigned"] if self.assigned else []),
                *(["--name", name] if name is not None else [])]

    def start(self, timeout_s: float = READY_TIMEOUT_S) -> WorkerPool:
        """Start every worker; return once each has loaded (WorkerStartError otherwise)."""
        try:
            for vehicles, name in zip(self.groups, self.names, strict=True):
                self.workers.append(self._spawn(self.sysids if self.assigned else vehicles,
                                                name))
            self._expect("loaded", timeout_s)
        except BaseException:
            self.stop()
            raise
        return self

    def _spawn(self, vehicles: list[int], name: str) -> WorkerProcess:
        # stderr to a file: a pipe nobody drains would block a chatty worker
        err = self.plan_path.with_name(f"worker-{name}.stderr")
        with open(err, "wb") as err_file:
            proc = subprocess.Popen(self.command(vehicles, name), stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, stderr=err_file,
                                    start_new_session=True)
        return WorkerProcess(vehicles, proc, err, name)

    def restart(self, name: str, timeout_s: float = READY_TIMEOUT_S) -> str:
        """Start a replacement for worker ``name`` (assigned mode) under a new name, and
        return that name once it is planning (it takes the mission clock, the assignment and
        the states from the bus; WorkerStartError otherwise). Blocking: run it off the loop."""
        if not self.assigned:
            raise ValueError("restart needs assigned=True: a fixed worker cannot rejoin")
        base = name.split("-r")[0]
        taken = {w.name for w in self.workers}
        new = next(f"{base}-r{n}" for n in range(1, len(taken) + 2)
                   if f"{base}-r{n}" not in taken)
        worker = self._spawn(self.sysids, new)
        self.workers.append(worker)
        self._expect("loaded", timeout_s, [worker])
        self._expect("ready", timeout_s, [worker])
        return new

    def worker(self, name: str) -> WorkerProcess | None:
        """The process started under ``name`` (None if there is none)."""
        return next((w for w in self.workers if w.name == name), None)

    def begin(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Return once every worker is planning: each has taken the mission clock from the
        bus (publish it first, e.g. with ``gcs.workers.mission_clock.MissionClockBeacon``)."""
        self._expect("ready", timeout_s)

    def _expect(self, event: str, timeout_s: float,
                workers: list[WorkerProcess] | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        for w in self.workers if workers is None else workers:
            line, w.pending = _read_line(w.proc, deadline, w.pending)
            if _event(line) != event:
                err = w.stderr_path.read_text(errors="replace").strip()
                last = err.splitlines()[-1] if err else f"no {event} line within {timeout_s} s"
                raise WorkerStartError(f"gcs worker {w.name} for vehicles {w.vehicles}: {last}")

    @property
    def pids(self) -> list[int]:
        return [w.pid for w in self.workers]

    def alive(self) -> list[bool]:
        """Per worker started (in start order, restarts last): its process is running."""
        return [w.proc.poll() is None for w in self.workers]

    def stop(self, grace_s: float = STOP_GRACE_S) -> list[dict]:
        """SIGTERM every worker we started (by PID), then SIGKILL stragglers' own groups."""
        for w in self.workers:
            if w.proc.poll() is None:
                w.proc.send_signal(signal.SIGTERM)
        for w in self.workers:
            if w.proc.stdin is not None and not w.proc.stdin.closed:
                with contextlib.suppress(OSError):  # EOF for the worker, too
                    w.proc.stdin.close()
            try:
                w.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(w.proc.pid, signal.SIGKILL)  # the session we created for it
                w.proc.wait(5.0)
            out = b""
            if w.proc.stdout is not None and not w.proc.stdout.closed:
                out = w.proc.stdout.read()  # it has exited: this reaches EOF
                w.proc.stdout.close()
            for line in (w.pending + out).splitlines():
                with contextlib.suppress(ValueError):
                    info = json.loads(line)
                    if isinstance(info, dict) and info.get("event") == "stopped":
                        w.stats = info
        return [w.stats for w in self.workers]


def _event(line: bytes) -> str:
    """The ``event`` of a JSON status line ("" for anything else)."""
    try:
        info = json.loads(line)
    except ValueError:
        return ""
    return info.get("event", "") if isinstance(info, dict) else ""


def _read_line(proc: subprocess.Popen, deadline: float, pending: bytes = b""
               ) -> tuple[bytes, bytes]:
    """One line of ``proc``'s stdout by ``deadline`` (b"" on timeout or exit) and the bytes
    read beyond it."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while b"\n" not in pending:
            left = deadline - time.monotonic()
            if left <= 0:
                return b"", pending
            if not sel.select(min(left, 0.5)):
                continue
            chunk = os.read(fd, 4096)
            if not chunk:  # the process closed its stdout (exited)
                return b"", pending
            pending += chunk
    line, _, rest = pending.partition(b"\n")
    return line, rest
