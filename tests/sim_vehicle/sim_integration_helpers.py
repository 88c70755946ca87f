"""Shared helpers of the sim_vehicle integration tests (a pymavlink client flying a
sim-vehicle process): PX4 mode constants, connecting, streaming setpoints, waiting for modes."""

from __future__ import annotations

import math
import time

from pymavlink import mavutil

mavlink = mavutil.mavlink
NAN = math.nan

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
OFFBOARD = 6 << 16
POSCTL = 3 << 16
HOLD = (4 << 16) | (3 << 24)
LAND = (4 << 16) | (6 << 24)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def connect(vehicle, client, *args: str):
    c = client()
    vp = vehicle("--bind-port", "0", "--peer-port", str(c.port), *args)
    hb = c.heartbeat()
    assert hb is not None, "no HEARTBEAT from the vehicle"
    return c, vp, hb.get_srcSystem()


def stream(c, sysid: int, target, until, timeout: float, period: float = 0.05):
    """Send a position setpoint every ``period`` s (wall) until ``until(lpn)`` or timeout.

    Returns the last LOCAL_POSITION_NED (None if none came)."""
    deadline = time.monotonic() + timeout
    last = None
    next_send = 0.0
    while time.monotonic() < deadline:
        now = time.monotonic()
        if now >= next_send:
            if target is not None:
                c.setpoint(sysid, *target)
            next_send = now + period
        msg = c.recv("LOCAL_POSITION_NED", timeout=0.02, cond=lambda m: m.get_srcSystem() == sysid)
        if msg is not None:
            last = msg
            if until(msg):
                return msg
    return last


def near(target, tol: float):
    return lambda m: math.dist((m.x, m.y, m.z), target) < tol and math.hypot(m.vx, m.vy, m.vz) < 0.1


def custom_mode(c, sysid: int, mode: int, timeout: float = 3.0):
    return c.recv("HEARTBEAT", timeout, lambda m: m.get_srcSystem() == sysid
                  and m.custom_mode == mode)


def offboard_hover(c, sysid: int, target, timeout: float) -> None:
    """Stream ``target``, switch to OFFBOARD, arm, and wait until the vehicle holds it."""
    c.setpoint(sysid, *target)
    assert c.command(sysid, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == ACCEPTED
    assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    got = stream(c, sysid, target, near(target, 0.1), timeout)
    assert got is not None, f"no position while flying to {target}"
    assert near(target, 0.1)(got), f"did not reach {target}: {got}"
