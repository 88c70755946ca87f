"""Link ↔ bus: vehicle states out, local trajectories in (on the link's event loop).

Out: every ``period`` (default 20 Hz of shared time) each vehicle's latest telemetry becomes a
:class:`~gcs.model.vehicle.VehicleState` on the bus (``publish_state``); a lost vehicle is
dropped (:meth:`Bridge.drop`): its states stop and it leaves the fleet's choice.

In: a worker's trajectory for vehicle ``id`` goes into that vehicle's
:class:`GuidedReference`, which the link's setpoint stream samples at send time. Which
trajectory every vehicle flies is decided for the whole fleet at once (:class:`FleetGuidance`):

* **local** — while every vehicle's newest worker trajectory is *fresh* (planned at most
  ``stale_s`` before the send time and not past its end), each flies its own;
* **global** — as soon as one vehicle's is stale or missing, *all* fly the verified mission
  plan: the plan is conflict-free only when every vehicle flies it, so a vehicle falling back
  alone beside neighbours on deviated MPC trajectories is not safe. The fleet returns to the
  local trajectories only after all of them have been fresh for ``holdoff_s`` in a row;
* **hold** — on the plan, a vehicle whose plan has ended reports itself expired and the
  stream holds it where it is (the stream's rule). A later fresh trajectory re-installs it.

The MPC tracks the plan to a few centimetres, so a switch is a small step; the largest one is
recorded (``max_switch_step_m``) with the number of fallbacks and the time on the plan.

Owners: once :meth:`Bridge.set_owners` has given it the vehicle → worker assignment (the
failover supervisor does, ``gcs.workers.failover``), the bridge takes a vehicle's
trajectories only from its assigned worker (``VehicleTrajectory.worker``) and drops the others
(``dropped_not_owner``), so a stalled worker that resumes never fights the one that took over.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcs.bus import SwarmBus, VehicleTrajectory
from gcs.bus.subscription import BusClosedError
from gcs.bus.wire import MAX_BATCH
from gcs.model.trajectory import Setpoint, Trajectory
from gcs.workers.plan_file import shifted
from gcs.workers.timewarp import TimeWarp

if TYPE_CHECKING:
    from gcs.link.link import GroundLink

log = logging.getLogger(__name__)

STALE_S = 1.0  # shared seconds: a worker trajectory planned longer ago is not used
STATE_PERIOD_S = 0.05


class Source:
    LOCAL = "local"
    GLOBAL = "global"


HOLDOFF_S = 1.0  # shared seconds every trajectory must stay fresh before the fleet leaves the plan


@dataclass
class FleetStats:
    """How the fleet was guided (shared-clock seconds, metres)."""

    fallbacks: int = 0  # switches of the whole fleet from the local trajectories to the plan
    returns: int = 0  # switches back to the local trajectories after a fallback
    on_plan_s: float = 0.0  # time on the plan after the first local period, until the plan ends
    max_switch_step_m: float = 0.0  # largest local ↔ plan setpoint distance at a switch

    def summary(self) -> dict:
        return {"fallbacks": self.fallbacks, "returns": self.returns,
                "on_plan_s": round(self.on_plan_s, 2),
                "max_switch_step_m": round(self.max_switch_step_m, 3)}


class FleetGuidance:
    """The fleet-wide choice between the local trajectories and the plan, with hysteresis.

    ``update(t_s)`` decides once per send time (vehicles the stream sends together share one
    ``t_s``) and again at that time only if a trajectory arrived since — an arrival only makes
    trajectories fresher, so with a hold-off it never switches the fleet within one send.
    The decision is a function of the send time, so vehicles sent at different instants of a
    period all switch within that period. Every member's :class:`GuidedReference` asks it.
    It starts on the plan."""

    def __init__(self, stale_s: float = STALE_S, holdoff_s: float = HOLDOFF_S) -> None:
        self.stale_s, self.holdoff_s = stale_s, holdoff_s
        self.members: list[GuidedReference] = []
        self.mode = Source.GLOBAL
        self.stats = FleetStats()
        self._t_s = -math.inf  # send time of the last decision
        self._fresh_since_s: float | None = None  # every member fresh since (on the plan)
        self._been_local = False
        self._plan_end_s = -math.inf
        self.arrived = False  # set by a member's new trajectory (any thread), read by update
        self.warp = TimeWarp()  # the governor's stop / restart of plan time (timewarp.py)

    def join(self, guided: GuidedReference) -> None:
        self.members.append(guided)
        self._plan_end_s = max(self._plan_end_s, guided.global_ref.t_end_s)

    def stop(self, t_s: float) -> None:
        """Pause: plan time ramps down to rest for every member at once (on the plan)."""
        self.warp.stop(t_s)
        self.mode, self._fresh_since_s = Source.GLOBAL, None

    def restart(self, t_s: float) -> float:
        """Resume: plan time ramps up again; every global reference shifts by the returned
        shift [s] (the mission clock's offset must grow by it), the old-clock local
        trajectories are dropped, and the fleet stays on the plan until the workers'
        trajectories on the new clock are fresh for the hold-off."""
        shift = self.warp.restart(t_s)
        for g in self.members:
            g.shift(shift)
        self._plan_end_s += shift
        self.mode, self._fresh_since_s = Source.GLOBAL, None
        self.arrived = True
        return shift

    def leave(self, guided: GuidedReference) -> None:
        """``guided`` no longer counts in the fleet's choice (its vehicle was lost)."""
        if guided in self.members:
            self.members.remove(guided)
            self.arrived = True  # decide again at the next send

    def fresh(self, guided: GuidedReference, t_s: float) -> Trajectory | None:
        """``guided``'s newest local trajectory if it is fresh at ``t_s``, else None."""
        local = guided.local
        if local is None or local.expired(t_s) or t_s - local.t_start_s > self.stale_s:
            return None
        return local

    def update(self, t_s: float) -> str:
        """The fleet's source (:class:`Source`) at send time ``t_s``."""
        if t_s == self._t_s and not self.arrived:
            return self.mode
        self.arrived = False  # before reading the trajectories: a later arrival sets it again
        if self.warp.active:  # stopping, stopped or restarting: everyone on the warped plan
            self._t_s, self._fresh_since_s = t_s, None
            return self.mode
        if self.mode == Source.GLOBAL and self._been_local and self._t_s < self._plan_end_s:
            self.stats.on_plan_s += max(0.0, min(t_s, self._plan_end_s) - self._t_s)
        self._t_s = t_s
        all_fresh = all(self.fresh(g, t_s) is not None for g in self.members)
        if self.mode == Source.LOCAL:
            if not all_fresh:
                self._switch(Source.GLOBAL, t_s)
                if t_s < self._plan_end_s:
                    self.stats.fallbacks += 1
        elif not all_fresh or not self.members:
            self._fresh_since_s = None
        elif self._fresh_since_s is None:
            self._fresh_since_s = t_s
        if (self.mode == Source.GLOBAL and self._fresh_since_s is not None
                and t_s - self._fresh_since_s >= self.holdoff_s):
            if self._been_local:
                self.stats.returns += 1
            self._switch(Source.LOCAL, t_s)
            self._been_local = True
        return self.mode

    def _switch(self, mode: str, t_s: float) -> None:
        self.mode, self._fresh_since_s = mode, None
        for g in self.members:
            if g.local is not None and not g.global_ref.expired(t_s):
                step = float(np.linalg.norm(g.local.sample(t_s).pos_ned_m
                                            - g.global_ref.sample(t_s).pos_ned_m))
                self.stats.max_switch_step_m = max(self.stats.max_switch_step_m, step)


class GuidedReference:
    """A link ``Reference`` (``expired``/``sample``): the local trajectory while the fleet is
    on local trajectories, else the global one, else (the plan ended) hold.

    Without ``fleet`` it is a fleet of one with no hold-off: its own local trajectory while
    that is fresh (``stale_s``), else the plan."""

    def __init__(self, global_ref: Trajectory, fleet: FleetGuidance | None = None,
                 stale_s: float = STALE_S) -> None:
        self.global_ref = global_ref
        self.fleet = fleet if fleet is not None else FleetGuidance(stale_s, holdoff_s=0.0)
        self.fleet.join(self)
        self._local: Trajectory | None = None
        self.samples = {Source.LOCAL: 0, Source.GLOBAL: 0}

    @property
    def local(self) -> Trajectory | None:
        """The worker's newest trajectory (replaced atomically by the bus thread)."""
        return self._local

    @local.setter
    def local(self, trajectory: Trajectory | None) -> None:
        self._local = trajectory
        self.fleet.arrived = True

    def expired(self, t_s: float) -> bool:
        if self.fleet.update(t_s) == Source.LOCAL:
            return False  # every member's local trajectory is fresh at t_s
        return self.global_ref.expired(self.fleet.warp.at(t_s)[0])

    def sample(self, t_s: float) -> Setpoint:
        local = self.local if self.fleet.update(t_s) == Source.LOCAL else None
        if local is not None:  # read after the decision: the one checked fresh, or newer
            self.samples[Source.LOCAL] += 1
            return local.sample(t_s)
        self.samples[Source.GLOBAL] += 1
        return self._global_sample(t_s)

    def position_at(self, t_s: float) -> np.ndarray:
        """Where this vehicle is told to be at ``t_s`` (no decision made, nothing counted)."""
        local = self.fleet.fresh(self, t_s) if self.fleet.mode == Source.LOCAL else None
        if local is not None:
            return local.sample(t_s).pos_ned_m
        return self._global_sample(t_s).pos_ned_m

    def _global_sample(self, t_s: float) -> Setpoint:
        """The plan at the fleet's (possibly warped) plan time, velocity and acceleration by
        the chain rule (timewarp.py)."""
        tau, rate, rate_dot = self.fleet.warp.at(t_s)
        if rate == 1.0 and rate_dot == 0.0:
            return self.global_ref.sample(t_s)
        sp = self.global_ref.sample(tau)
        return Setpoint(t_s, sp.pos_ned_m, sp.vel_ned_m_s * rate,
                        sp.acc_ned_m_s2 * rate * rate + sp.vel_ned_m_s * rate_dot, sp.yaw_rad)

    def shift(self, shift_s: float) -> None:
        """The plan resumes ``shift_s`` later; the old-clock local trajectory is dropped."""
        self.global_ref = shifted(self.global_ref, shift_s)
        self._local = None


class Bridge:
    """Publishes states of ``sysids`` and routes their trajectories into guided references."""

    def __init__(self, link: GroundLink, bus: SwarmBus, sysids: list[int],
                 period_s: float = STATE_PERIOD_S) -> None:
        self.link, self.bus = link, bus
        self.sysids = list(sysids)
        self.period_s = period_s
        self.guided: dict[int, GuidedReference] = {}
        self.fleet = FleetGuidance()
        self.history: list[GuidedReference] = []  # every one installed (for the report)
        self.received = 0
        self.dropped_not_owner = 0  # trajectories from a worker that does not own the vehicle
        self._owners: Mapping[int, str] | None = None  # None: from any worker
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
        """Fly each sysid on its global reference, refined by workers' trajectories (one
        fleet: all on local trajectories or all on the plan)."""
        self.fleet = FleetGuidance()
        for sysid, ref in references.items():
            guided = GuidedReference(ref, self.fleet)
            self.guided[sysid] = guided
            self.history.append(guided)
            self.link.vehicle(sysid).set_reference(guided)

    def drop(self, sysid: int) -> None:
        """A lost vehicle: no more states of it on the bus (its last one would be carried on
        at its last velocity), no more trajectories for it, and it leaves the fleet's choice
        between local trajectories and the plan."""
        if sysid in self.sysids:
            self.sysids.remove(sysid)
        guided = self.guided.pop(sysid, None)
        if guided is not None:
            self.fleet.leave(guided)

    def release(self) -> None:
        """Stop installing worker trajectories (another phase owns the references now)."""
        self.guided.clear()

    def set_owners(self, owners: Mapping[int, str] | None) -> None:
        """Take each vehicle's trajectories only from ``owners[vehicle]`` from now on (none
        for a vehicle absent from it); None takes them from any worker (the default)."""
        self._owners = None if owners is None else dict(owners)  # replaced in one store

    def stats(self) -> dict:
        """The fleet's guidance figures (:class:`FleetStats`): fallbacks to the plan, time on it."""
        return self.fleet.stats.summary()

    def _on_trajectory(self, message: VehicleTrajectory) -> None:
        """On the bus's thread: swap the trajectory in (one attribute store), nothing more."""
        sysid, traj = message.vehicle_id, message.trajectory
        guided = self.guided.get(sysid)
        if guided is None:
            return
        owners = self._owners
        if owners is not None and message.worker != owners.get(sysid):
            self.dropped_not_owner += 1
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
        """Publish every vehicle's latest state, all in one batch sample (one Zenoh put per
        period instead of one per vehicle: at 27 vehicles the per-vehicle puts were a fifth of
        the ground station's CPU). The flown figures are recorded by the mission layer from
        every telemetry message, :mod:`gcs.mission.flown`."""
        states = []
        for sysid in list(self.sysids):
            snap = self.link.telemetry.snapshot(sysid)
            if (snap is None or not snap.has_position or not math.isfinite(snap.t_s)
                    or not np.all(np.isfinite(snap.vel_ned_m_s))):
                continue
            states.append(snap.to_vehicle_state())
        for first in range(0, len(states), MAX_BATCH):  # one sample for up to 1024 vehicles
            self.bus.publish_states(states[first:first + MAX_BATCH])

    async def _run(self) -> None:
        wall = self.link.clock.wall_seconds(self.period_s)
        while True:
            try:
                self.publish_states()
            except BusClosedError:  # the mission is ending (the bus closes before the task)
                log.info("bridge: the bus is closed; no more states")
                return
            await asyncio.sleep(wall)
