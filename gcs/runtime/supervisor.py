"""Start and stop the simulated fleet a ground station flies (``sim-fleet``), by PID.

:class:`SimSupervisor` starts one ``sim-fleet`` process in a new session (so its vehicle
processes form one process group that belongs to us), hands it the run's shared clock
(``--epoch``/``--speedup``), the scenario's spawn points (``--layout csv:``), its instances and,
for a shared port, ``--gcs udpout:HOST:PORT --no-api-peer``. It waits for every vehicle's
"ready" line. :meth:`stop` sends SIGTERM to that PID (sim-fleet stops its children), then,
after a grace period, SIGKILL to the process group it created. Nothing else is ever
signalled: a ground station that flies vehicles it did not start (``gcs fly --no-sim``) has no
supervisor.

The fleet outlives a ground station that dies without stopping it (SIGKILL, a crash): its
vehicles then run their own failsafes, as real vehicles would (docs/failsafe.md). It is
started with ``--exit-without-gcs`` so that it ends by itself once no GCS HEARTBEAT came for
``ORPHAN_AFTER_WALL_S`` and every vehicle is disarmed, or at the latest after
``--exit-without-gcs-max`` (sim_vehicle/lifetime.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcs.clock import SharedClock
from gcs.errors import UserError

READY_TIMEOUT_S = 30.0
STOP_GRACE_S = 6.0


# An orphaned fleet (its ground station gone) exits once it heard no GCS HEARTBEAT (1 Hz wall)
# for this long of wall time and every vehicle is disarmed; passed as simulated seconds.
ORPHAN_AFTER_WALL_S = 10.0
# ... and at the latest after this long without a GCS, armed or not (a failsafe that hovers).
ORPHAN_MAX_WALL_S = 300.0


class SimStartError(UserError):
    """The simulated fleet did not come up (its last error line is in the message)."""


@dataclass(frozen=True)
class FleetLaunch:
    """What to start: ``count`` vehicles from ``first_instance``, spawn points in NED metres."""

    count: int
    first_instance: int
    spawn_ned_m: np.ndarray  # (count, 3)
    per_process: int | None = None  # batched vehicles per process (None: sim-fleet's choice)
    shared_gcs_url: str | None = None  # e.g. "udpout:127.0.0.1:14550": one shared port
    own_origin: bool = False
    extra_args: tuple[str, ...] = ()
    fault_inputs: bool = False  # each vehicle process takes fault requests (fault_ports())

    def vehicle_args(self) -> list[str]:
        args = ["--fault-port", "0"] if self.fault_inputs else []
        if self.shared_gcs_url is not None:
            args += ["--gcs", self.shared_gcs_url, "--no-api-peer"]
        if self.own_origin:
            args.append("--own-origin")
        return args + list(self.extra_args)


@dataclass
class SimSupervisor:
    """One ``sim-fleet`` process and the vehicles it reported."""

    launch: FleetLaunch
    clock: SharedClock
    proc: subprocess.Popen | None = None
    vehicles: list[dict] = field(default_factory=list)
    _layout: Path | None = None

    def command(self) -> list[str]:
        exe = Path(sys.executable).with_name("sim-fleet")
        cmd = [str(exe), "--count", str(self.launch.count),
               "--first-instance", str(self.launch.first_instance),
               "--epoch", repr(self.clock.epoch_s), "--speedup", repr(self.clock.speedup),
               "--layout", f"csv:{self._layout}",
               "--exit-without-gcs", repr(ORPHAN_AFTER_WALL_S * self.clock.speedup),
               "--exit-without-gcs-max", repr(ORPHAN_MAX_WALL_S * self.clock.speedup)]
        if self.launch.per_process is not None:
            cmd += ["--per-process", str(self.launch.per_process)]
        return [*cmd, "--", *self.launch.vehicle_args()]

    def spawn(self) -> None:
        """Start sim-fleet (returns at once). It outlives us if we die without :meth:`stop`
        (its vehicles fly their failsafes, then it exits by itself)."""
        fd, name = tempfile.mkstemp(prefix="gcs-spawn-", suffix=".csv")
        self._layout = Path(name)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write("north,east,down\n")
            for p in np.asarray(self.launch.spawn_ned_m, float):
                f.write(",".join(repr(float(v)) for v in p) + "\n")
        self.proc = subprocess.Popen(self.command(), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)

    def start(self, timeout_s: float = READY_TIMEOUT_S) -> SimSupervisor:
        """Start the fleet and wait until every vehicle has bound its port."""
        self.spawn()
        try:
            self._wait_ready(timeout_s)
        except BaseException:
            self.stop()
            raise
        return self

    async def start_async(self, timeout_s: float = READY_TIMEOUT_S) -> SimSupervisor:
        """:meth:`start` for an event loop: spawn on the loop's thread, wait in a worker."""
        self.spawn()
        try:
            await asyncio.to_thread(self._wait_ready, timeout_s)
        except BaseException:
            await asyncio.to_thread(self.stop)
            raise
        return self

    def _wait_ready(self, timeout_s: float) -> None:
        """Read "ready" lines from the raw pipe (select + os.read: no hidden buffering)."""
        proc = self.proc
        assert proc is not None
        assert proc.stdout is not None
        fd = proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        pending = b""
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while len(self.vehicles) < self.launch.count:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SimStartError(f"sim-fleet: {len(self.vehicles)} of "
                                        f"{self.launch.count} vehicles ready after {timeout_s} s")
                if not sel.select(min(left, 0.5)):
                    continue
                chunk = os.read(fd, 65536)
                if not chunk:
                    err = (proc.stderr.read() if proc.stderr else "").strip()
                    last = err.splitlines()[-1] if err else f"exit code {proc.wait()}"
                    raise SimStartError(f"sim-fleet did not start: {last}")
                pending += chunk
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    info = json.loads(line) if line.strip() else {}
                    if info.get("event") == "ready":
                        self.vehicles.append(info)

    def fault_ports(self) -> dict[int, int]:
        """Instance -> the UDP port (on 127.0.0.1) of its process's fault input
        (``FleetLaunch.fault_inputs``; sim_vehicle/faults.py has the requests)."""
        return {int(v["instance"]): int(v["fault_port"]) for v in self.vehicles
                if "fault_port" in v}

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, grace_s: float = STOP_GRACE_S) -> int | None:
        """Stop the fleet we started (SIGTERM by PID, then SIGKILL to its own group)."""
        proc = self.proc
        if proc is not None:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)  # the session we created for it
                proc.wait(5.0)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()
        if self._layout is not None:
            self._layout.unlink(missing_ok=True)
            self._layout = None
        return None if proc is None else proc.returncode

    def __enter__(self) -> SimSupervisor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
