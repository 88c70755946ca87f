"""Per-vehicle telemetry: typed snapshots and an async stream, from the codec's samples.

The network's dispatch table feeds :class:`Telemetry` on the event loop; each message updates
a mutable record in place (a few attribute stores). :meth:`Telemetry.snapshot` builds the
frozen :class:`VehicleTelemetry` on demand. Positions are in the fleet's common NED frame
(via :mod:`gcs.link.frames`); ``t_s`` is the shared clock (:mod:`gcs.clock`) at reception.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import numpy as np

from gcs.clock import SharedClock
from gcs.link import codec
from gcs.link.autopilots.base import AutopilotProfile, TakeoffSite
from gcs.link.frames import FrameOffsets
from gcs.link.network import Network, Route
from gcs.link.samples import (
    Attitude,
    Battery,
    ExtendedState,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LocalPosition,
)
from gcs.model.vehicle import LandedState, VehicleState

_NAN3 = np.full(3, math.nan)


@dataclass(frozen=True)
class VehicleTelemetry:
    """What the ground station knows of one vehicle (fleet NED frame, SI units)."""

    sysid: int
    t_s: float  # shared-clock time the latest position arrived (NaN before any)
    pos_ned_m: np.ndarray  # fleet frame; NaN while the position or frame offset is unknown
    vel_ned_m_s: np.ndarray
    pos_own_ned_m: np.ndarray  # the vehicle's own local frame
    time_boot_s: float  # the vehicle's stamp of that position
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    mode: str
    armed: bool
    landed: LandedState
    battery_v: float
    battery_frac: float
    last_heard_s: float  # shared-clock time of the latest message of any kind
    autopilot: str
    link_rate_hz: float = math.nan  # messages per second over the last second
    link_drop_ratio: float = math.nan  # frames lost / sent, from sequence numbers

    @property
    def has_position(self) -> bool:
        return bool(np.all(np.isfinite(self.pos_ned_m)))

    def to_vehicle_state(self) -> VehicleState:
        """The shared model type (gcs.model.vehicle.VehicleState)."""
        return VehicleState(self.sysid, self.t_s, self.pos_ned_m.copy(), self.vel_ned_m_s.copy(),
                            self.yaw_rad, self.armed, self.mode, self.landed)


class _Record:
    __slots__ = ("armed", "attitude", "battery", "glob", "home", "landed", "mode", "pos", "route",
                 "t_s")

    def __init__(self, route: Route) -> None:
        self.route = route
        self.t_s = math.nan
        self.pos: LocalPosition | None = None
        self.attitude: Attitude | None = None
        self.battery: Battery | None = None
        self.home: HomePosition | None = None
        self.glob: GlobalPosition | None = None
        self.mode = ""
        self.armed = False
        self.landed = LandedState.UNKNOWN


class Telemetry:
    """Subscribes to the network; ``profile_of(sysid)`` decodes modes."""

    def __init__(self, network: Network, clock: SharedClock, frames: FrameOffsets,
                 profile_of: Callable[[int], AutopilotProfile]) -> None:
        self.network = network
        self.clock = clock
        self.frames = frames
        self.profile_of = profile_of
        self._records: dict[int, _Record] = {}
        self._queues: list[tuple[int | None, asyncio.Queue]] = []
        self._callbacks: list[Callable[[VehicleTelemetry], None]] = []
        sub = network.subscribe
        sub(codec.MSG_ID_LOCAL_POSITION_NED, self._on_position)
        sub(codec.MSG_ID_HEARTBEAT, self._on_heartbeat)
        sub(codec.MSG_ID_ATTITUDE, self._on_attitude)
        sub(codec.MSG_ID_SYS_STATUS, self._on_battery)
        sub(codec.MSG_ID_EXTENDED_SYS_STATE, self._on_extended)
        sub(codec.MSG_ID_HOME_POSITION, self._on_home)
        sub(codec.MSG_ID_GLOBAL_POSITION_INT, self._on_global)

    # ------------------------------------------------------------ queries
    def sysids(self) -> list[int]:
        return sorted(self._records)

    def snapshot(self, sysid: int) -> VehicleTelemetry | None:
        """The latest of ``sysid``, or None if it never sent anything we use."""
        rec = self._records.get(sysid)
        if rec is None:
            return None
        pos = rec.pos
        offset = self.frames.offset(sysid)
        if pos is None:
            own, vel, fleet, boot = _NAN3, _NAN3, _NAN3, math.nan
        else:
            own, vel, boot = pos.pos_own_ned_m, pos.vel_ned_m_s, pos.time_boot_s
            fleet = own + offset if offset is not None else _NAN3
        att = rec.attitude
        bat = rec.battery
        route = self.network.route(sysid) or rec.route  # follows a vehicle that moved
        mono_silence = self.network.monotonic() - route.liveness.last_heard_s
        last_heard = self.clock.now_s() - mono_silence * self.clock.speedup
        return VehicleTelemetry(
            sysid, rec.t_s, fleet.copy(), vel.copy(), own.copy(), boot,
            att.roll_rad if att else math.nan, att.pitch_rad if att else math.nan,
            att.yaw_rad if att else math.nan, rec.mode, rec.armed, rec.landed,
            bat.voltage_v if bat else math.nan, bat.remaining_frac if bat else math.nan,
            last_heard, self.profile_of(sysid).name, route.rate.rate_hz,
            route.sequence.drop_ratio)

    def home(self, sysid: int) -> HomePosition | None:
        """The latest HOME_POSITION of ``sysid`` (None until one arrived)."""
        rec = self._records.get(sysid)
        return None if rec is None else rec.home

    def takeoff_site(self, sysid: int) -> TakeoffSite | None:
        """Home altitude, current latitude/longitude and yaw, when all are known."""
        rec = self._records.get(sysid)
        if rec is None or rec.home is None or rec.glob is None or rec.attitude is None:
            return None
        geo = rec.glob.geo
        return TakeoffSite(rec.home.geo.alt_m, geo.lat_deg, geo.lon_deg, rec.attitude.yaw_rad)

    def snapshots(self) -> dict[int, VehicleTelemetry]:
        return {s: snap for s in self._records if (snap := self.snapshot(s)) is not None}

    def on_update(self, callback: Callable[[VehicleTelemetry], None]) -> None:
        """Call ``callback(snapshot)`` on each position and each mode/armed/landed change."""
        self._callbacks.append(callback)

    async def updates(self, sysid: int | None = None, maxsize: int = 256,
                      ) -> AsyncIterator[VehicleTelemetry]:
        """Async stream of snapshots (one vehicle, or all). A slow consumer loses the oldest."""
        queue: asyncio.Queue = asyncio.Queue(maxsize)
        entry = (sysid, queue)
        self._queues.append(entry)
        try:
            while True:
                yield await queue.get()
        finally:
            self._queues.remove(entry)

    # ------------------------------------------------------------ handlers
    def _record(self, route: Route) -> _Record:
        rec = self._records.get(route.sysid)
        if rec is None:
            rec = self._records[route.sysid] = _Record(route)
        return rec

    def _notify(self, sysid: int) -> None:
        if not (self._queues or self._callbacks):
            return
        snap = self.snapshot(sysid)
        for callback in self._callbacks:
            callback(snap)
        for wanted, queue in self._queues:
            if wanted is None or wanted == sysid:
                if queue.full():
                    queue.get_nowait()
                queue.put_nowait(snap)

    def _on_position(self, route: Route, pos: LocalPosition) -> None:
        rec = self._record(route)
        rec.pos = pos
        rec.t_s = self.clock.now_s()
        self._notify(route.sysid)

    def _on_heartbeat(self, route: Route, hb: Heartbeat) -> None:
        if route.heartbeat is None or self.network.route(route.sysid) is not route:
            return  # not a vehicle (another GCS), or another component of it (camera, ...)
        rec = self._record(route)
        mode = self.profile_of(route.sysid).decode_mode(hb.base_mode, hb.custom_mode)
        if mode != rec.mode or hb.armed != rec.armed:
            rec.mode, rec.armed = mode, hb.armed
            self._notify(route.sysid)

    def _on_attitude(self, route: Route, att: Attitude) -> None:
        self._record(route).attitude = att

    def _on_battery(self, route: Route, bat: Battery) -> None:
        self._record(route).battery = bat

    def _on_extended(self, route: Route, ext: ExtendedState) -> None:
        rec = self._record(route)
        if ext.landed is not rec.landed:
            rec.landed = ext.landed
            self._notify(route.sysid)

    def _on_home(self, route: Route, home: HomePosition) -> None:
        self._record(route).home = home
        self.frames.on_home(route.sysid, home)

    def _on_global(self, route: Route, glob: GlobalPosition) -> None:
        rec = self._record(route)
        rec.glob = glob
        if rec.pos is not None:
            self.frames.on_global(route.sysid, glob, rec.pos.pos_own_ned_m)
