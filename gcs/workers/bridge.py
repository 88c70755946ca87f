"""Link ↔ bus: vehicle states out, local trajectories in (on the link's event loop).

Out: every ``period`` (default 20 Hz of shared time) each vehicle's latest telemetry becomes a
:class:`~gcs.model.vehicle.VehicleState` on the bus (``publish_state``); the same
positions are recorded (:class:`FlightRecord`) for the flown-separation report.

In: a worker's trajectory for vehicle ``id`` goes into that vehicle's
:class:`GuidedReference`, which the link's setpoint stream samples at send time:

* the worker's newest trajectory, while it is *fresh* (planned at most ``stale_s`` before the
  send time and not past its end);
* else the vehicle's global reference (the verified mission plan) — a worker that stops or
  falls behind hands the vehicle back to the plan, not to a stale prediction;
* else (the global reference has ended too) it reports itself expired and the stream holds
  the vehicle where it is (the stream's rule). A later fresh trajectory re-installs it.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gcs.bus import SwarmBus, VehicleTrajectory
from gcs.model.trajectory import Setpoint, Trajectory

if TYPE_CHECKING:
    from gcs.link.link import GroundLink

log = logging.getLogger(__name__)

STALE_S = 1.0  # shared seconds: a worker trajectory planned longer ago is not used
STATE_PERIOD_S = 0.05


class Source:
    LOCAL = "local"
    GLOBAL = "global"


class GuidedReference:
    """A link ``Reference`` (``expired``/``sample``): local trajectory, else global, else hold."""

    def __init__(self, global_ref: Trajectory, stale_s: float = STALE_S) -> None:
        self.global_ref = global_ref
        self.stale_s = stale_s
        self.local: Trajectory | None = None  # replaced atomically by the bus thread
        self.samples = {Source.LOCAL: 0, Source.GLOBAL: 0}

    def _fresh_local(self, t_s: float) -> Trajectory | None:
        local = self.local
        if local is None or local.expired(t_s) or t_s - local.t_start_s > self.stale_s:
            return None
        return local

    def expired(self, t_s: float) -> bool:
        return self._fresh_local(t_s) is None and self.global_ref.expired(t_s)

    def sample(self, t_s: float) -> Setpoint:
        local = self._fresh_local(t_s)
        if local is not None:
            self.samples[Source.LOCAL] += 1
            return local.sample(t_s)
        self.samples[Source.GLOBAL] += 1
        return self.global_ref.sample(t_s)


@dataclass
class FlightRecord:
    """Positions of every vehicle at the bridge's ticks (shared-clock seconds, NED)."""

    t_s: list[float] = field(default_factory=list)
    pos_ned_m: list[np.ndarray] = field(default_factory=list)  # (N, 3) per tick, NaN unknown

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.t_s:
            return np.zeros(0), np.zeros((0, 0, 3))
        return np.array(self.t_s), np.stack(self.pos_ned_m)


class Bridge:
    """Publishes states of ``sysids`` and routes their trajectories into guided references."""

    def __init__(self, link: GroundLink, bus: SwarmBus, sysids: list[int],
                 period_s: float = STATE_PERIOD_S) -> None:
        self.link, self.bus = link, bus
        self.sysids = list(sysids)
        self.period_s = period_s
        self.guided: dict[int, GuidedReference] = {}
        self.history: list[GuidedReference] = []  # every one installed (for the report)
        self.record = FlightRecord()
        self.received = 0
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subscription = bus.subscribe_trajectories(self._on_trajectory)

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._task = self._loop.create_task(self._run())

    async def stop(self) -> None:
        self._subscription.close()
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None

    # ------------------------------------------------------------ guidance
    def guide(self, references: dict[int, Trajectory]) -> None:
        """Fly each sysid on its global reference, refined by workers' trajectories."""
        for sysid, ref in references.items():
            guided = GuidedReference(ref)
            self.guided[sysid] = guided
            self.history.append(guided)
            self.link.vehicle(sysid).set_reference(guided)

    def release(self) -> None:
        """Stop installing worker trajectories (another phase owns the references now)."""
        self.guided.clear()

    def _on_trajectory(self, message: VehicleTrajectory) -> None:
        """On the bus's thread: swap the trajectory in (one attribute store), nothing more."""
        sysid, traj = message.vehicle_id, message.trajectory
        guided = self.guided.get(sysid)
        if guided is None:
            return
        self.received += 1
        guided.local = traj
        if self._loop is not None and self.link.stream.is_holding(sysid):
            # The stream dropped the reference for a hold: a fresh plan re-installs it.
            self._loop.call_soon_threadsafe(self._reinstall, sysid, guided)

    def _reinstall(self, sysid: int, guided: GuidedReference) -> None:
        if self.guided.get(sysid) is guided and self.link.stream.is_holding(sysid):
            self.link.vehicle(sysid).set_reference(guided)

    # ------------------------------------------------------------ states out
    def publish_states(self) -> None:
        """Publish every vehicle's latest state; record all positions carried to one instant
        (each snapshot moved to now at its velocity: raw latest samples mix instants)."""
        now = self.link.clock.now_s()
        row = np.full((len(self.sysids), 3), math.nan)
        for k, sysid in enumerate(self.sysids):
            snap = self.link.telemetry.snapshot(sysid)
            if (snap is None or not snap.has_position or not math.isfinite(snap.t_s)
                    or not np.all(np.isfinite(snap.vel_ned_m_s))):
                continue
            row[k] = snap.pos_ned_m + snap.vel_ned_m_s * (now - snap.t_s)
            self.bus.publish_state(snap.to_vehicle_state())
        self.record.t_s.append(now)
        self.record.pos_ned_m.append(row)

    async def _run(self) -> None:
        wall = self.link.clock.wall_seconds(self.period_s)
        while True:
            self.publish_states()
            await asyncio.sleep(wall)
