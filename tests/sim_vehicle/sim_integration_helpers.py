"""Shared helpers of the sim_vehicle integration tests (a pymavlink client flying a
sim-vehicle process): PX4 mode constants, timing figures, connecting, streaming setpoints,
waiting for modes, telemetry intervals on simulated time."""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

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

# docs/sim_vehicle.md: the autopilot loop ticks at 100 Hz of simulated time and sends what it
# queued at the tick, so a stream's message leaves up to one tick after it is due; the default
# (onboard) LOCAL_POSITION_NED rate is 30 Hz of simulated time.
TICK_S = 0.01
LPN_HZ = 30.0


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


@dataclass
class Stamps:
    """What :func:`stamps_of` read: the messages' simulated times and the LOCAL_POSITION_NED
    stream beside them (simulated and wall receive times)."""

    t_sim_s: list[float]
    lpn_sim_s: list[float]
    lpn_wall_s: list[float]

    @property
    def lpn_max_gap_s(self) -> float:
        """Largest gap [s of simulated time] between consecutive LOCAL_POSITION_NEDs: 1/LPN_HZ
        while the sim process keeps up, more where it was starved and ticked late (a stream's
        message leaves at the first tick after it is due, so every stream was late as much)."""
        return float(max(b - a for a, b in itertools.pairwise(self.lpn_sim_s)))


def stamps_of(c, kind: str, count: int, timeout: float = 6.0) -> Stamps:
    """The next ``count`` messages ``kind`` and the LOCAL_POSITION_NEDs beside them, read in
    arrival order without draining (so nothing between two of them is skipped).

    A message's simulated time is its own stamp (time_usec / time_boot_ms); one without
    (HEARTBEAT) gets the stamp of the newest LOCAL_POSITION_NED before it: up to one LPN gap
    older than its sending. Stamps of the simulation: the client's scheduling does not enter."""
    out = Stamps([], [], [])
    deadline = time.monotonic() + timeout
    while len(out.t_sim_s) < count:
        left = deadline - time.monotonic()
        assert left > 0, f"only {len(out.t_sim_s)} of {count} {kind} in {timeout} s"
        m = c.recv([kind, "LOCAL_POSITION_NED"], left)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            out.lpn_sim_s.append(m.time_boot_ms / 1000.0)
            out.lpn_wall_s.append(time.monotonic())
            if kind != "LOCAL_POSITION_NED":
                continue
        if hasattr(m, "time_usec"):
            out.t_sim_s.append(m.time_usec / 1e6)
        elif hasattr(m, "time_boot_ms"):
            out.t_sim_s.append(m.time_boot_ms / 1000.0)
        elif out.lpn_sim_s:
            out.t_sim_s.append(out.lpn_sim_s[-1])
    return out


def assert_mean_interval(got: Stamps, interval_s: float, stamp_lag: bool = False) -> None:
    """The stream of ``got`` runs every ``interval_s`` of simulated time.

    A stream is due at exact multiples of its interval and leaves at the first tick after
    (a tick up to G late, G = the largest LPN gap: 1/LPN_HZ + TICK_S while the sim keeps up, more
    where its process was starved: 1.26 s of simulated time seen at speedup 2, load average 7);
    a stream more than an interval late is rescheduled an interval after its send. So over n
    intervals the mean is ≥ interval − (G + TICK_S)/n (an exact bound: a faster stream fails
    it) and ≤ interval + G + TICK_S. ``stamp_lag``: the stamps are the LPN before each message
    (HEARTBEAT), up to one more G older."""
    n = len(got.t_sim_s) - 1
    mean_s = (got.t_sim_s[-1] - got.t_sim_s[0]) / n
    late_s = got.lpn_max_gap_s * (2 if stamp_lag else 1) + TICK_S
    assert interval_s - late_s / n <= mean_s <= interval_s + late_s, (mean_s, late_s, got)
