"""Fixtures for sim_vehicle tests: vehicle processes (stopped by PID) and a pymavlink client.

This module is where the test side chooses MAVLink 2 and the common dialect, before pymavlink's
mavutil is imported (pymavlink reads both from the environment, once per process).
Ports: every client binds an ephemeral loopback port and every vehicle is started with
``--bind-port 0 --peer-port <client port>``, so parallel runs never clash; only the tests of
the default port scheme use fixed ports.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "common"

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink import mavutil

mavlink = mavutil.mavlink
NAN = math.nan
POSITION_MASK = 3576  # x, y, z used (ArduPilot wiki / MAVSDK's set_position_ned)
START_TIMEOUT_S = 20.0


@dataclass
class VehicleProcess:
    """A running ``python -m sim_vehicle.cli`` and what it printed when ready."""

    proc: subprocess.Popen
    ready: dict
    stats_path: Path | None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def bind_port(self, k: int = 0) -> int:
        return int(self.ready["vehicles"][k]["bind"].rsplit(":", 1)[1])

    def stop(self) -> int:
        """SIGTERM by PID, wait; SIGKILL if it does not go. Returns the exit code."""
        return stop_by_pid(self.proc, signal.SIGTERM)

    def stats(self) -> dict:
        """The --stats-json report (only after stop())."""
        assert self.stats_path is not None
        return json.loads(self.stats_path.read_text())


def stop_by_pid(proc: subprocess.Popen, sig: int) -> int:
    """Send ``sig`` to the process by PID, wait 10 s, then SIGKILL; close its pipes."""
    if proc.poll() is None:
        os.kill(proc.pid, sig)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream:
            stream.close()
    return proc.returncode


def start_process(args: list[str], module: str | None = "sim_vehicle.cli",
                  console: bool = False, cwd: Path | None = None) -> subprocess.Popen:
    """``python -m module args`` (or ``python args`` for a script when module is None).

    ``console``: stdin is a pipe and stderr joins stdout (for MAVProxy's console)."""
    prefix = [sys.executable] if module is None else [sys.executable, "-m", module]
    return subprocess.Popen([*prefix, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT if console else subprocess.PIPE,
                            stdin=subprocess.PIPE if console else None, text=True, cwd=cwd)


@pytest.fixture
def vehicle(tmp_path: Path) -> Iterator[Callable[..., VehicleProcess]]:
    """Factory: vehicle(args...) starts a sim-vehicle process and waits for its ready line."""
    started: list[VehicleProcess] = []

    def start(*args: str, stats: bool = True) -> VehicleProcess:
        stats_path = tmp_path / f"stats-{len(started)}.json" if stats else None
        argv = list(args) + (["--stats-json", str(stats_path)] if stats_path else [])
        proc = start_process(argv)
        vp = VehicleProcess(proc, {}, stats_path)
        started.append(vp)
        line = proc.stdout.readline()
        if not line:
            err = proc.stderr.read()
            raise AssertionError(f"sim-vehicle did not start: {err}")
        vp.ready = json.loads(line)
        return vp

    yield start
    for vp in started:
        vp.stop()


class MavClient:
    """A plain pymavlink GCS-side client on an ephemeral loopback port (udpin)."""

    def __init__(self, source_system: int = 255) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0",
                                               source_system=source_system)
        self.port = self.conn.port.getsockname()[1]
        self.texts: list[str] = []
        self._chunks: dict[int, list[str]] = {}
        self.last: dict[str, object] = {}  # newest message of each type seen by recv()

    @property
    def mav(self):
        return self.conn.mav

    def close(self) -> None:
        self.conn.close()

    def recv(self, types: str | list[str], timeout: float = 5.0,
             cond: Callable[[object], bool] | None = None):
        """Next message of ``types`` (that satisfies cond) within timeout, else None.

        STATUSTEXTs met on the way are kept in ``texts``."""
        wanted = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.01, deadline
                                                                  - time.monotonic()))
            if msg is None:
                continue
            kind = msg.get_type()
            self.last[kind] = msg
            if kind == "STATUSTEXT":
                self._keep_text(msg)
            if kind in wanted and (cond is None or cond(msg)):
                return msg
        return None

    def drain(self) -> None:
        """Drop every message already waiting (keeping STATUSTEXTs), so the next is fresh."""
        for _ in range(100_000):
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() == "STATUSTEXT":
                self._keep_text(msg)

    def _keep_text(self, msg) -> None:
        """Collect STATUSTEXTs, joining MAVLink 2 chunks (same id, a chunk < 50 chars ends)."""
        if not msg.id:
            self.texts.append(msg.text)
            return
        parts = self._chunks.setdefault(msg.id, [])
        parts.append(msg.text)
        if len(msg.text) < 50:
            self.texts.append("".join(self._chunks.pop(msg.id)))

    def heartbeat(self, sysid: int | None = None, timeout: float = 5.0):
        """The next HEARTBEAT sent after this call (of ``sysid`` if given)."""
        self.drain()
        return self.recv("HEARTBEAT", timeout,
                         None if sysid is None else lambda m: m.get_srcSystem() == sysid)

    def send_heartbeat(self) -> None:
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, sysid: int, command: int, *params: float, timeout: float = 3.0) -> int:
        """COMMAND_LONG to (sysid, 1); the ACK's MAV_RESULT (AssertionError if none)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()  # a full socket buffer would drop the ACK
        self.mav.command_long_send(sysid, 1, command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout,
                        lambda m: m.command == command and m.get_srcSystem() == sysid)
        assert ack is not None, f"no COMMAND_ACK for command {command} from sysid {sysid}"
        assert (ack.target_system, ack.target_component) == (self.mav.srcSystem,
                                                              self.mav.srcComponent)
        return ack.result

    def setpoint(self, sysid: int, x: float, y: float, z: float, mask: int = POSITION_MASK,
                 frame: int = mavlink.MAV_FRAME_LOCAL_NED, vel=(0.0, 0.0, 0.0),
                 acc=(0.0, 0.0, 0.0), yaw: float = 0.0) -> None:
        self.mav.set_position_target_local_ned_send(0, sysid, 1, frame, mask, x, y, z, *vel,
                                                    *acc, yaw, 0.0)

    def position(self, sysid: int, timeout: float = 3.0):
        """The next LOCAL_POSITION_NED sent after this call."""
        self.drain()
        return self.recv("LOCAL_POSITION_NED", timeout, lambda m: m.get_srcSystem() == sysid)

    def wait_text(self, fragment: str, timeout: float = 3.0) -> str | None:
        """A STATUSTEXT containing ``fragment`` (already received or within timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            for text in self.texts:
                if fragment in text:
                    return text
            if time.monotonic() >= deadline:
                return None
            self.recv("STATUSTEXT", deadline - time.monotonic())


@pytest.fixture
def spawn() -> Iterator[Callable[..., subprocess.Popen]]:
    """Factory: spawn(args, module=, console=, stop_signal=, cwd=) starts a process (no
    ready wait); the finaliser stops it by PID (stop_signal, SIGKILL after 10 s)."""
    procs: list[tuple[subprocess.Popen, int]] = []

    def start(args: list[str], module: str | None = "sim_vehicle.cli", console: bool = False,
              stop_signal: int = signal.SIGTERM, cwd: Path | None = None) -> subprocess.Popen:
        proc = start_process(args, module, console, cwd)
        procs.append((proc, stop_signal))
        return proc

    yield start
    for proc, stop_signal in procs:
        stop_by_pid(proc, stop_signal)


@pytest.fixture
def client() -> Iterator[Callable[..., MavClient]]:
    made: list[MavClient] = []

    def make(source_system: int = 255) -> MavClient:
        c = MavClient(source_system)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()
