"""The planned mission: SIPP mission plan as the global reference, MPC + APF workers on top.

``PlannedMission(link, scenario, sysids, operator).run()`` (the link already up, the vehicles
discovered and through preflight):

1. plans the whole mission (``plan_mission``; refuses to fly a plan that is not verified),
   writes the part the workers fly (τ₀ … handover) to a plan file, opens the swarm bus as a
   Zenoh router on a loopback port with the bridge (states out, trajectories in) and starts
   ``workers`` ``gcs worker`` processes (contiguous groups of sysids), which load meanwhile;
2. takes off with the autopilot (arm, takeoff, climb), switches to offboard and glides to the
   plan's position at the end of its climb τ₀;
3. starts the mission clock: plan time τ is shared time τ + offset. It publishes the clock
   on the bus (``swarm/<fleet>/mission/clock``, again every second: a late worker gets it
   too), where the workers take it from, gives the bridge each vehicle's global reference
   (the plan from τ₀ to the handover, shifted; before it starts the vehicles hold its first
   point) and starts the moving obstacles on that clock — the plan avoided them at plan
   times, so their scripted time is plan time; before the mission clock starts they are not
   published;
4. flies: the bridge streams every vehicle's worker trajectory while all are fresh, else
   every vehicle's global reference (fleet-wide: ``gcs.workers.bridge.FleetGuidance``); it
   waits out every formation / waypoint leg and its hold, and measures how far each vehicle
   is from its target at the end of the hold;
5. at the start of the landing descent (after the plan's approach to 2 m above distinct spots,
   or straight below) hands the vehicles to the operator's landing (land, ground, disarm).

``report`` holds the flown separation / clearance (``gcs.workers.report``) and worker stats.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gcs.bus import BusConfig, BusMode
from gcs.bus.zenoh_bus import ZenohBus
from gcs.config.types import PhaseKind, Scenario
from gcs.errors import UserError
from gcs.global_planning.multi.mission import MissionPlan, MissionStatus, plan_mission
from gcs.model.mission_clock import MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.runtime.legs import StraightLinePlanner
from gcs.runtime.members import FleetMembers
from gcs.runtime.operator import Operator
from gcs.runtime.takeoff import take_off
from gcs.runtime.waypoints import WaypointMission
from gcs.workers.bridge import Bridge, Source
from gcs.workers.failover import WorkerSupervisor  # FAILOVER (h-failover)
from gcs.workers.governor import Governor, GovernorParams
from gcs.workers.mission_clock import MissionClockBeacon
from gcs.workers.obstacles import ObstaclePublisher
from gcs.workers.plan_file import save_references, shifted, window
from gcs.workers.processes import WorkerPool, WorkerStartError, split_ids

if TYPE_CHECKING:
    from gcs.link.link import GroundLink

log = logging.getLogger(__name__)

LEAD_S = 1.0  # shared seconds between handing out the offset and the mission clock's τ₀
SLACK_WALL_S = 15.0
MAX_PAUSE_S = 30.0  # shared seconds the governor may hold the mission clock before aborting
PAUSE_POLL_S = 0.1  # shared seconds between looks at the (pausable) mission clock
DEFAULT_WORKERS = 2
DEFAULT_RATE_HZ = 10.0


class PlannedMissionError(UserError):
    """The mission plan cannot be flown (names the scenario and the reason)."""


@dataclass
class PlannedPhase:
    kind: str
    name: str | None
    wall_s: float
    max_error_m: float = math.nan  # worst distance to its target at the end of the hold


@dataclass
class PlannedResult:
    phases: list[PlannedPhase] = field(default_factory=list)
    landed: bool = False


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _handover_time(plan: MissionPlan, scenario: Scenario) -> float:
    """Plan time at which the landing descent starts (the operator lands from there)."""
    for leg in plan.legs:
        if leg.kind == PhaseKind.LAND.value:
            phase = scenario.mission.phases[leg.phase]
            return leg.t_end_s if phase.targets_ned_m is not None else leg.t_start_s
    return plan.trajectories[0].t_end_s


class PlannedMission:
    """Flies ``scenario``'s planned mission with ``sysids`` (sysids[k] = plan vehicle k)."""

    def __init__(self, link: GroundLink, scenario: Scenario, sysids: list[int],
                 operator: Operator | None = None, workers: int = DEFAULT_WORKERS,
                 rate_hz: float = DEFAULT_RATE_HZ, plan: MissionPlan | None = None,
                 members: FleetMembers | None = None) -> None:
        self.link, self.scenario, self.sysids = link, scenario, list(sysids)
        self.members = members or FleetMembers(link, sysids)
        self.operator = operator or Operator(link, sysids, scenario.separation,
                                             members=self.members)
        self.n_workers, self.rate_hz = workers, rate_hz
        self.plan = plan
        self.result = PlannedResult()
        self.on_phase: Callable[[PlannedPhase], None] | None = None  # after each phase
        self.safety_active: Callable[[], bool] = lambda: False  # the mission layer's supervisor
        self.governor: Governor | None = None
        self.governor_params = GovernorParams()
        self.report: dict = {}
        self.offset_s = math.nan
        p = scenario.planning
        self.glide = StraightLinePlanner(p.vmax_m_s, p.amax_m_s2)

    async def run(self) -> PlannedResult:
        if self.plan is None:
            t0 = time.monotonic()
            self.plan = await asyncio.to_thread(plan_mission, self.scenario)
            self.report["planning_wall_s"] = round(time.monotonic() - t0, 2)
        if self.plan.status is not MissionStatus.VERIFIED:
            raise PlannedMissionError(f"{self.scenario.path}: the mission plan is "
                                      f"{self.plan.status.value}; not flying it")
        tau0, tau_end = self._window()
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        bus = ZenohBus(BusConfig(fleet=self.scenario.name, mode=BusMode.ROUTER,
                                 listen=(endpoint,)))
        try:
            bridge = Bridge(self.link, bus, self.sysids)
            obstacles = ObstaclePublisher(bus, self.scenario.world.moving, self.link.clock,
                                          extra=self._lost_obstacles)
            beacon = MissionClockBeacon(bus)
            with tempfile.TemporaryDirectory(prefix="gcs-plan-") as tmp:
                plan_path = Path(tmp) / "plan.npz"
                save_references(plan_path, {s: window(self.plan.trajectories[k], tau0, tau_end)
                                            for k, s in enumerate(self.sysids)})
                # What a worker on another machine needs (docs/demo.md): the router to bridge
                # to and the plan file to copy (it lives as long as this flight).
                self.report["bus_endpoint"] = endpoint
                log.info("swarm bus router on %s (fleet %s); plan file %s", endpoint,
                         self.scenario.name, plan_path)
                pool = WorkerPool(self.scenario.path, plan_path,
                                  split_ids(self.sysids, self.n_workers), endpoint,
                                  self.rate_hz, self.link.clock.speedup,
                                  assigned=True)  # FAILOVER: workers follow the assignment
                # FAILOVER (h-failover): watches the workers, moves a dead / stalled one's
                # vehicles to the others; started once the workers plan (_fly).
                self._supervisor = WorkerSupervisor(pool, bus, self.link.clock, bridge)
                starting = asyncio.get_running_loop().run_in_executor(None, pool.start)
                try:
                    bridge.start()
                    await self._fly(bridge, obstacles, beacon, pool, starting, tau0, tau_end)
                finally:
                    # Never stop a pool while it is still starting (Ctrl-C in the takeoff).
                    await asyncio.gather(starting, return_exceptions=True)
                    if self.governor is not None:
                        await self.governor.stop()
                        self.report["governor"] = self.governor.summary()
                    await self._supervisor.stop()  # FAILOVER: before the pool stops
                    self.report["failovers"] = pool.failovers  # FAILOVER
                    self.report["worker_supervisor"] = self._supervisor.summary()  # FAILOVER
                    await obstacles.stop()
                    await beacon.stop()
                    await bridge.stop()
                    self.report["worker_stats"] = await asyncio.to_thread(pool.stop)
                    self._finish_report(bridge)
        finally:
            bus.close()
        return self.result

    def _window(self) -> tuple[float, float]:
        """Plan times [τ₀, handover] the workers fly: from the end of the climb to the start
        of the landing descent."""
        takeoff = next((leg for leg in self.plan.legs if leg.kind == PhaseKind.TAKEOFF.value),
                       None)
        if takeoff is None:
            raise PlannedMissionError(f"{self.scenario.path}: the mission has no takeoff phase")
        return takeoff.t_end_s, _handover_time(self.plan, self.scenario)

    # ------------------------------------------------------------ phases
    async def _fly(self, bridge: Bridge, obstacles: ObstaclePublisher,
                   beacon: MissionClockBeacon, pool: WorkerPool, starting: asyncio.Future,
                   tau0: float, tau_end: float) -> None:
        plan, sc, clock = self.plan, self.scenario, self.link.clock
        k_takeoff, takeoff = next((k, p) for k, p in enumerate(sc.mission.phases)
                                  if p.kind is PhaseKind.TAKEOFF)
        start = time.monotonic()
        log.info("phase %d: takeoff", k_takeoff)
        await take_off(self.link, self.members, takeoff.height_m,
                       {s: plan.trajectories[k].sample(tau0).pos_ned_m
                        for k, s in enumerate(self.sysids)}, self.glide)
        self._phase_done(PlannedPhase("takeoff", None, time.monotonic() - start))
        try:
            await starting  # the workers have loaded
            workers_up = True
        except WorkerStartError as exc:  # airborne now: fly the verified plan without them
            log.warning("%s; flying the global plan alone", exc)
            self.report["worker_error"] = str(exc)
            workers_up = False
        self.report["worker_pids"] = pool.pids
        # The mission clock (one per flight: epoch 1), on the bus for every worker.
        self.offset_s = clock.now_s() + LEAD_S - tau0
        beacon.start(MissionClock(self.offset_s, epoch=1))
        # Cut at the handover: after it the stream holds each vehicle until the landing.
        refs = {s: shifted(window(plan.trajectories[k], tau0, tau_end), self.offset_s)
                for k, s in enumerate(self.sysids)}
        bridge.guide({s: refs[s] for s in self.members.active})
        for lost in self.members.lost.values():  # lost in the takeoff
            bridge.drop(lost.sysid)
        self.members.on_lost(lambda lost: bridge.drop(lost.sysid))
        obstacles.offset_s = self.offset_s
        obstacles.start()
        self._epoch = 1
        self.governor = self._governor(bridge, obstacles, beacon)
        self.governor.start()
        if workers_up:
            try:
                await asyncio.to_thread(pool.begin)
            except WorkerStartError as exc:
                log.warning("%s; the bridge falls back to the global plan", exc)
                self.report["worker_error"] = str(exc)
            self._supervisor.start()  # FAILOVER: first assignment, then watch the workers
        for leg in plan.legs:
            if leg.kind not in (PhaseKind.FORMATION.value, PhaseKind.WAYPOINTS.value):
                continue
            phase = sc.mission.phases[leg.phase]
            start = time.monotonic()
            await self._until(leg.t_start_s)
            log.info("phase %d: %s %s", leg.phase, leg.kind, leg.target)
            await self._until(leg.t_end_s + phase.hold_s - 0.2)
            error = self._error_at(leg.t_end_s)
            self._phase_done(PlannedPhase(leg.kind, leg.target, time.monotonic() - start, error))
        start = time.monotonic()
        await self._until(tau_end)
        await self.governor.stop()
        self.report["governor"] = self.governor.summary()
        bridge.release()
        k_land, land = next(((k, p) for k, p in enumerate(sc.mission.phases)
                             if p.kind is PhaseKind.LAND), (-1, None))
        if land is not None:
            log.info("phase %d: land", k_land)
            if land.targets_ned_m is not None:
                # The plan assigned the spots (Hungarian): land each on the one it flew above.
                self.operator.landing_ne_m = {s: refs[s].sample(tau_end + self.offset_s)
                                              .pos_ned_m[:2] for s in self.sysids}
            (await self.operator.land_all(timeout_s=clock.wall_seconds(30.0)
                                          + SLACK_WALL_S)).raise_first()
            self.result.landed = True
            self._phase_done(PlannedPhase("land", None, time.monotonic() - start))

    def _phase_done(self, phase: PlannedPhase) -> None:
        self.result.phases.append(phase)
        if self.on_phase is not None:
            self.on_phase(phase)

    async def _until(self, tau_s: float) -> None:
        """Sleep until plan time ``tau_s`` on the mission clock (which the governor may pause:
        the offset grows by each pause; a pause longer than MAX_PAUSE_S aborts)."""
        clock = self.link.clock
        while True:
            governor = self.governor
            if governor is not None and governor.paused:
                paused_s = clock.now_s() - governor.pauses[-1].t_s
                if paused_s > MAX_PAUSE_S:
                    raise PlannedMissionError(
                        f"{self.scenario.path}: the mission clock has been paused for "
                        f"{paused_s:.0f} s ({governor.pauses[-1].reason}); giving up")
                await asyncio.sleep(clock.wall_seconds(PAUSE_POLL_S))
                continue
            delay = clock.monotonic_at(tau_s + self.offset_s) - time.monotonic()
            if delay <= 0:
                return
            await asyncio.sleep(min(delay, clock.wall_seconds(PAUSE_POLL_S)))

    def _governor(self, bridge: Bridge, obstacles: ObstaclePublisher,
                  beacon: MissionClockBeacon) -> Governor:
        """The time governor on this mission: tracking lag of every active vehicle against
        the point it is told to be at; pause = hold; resume = the clock shifted by the pause."""
        link = self.link

        def lags(t_s: float) -> dict[int, float]:
            out = {}
            for s in self.members.active:
                guided, snap = bridge.guided.get(s), link.telemetry.snapshot(s)
                if guided is None or snap is None or not snap.has_position:
                    continue
                here = snap.pos_ned_m + snap.vel_ned_m_s * max(0.0, t_s - snap.t_s)
                out[s] = float(np.linalg.norm(here - guided.position_at(t_s)))
            return out

        def freeze(t_s: float) -> None:
            bridge.fleet.stop(t_s)
            obstacles.hold_at_s = bridge.fleet.warp.rest_time_s()  # the plan time of rest

        def resume(t_s: float) -> float:
            shift = bridge.fleet.restart(t_s)
            self.offset_s += shift
            self._epoch += 1
            beacon.start(MissionClock(self.offset_s, epoch=self._epoch))
            obstacles.offset_s, obstacles.hold_at_s = self.offset_s, None
            return shift

        supervisor = self._supervisor
        return Governor(link.clock, lags, self.safety_active, freeze, resume,
                        self.governor_params, late_workers=supervisor.late_workers)

    def _lost_obstacles(self, t_s: float) -> list[ObstacleState]:
        """The lost vehicles as the solids the workers keep clear of (growing with drift)."""
        zero = np.zeros(3)
        return [ObstacleState(f"lost-vehicle-{k.sysid}", t_s, k.base_ned_m, zero, k.radius_m,
                              k.height_m)
                for k in self.members.keep_out(t_s, self.scenario.separation)]

    def _error_at(self, tau_s: float) -> float:
        """Worst distance [m] of a vehicle from its plan position at ``tau_s`` (its target)."""
        worst = 0.0
        for k, s in enumerate(self.sysids):
            if s in self.members.lost:
                continue
            target = self.plan.trajectories[k].sample(tau_s).pos_ned_m
            snap = self.link.telemetry.snapshot(s)
            worst = max(worst, float(np.linalg.norm(snap.pos_ned_m - target)))
        return worst

    def _finish_report(self, bridge: Bridge) -> None:
        samples = {Source.LOCAL: 0, Source.GLOBAL: 0}
        for guided in bridge.history:
            for k, v in guided.samples.items():
                samples[k] += v
        total = max(1, sum(samples.values()))
        self.report["setpoints_from_workers"] = round(samples[Source.LOCAL] / total, 4)
        self.report["trajectories_received"] = bridge.received
        self.report["fleet_guidance"] = bridge.stats()  # fallbacks to the plan
        if self.plan is not None and self.plan.verification is not None:
            v = self.plan.verification.summary()
            self.report["plan"] = {k: v[k] for k in ("min_separation_ratio",
                                                     "min_static_clearance_m",
                                                     "min_moving_clearance_m")}



PLANNERS = ("planned", "straight")


def make_mission(link: GroundLink, scenario: Scenario, sysids: list[int], operator: Operator,
                 planner: str | None = None, workers: int = DEFAULT_WORKERS,
                 rate_hz: float = DEFAULT_RATE_HZ) -> PlannedMission | WaypointMission:
    """The runner ``gcs fly`` uses: the planned mission through the workers when the scenario
    has formations (or ``planner == "planned"``), the straight-leg waypoint runner when it has
    none or ``planner == "straight"``."""
    if planner not in (None, *PLANNERS):
        raise UserError(f"--planner {planner!r}: one of {', '.join(PLANNERS)}")
    if not (isinstance(workers, int) and workers >= 1):
        raise UserError(f"--workers {workers!r}: must be an integer ≥ 1")
    chosen = planner or ("planned" if scenario.formations else "straight")
    if chosen == "straight":
        return WaypointMission(link, scenario, sysids, operator=operator,
                               members=operator.members)
    return PlannedMission(link, scenario, sysids, operator, workers, rate_hz,
                          members=operator.members)
