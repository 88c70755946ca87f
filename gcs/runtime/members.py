"""The mission's vehicles: the ones still flying with it, and the ones it lost.

A vehicle silent past the link's liveness timeout is *lost* (:meth:`FleetMembers.mark_lost`):
it leaves every later fleet operation and wait (an operation running for it when it is lost
is cancelled and left out of the result, so the rest do not wait out a timeout for it), and
it becomes an obstacle at its last known position (:class:`LostVehicle`), grown by the drift
it may have had since: the braking distance from its last speed (it stops in the autopilot's
failsafe hold) plus ``drift_m_s`` per second of silence (position hold is not exact: wind,
estimate drift); the solid itself is the separation spec's (:meth:`SeparationSpec.keep_out`).
It stays out of the mission even
if it is heard again: the mission layer commands it to hold, then land.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.link.vehicle import FleetResult
from gcs.model.separation import SeparationSpec

if TYPE_CHECKING:
    from gcs.link.link import GroundLink
    from gcs.link.telemetry import VehicleTelemetry
    from gcs.link.vehicle import Vehicle

BRAKE_M_S2 = 2.0  # deceleration assumed for a lost vehicle's failsafe stop (PX4 Hold: ~MPC_ACC_HOR)
GROUND_DOWN_M = 0.0  # the fleet frame's ground
DRIFT_M_S = 0.05  # growth of the lost vehicle's radius per second of silence (hold drift)


@dataclass(frozen=True)
class LostVehicle:
    """A vehicle that went silent: where it was last heard, and how far it may have moved."""

    sysid: int
    t_lost_s: float  # shared time its last position arrived
    pos_ned_m: np.ndarray  # fleet frame; NaN if it never reported one
    vel_ned_m_s: np.ndarray
    brake_m_s2: float = BRAKE_M_S2
    drift_m_s: float = DRIFT_M_S

    @property
    def known(self) -> bool:
        return bool(np.all(np.isfinite(self.pos_ned_m)))

    def drift_at(self, t_s: float) -> float:
        """How far [m] its centre may have moved from ``pos_ned_m`` by shared time ``t_s``."""
        dt = max(0.0, t_s - self.t_lost_s)
        speed = float(np.linalg.norm(self.vel_ned_m_s)) if self.known else 0.0
        speed = speed if math.isfinite(speed) else 0.0
        braking = min(speed * dt, speed * speed / (2.0 * self.brake_m_s2))
        return braking + self.drift_m_s * dt


class FleetMembers:
    """The vehicles ``sysids`` of one mission on ``link`` (sysids[k] = mission vehicle k)."""

    def __init__(self, link: GroundLink, sysids: list[int]) -> None:
        self.link = link
        self.sysids = list(sysids)
        self.lost: dict[int, LostVehicle] = {}
        self._lost_events: dict[int, asyncio.Event] = {}
        self._listeners: list[Callable[[LostVehicle], None]] = []

    @property
    def active(self) -> list[int]:
        return [s for s in self.sysids if s not in self.lost]

    def on_lost(self, listener: Callable[[LostVehicle], None]) -> None:
        """Call ``listener(lost)`` when a vehicle is lost (on the event loop)."""
        self._listeners.append(listener)

    def mark_lost(self, sysid: int) -> LostVehicle | None:
        """Take ``sysid`` out of the mission (None if it is not a member or already lost)."""
        if sysid not in self.sysids or sysid in self.lost:
            return None
        snap: VehicleTelemetry | None = self.link.telemetry.snapshot(sysid)
        nan3 = np.full(3, math.nan)
        if snap is not None and snap.has_position:
            lost = LostVehicle(sysid, snap.t_s, snap.pos_ned_m.copy(), snap.vel_ned_m_s.copy())
        else:
            lost = LostVehicle(sysid, self.link.clock.now_s(), nan3, nan3)
        self.lost[sysid] = lost
        self._lost_event(sysid).set()
        for listener in self._listeners:
            listener(lost)
        return lost

    def _lost_event(self, sysid: int) -> asyncio.Event:
        event = self._lost_events.get(sysid)
        if event is None:
            event = self._lost_events[sysid] = asyncio.Event()
            if sysid in self.lost:
                event.set()
        return event

    async def run(self, op: Callable[[Vehicle], Awaitable[Any]]) -> FleetResult:
        """``op`` on every active vehicle at once; a vehicle lost meanwhile is left out."""
        ids = self.active

        async def one(sysid: int) -> Any:
            work = asyncio.ensure_future(op(self.link.vehicle(sysid)))
            lost = asyncio.ensure_future(self._lost_event(sysid).wait())
            try:
                await asyncio.wait({work, lost}, return_when=asyncio.FIRST_COMPLETED)
            except asyncio.CancelledError:
                work.cancel()
                raise
            finally:
                lost.cancel()
            if not work.done():
                work.cancel()
                await asyncio.gather(work, return_exceptions=True)
                return _LEFT_OUT
            return work.result()

        outcomes = await asyncio.gather(*(one(s) for s in ids), return_exceptions=True)
        return FleetResult({s: o for s, o in zip(ids, outcomes, strict=True)
                            if o is not _LEFT_OUT and s not in self.lost})

    async def arm(self) -> FleetResult:
        return await self.run(lambda v: v.arm())

    async def takeoff(self, height_m: float) -> FleetResult:
        return await self.run(lambda v: v.takeoff(height_m))

    async def start_offboard(self) -> FleetResult:
        return await self.run(lambda v: v.start_offboard())

    async def wait_for(self, condition: Callable[[VehicleTelemetry], bool], timeout_s: float,
                       what: str = "condition") -> FleetResult:
        return await self.run(lambda v: v.wait_for(condition, timeout_s, what))

    def obstacles(self, t_s: float) -> list[tuple[int, np.ndarray, float]]:
        """(sysid, last centre NED, drift m) of every lost vehicle with a known position."""
        return [(s, lost.pos_ned_m, lost.drift_at(t_s)) for s, lost in self.lost.items()
                if lost.known]

    def keep_out(self, t_s: float, spec: SeparationSpec) -> list[KeepOut]:
        """Every lost vehicle as the solid planners keep clear of at ``t_s``
        (:meth:`SeparationSpec.keep_out` around where it may have drifted)."""
        out = []
        for s, centre, drift in self.obstacles(t_s):
            base, radius, height = spec.keep_out(centre, drift, GROUND_DOWN_M)
            out.append(KeepOut(s, base, radius, height))
        return out


@dataclass(frozen=True)
class KeepOut:
    """A vertical cylinder standing on ``base_ned_m``, ``height_m`` tall (metres, fleet NED)."""

    sysid: int
    base_ned_m: np.ndarray
    radius_m: float
    height_m: float


_LEFT_OUT = object()
