"""Interoperability: clients that have never seen this code fly and read the simulated vehicle.

- MAVSDK (pip ``mavsdk`` 4.x, the native binding, ``mavsdk.asyncio``): connect, health,
  parameters (INT32 and REAL32), arm,
  set_takeoff_altitude, takeoff, offboard with set_position_ned, reach the target,
  telemetry position_velocity_ned / in_air / flight_mode, land, auto-disarm.
- MAVProxy 1.8 (headless console on a pipe): it reads the PX4 mode and the arm state.
Both in real time (speedup 1). Budget: about 35 s wall.
"""

from __future__ import annotations

import asyncio
import math
import os
import re
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration


async def _first(gen, pred, timeout: float):
    """The first item of an async generator for which pred(item) holds."""
    async def scan():
        async for item in gen:
            if pred(item):
                return item
        return None

    return await asyncio.wait_for(scan(), timeout)


async def _mavsdk_flight(port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw
    from mavsdk.plugins.telemetry import FlightMode

    seen: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK found no autopilot"
        seen["sysid"] = await system.get_system_id()
        action, offboard, telemetry = (ActionAsync(system), OffboardAsync(system),
                                       TelemetryAsync(system))
        health = await _first(telemetry.subscribe_health(),
                              lambda h: h.is_global_position_ok and h.is_home_position_ok, 10.0)
        seen["armable"] = health.is_armable
        param = ParamAsync(system)  # INT32 parameters travel bytewise, as with PX4
        seen["obl_default"] = await param.get_param_int("COM_OBL_RC_ACT")
        await param.set_param_int("COM_OBL_RC_ACT", 5)
        seen["obl_set"] = await param.get_param_int("COM_OBL_RC_ACT")
        await param.set_param_int("COM_OBL_RC_ACT", 0)
        seen["loss_t"] = await param.get_param_float("COM_OF_LOSS_T")
        await action.set_takeoff_altitude(3.0)
        seen["takeoff_alt"] = await action.get_takeoff_altitude()
        await action.arm()
        await action.takeoff()
        await _first(telemetry.subscribe_in_air(), bool, 10.0)
        top = await _first(telemetry.subscribe_position_velocity_ned(),
                           lambda pv: pv.position.down_m < -2.8, 10.0)
        seen["takeoff_down"] = top.position.down_m
        target = (2.0, -1.0, -3.5)
        await offboard.set_position_ned(PositionNedYaw(*target, 0.0))
        await offboard.start()
        seen["mode"] = await _first(telemetry.subscribe_flight_mode(),
                                    lambda m: m == FlightMode.OFFBOARD, 5.0)

        def settled(pv) -> bool:
            p, v = pv.position, pv.velocity
            return (math.dist((p.north_m, p.east_m, p.down_m), target) < 0.1
                    and math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.1)

        pv = await _first(telemetry.subscribe_position_velocity_ned(), settled, 15.0)
        seen["reached"] = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
        await action.land()
        await _first(telemetry.subscribe_in_air(), lambda in_air: not in_air, 15.0)
        await _first(telemetry.subscribe_armed(), lambda armed: not armed, 5.0)
        seen["landed_down"] = (await telemetry.position_velocity_ned()).position.down_m
    return seen


def test_mavsdk_flies_the_vehicle(vehicle, free_udp_port):
    port = free_udp_port()
    vehicle("--bind-port", "0", "--peer-port", str(port))
    seen = asyncio.run(asyncio.wait_for(_mavsdk_flight(port), 60.0))
    assert seen["sysid"] == 1
    assert seen["armable"]
    assert (seen["obl_default"], seen["obl_set"]) == (0, 5)
    assert seen["loss_t"] == pytest.approx(1.0)
    assert seen["takeoff_alt"] == pytest.approx(3.0)
    assert seen["takeoff_down"] == pytest.approx(-3.0, abs=0.3)  # MIS_TAKEOFF_ALT was used
    assert seen["reached"] == pytest.approx((2.0, -1.0, -3.5), abs=0.1)
    assert seen["landed_down"] == pytest.approx(0.0, abs=0.05)


class _Console:
    """MAVProxy's console on pipes: send commands, wait for lines."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._sel = selectors.DefaultSelector()
        os.set_blocking(proc.stdout.fileno(), False)
        self._sel.register(proc.stdout, selectors.EVENT_READ)
        self._buf = ""
        self._cursor = 0  # lines before this were consumed by an earlier wait_for

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pattern: str, timeout: float) -> str | None:
        """The first line after the previous match that matches regex ``pattern`` (already
        read or within timeout), else None; lines before a match are consumed, so a later
        wait never matches an earlier message."""
        deadline = time.monotonic() + timeout
        while True:
            for k in range(self._cursor, len(self.lines)):
                if re.search(pattern, self.lines[k]):
                    self._cursor = k + 1
                    return self.lines[k]
            self._cursor = len(self.lines)
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if self._sel.select(min(left, 0.2)):
                chunk = self.proc.stdout.read() or ""
                self._buf += chunk
                *done, self._buf = self._buf.split("\n")
                self.lines += done


def test_mavproxy_reads_mode_and_arm_state(vehicle, spawn, free_udp_port, tmp_path: Path):
    port, out_port = free_udp_port(), free_udp_port()
    vehicle("--bind-port", "0", "--peer-port", str(port))
    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    proc = spawn([str(mavproxy), f"--master=udpin:127.0.0.1:{port}",
                  f"--out=udpout:127.0.0.1:{out_port}", "--no-state",
                  "--default-modules=link,output,mode,arm,cmdlong,signing"],
                 module=None, console=True, stop_signal=signal.SIGINT,
                 cwd=tmp_path)  # MAVProxy writes its files into the working directory
    console = _Console(proc)
    # Lines are matched in order (each wait starts after the previous match) and whole: MAVProxy
    # prints the arm state alone on a line, "ARMED" or "DISARMED" (measured, 1.8.75).
    assert console.wait_for(r"Detected vehicle 1:1", 15.0) is not None
    assert console.wait_for(r"Mode LOITER$", 5.0) is not None  # PX4 AUTO.LOITER (Hold)
    assert not any(re.search(r"(?<![A-Z])ARMED$", line) for line in console.lines)  # boots safe
    console.send("arm throttle")
    assert console.wait_for(r"COMPONENT_ARM_DISARM: ACCEPTED$", 5.0) is not None
    assert console.wait_for(r"(?<![A-Z])ARMED$", 5.0) is not None  # not "DISARMED"
    # MAVProxy's "mode OFFBOARD" does not work against PX4 in 1.8.75; the raw command does.
    console.send("long DO_SET_MODE 1 3 0")
    assert console.wait_for(r"DO_SET_MODE: ACCEPTED$", 5.0) is not None
    assert console.wait_for(r"Mode POSCTL$", 5.0) is not None
    console.send("disarm")
    assert console.wait_for(r"COMPONENT_ARM_DISARM: ACCEPTED$", 5.0) is not None
    assert console.wait_for(r"(?<![A-Z])DISARMED$", 5.0) is not None
