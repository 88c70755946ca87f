"""Test helpers for the link tests: a raw pymavlink UDP peer (a plain socket that packs and
parses with pymavlink, nothing of gcs.link), an asyncio runner with a hard time limit, and the
loss-report bound the integration tests check against real processes."""

from __future__ import annotations

import asyncio
import socket

from gcs.link.mavlink_env import mavlink

# docs/link.md: a vehicle is lost after lost_after_s (default 3 s) of silence; the check runs
# every check_period_s (0.1 s), so the report is at most 0.1 s late.
LOST_AFTER_S = 3.0
LOSS_CHECK_PERIOD_S = 0.1
# Integration tests run real processes on a shared 2-core machine, where the ground station's
# event loop (and the test reading it) can be starved. Measured at load average 7-8:
# asyncio.sleep(0.02) overshot by at most 0.018 s (p99.9 0.013 s, 1943 sleeps over 40 s); a
# full suite run adds sim processes on the same cores. 1 s covers stalls 50 x that size; the
# exact report time (within one check period) is the virtual-clock unit tests' to prove.
SCHEDULING_SLACK_S = 1.0
LOSS_REPORTED_WITHIN_S = LOST_AFTER_S + LOSS_CHECK_PERIOD_S + SCHEDULING_SLACK_S
"""Silence [s] by which a vehicle that went silent must have been reported lost."""


def run(coro, timeout_s: float = 10.0):
    """Run ``coro`` on a fresh event loop, failing after ``timeout_s``."""
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


class RawPeer:
    """A UDP endpoint speaking MAVLink as ``sysid``/``compid`` through bare pymavlink."""

    def __init__(self, sysid: int, compid: int = 1, bind_port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", bind_port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.inbox: list[mavlink.MAVLink_message] = []
        self.sources: list[tuple[str, int]] = []

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: mavlink.MAVLink_message, to: tuple[str, int]) -> None:
        self.sock.sendto(self.pack(msg), to)

    def heartbeat(self, to: tuple[str, int], autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
                  base_mode: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                  custom_mode: int = 0) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode, custom_mode,
            mavlink.MAV_STATE_STANDBY, 3), to)

    def drain(self) -> list[mavlink.MAVLink_message]:
        """Everything that arrived so far (non-blocking), appended to ``inbox`` too."""
        got = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except BlockingIOError:
                break
            for m in self.parser.parse_buffer(data) or []:
                got.append(m)
                self.sources.append(addr)
        self.inbox.extend(got)
        return got

    async def wait_for(self, msg_type: str, timeout_s: float = 2.0, count: int = 1):
        """Wait until ``count`` messages of ``msg_type`` have arrived; returns them."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            self.drain()
            found = [m for m in self.inbox if m.get_type() == msg_type]
            if len(found) >= count:
                return found
            if loop.time() > deadline:
                raise TimeoutError(f"peer: {msg_type} x{count} not received in {timeout_s} s")
            await asyncio.sleep(0.005)

    def close(self) -> None:
        self.sock.close()


class SimProcess:
    """One ``sim-vehicle`` process (the real simulated vehicle), stopped by PID."""

    def __init__(self, instance: int, peer_port: int, *extra: str, epoch: float | None = None):
        import json
        import select
        import subprocess
        import sys
        from pathlib import Path

        exe = Path(sys.executable).with_name("sim-vehicle")
        cmd = [str(exe), "--instance", str(instance), "--bind-port", "0",
               "--peer-port", str(peer_port), *extra]
        if epoch is not None:
            cmd += ["--epoch", repr(epoch)]
        self.instance = instance
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 10.0)
        line = self.proc.stdout.readline() if ready else ""
        if not line.startswith("{"):
            self.stop()
            raise RuntimeError(f"sim-vehicle {instance} did not start: {line!r} "
                               f"{self.proc.stderr.read()[-500:]!r}")
        self.ready = json.loads(line)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stop(self) -> None:
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()

    def kill(self) -> None:
        """SIGKILL (a crash): no goodbye on the link."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5.0)
