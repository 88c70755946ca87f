"""The waypoint mission runner: a scenario's phases flown without planners.

takeoff (arm and the autopilot's takeoff, concurrently; then the setpoint stream holds the
climb points and every vehicle switches to offboard) → formation / waypoints (straight legs in
step from :class:`~gcs.runtime.legs.StraightLinePlanner`, checked for separation and static
clearance before they are flown; vehicle k → slot k) → hold → land (the operator's planned
landing: the scenario's spots or straight below, never onto another vehicle; then disarm).

The references go through the link's stream (``Vehicle.set_reference``); a planner plugs in by
passing another :class:`~gcs.runtime.legs.LegPlanner`. Times: references and ``hold_s`` are on
the shared clock (simulated seconds); waits are wall seconds (``clock.wall_seconds``).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gcs.config.types import Phase, PhaseKind, Scenario
from gcs.errors import UserError
from gcs.model.trajectory import Trajectory
from gcs.runtime.legs import LegPlanner, StraightLinePlanner, check_leg
from gcs.runtime.members import FleetMembers
from gcs.runtime.operator import Operator
from gcs.runtime.takeoff import take_off

if TYPE_CHECKING:
    from gcs.link.link import GroundLink

log = logging.getLogger(__name__)

ARRIVE_TOL_M = 0.3
SLACK_WALL_S = 15.0  # extra wall time allowed on top of a phase's nominal duration
# Straight legs are flown at this fraction of the scenario's vmax/amax: the vehicles lag a
# moving reference by a speed-dependent amount (sim_vehicle: ~0.25 s at 2 m/s), and unequal
# lags distort the in-step geometry (hello4 at full speed: nominal min ratio 1.12, flown 0.85).
LEG_SPEED_FRACTION = 1.0


class MissionError(UserError):
    """A phase that cannot be flown (names the scenario file and the phase)."""


@dataclass
class PhaseResult:
    kind: str
    name: str | None
    wall_s: float
    max_error_m: float = float("nan")  # worst distance to target on arrival


@dataclass
class MissionResult:
    phases: list[PhaseResult] = field(default_factory=list)
    landed: bool = False


class WaypointMission:
    """Flies ``scenario``'s mission with the vehicles ``sysids`` (sysids[k] = vehicle k)."""

    def __init__(self, link: GroundLink, scenario: Scenario, sysids: list[int],
                 planner: LegPlanner | None = None, operator: Operator | None = None,
                 members: FleetMembers | None = None) -> None:
        self.link = link
        self.scenario = scenario
        self.sysids = list(sysids)
        p = scenario.planning
        self.planner = planner or StraightLinePlanner(LEG_SPEED_FRACTION * p.vmax_m_s,
                                                      LEG_SPEED_FRACTION * p.amax_m_s2)
        self.members = members or FleetMembers(link, sysids)
        self.operator = operator or Operator(link, sysids, scenario.separation,
                                             members=self.members)
        self.goals: dict[int, np.ndarray] = {}  # the latest targets (fleet NED)
        self.result = MissionResult()
        self.on_phase: Callable[[PhaseResult], None] | None = None  # after each phase

    def _where(self, k: int, phase: Phase) -> str:
        return f"{self.scenario.path}: mission.phases[{k}] ({phase.kind.value})"

    def _wall(self, sim_s: float) -> float:
        return self.link.clock.wall_seconds(sim_s) + SLACK_WALL_S

    async def run(self) -> MissionResult:
        self.check()
        for k, phase in enumerate(self.scenario.mission.phases):
            start = time.monotonic()
            log.info("phase %d: %s %s", k, phase.kind.value, phase.target or "")
            error = await self._run_phase(k, phase)
            self.result.phases.append(
                PhaseResult(phase.kind.value, phase.target, time.monotonic() - start, error))
            if self.on_phase is not None:
                self.on_phase(self.result.phases[-1])
        return self.result

    # ------------------------------------------------------------ checks before flying
    def targets(self, phase: Phase) -> dict[int, np.ndarray] | None:
        """Per-sysid targets of a formation/waypoints phase (None for other kinds)."""
        sc = self.scenario
        if phase.kind is PhaseKind.FORMATION:
            pts = sc.formation(phase.target).slots_ned_m
        elif phase.kind is PhaseKind.WAYPOINTS:
            pts = sc.waypoint_set(phase.target).positions_ned_m
        else:
            return None
        if len(pts) < len(self.sysids):
            raise MissionError(f"{sc.path}: {phase.target!r} has {len(pts)} points for "
                               f"{len(self.sysids)} vehicles")
        return {s: np.array(pts[k], float) for k, s in enumerate(self.sysids)}

    def check(self) -> None:
        """Every straight leg of the mission keeps separation and clearance, or MissionError."""
        goals: dict[int, np.ndarray] | None = None
        for k, phase in enumerate(self.scenario.mission.phases):
            if phase.kind is PhaseKind.TAKEOFF:
                goals = self._takeoff_targets(phase)
                continue
            nxt = self.targets(phase)
            if nxt is None:
                continue
            if goals is None:
                raise MissionError(f"{self._where(k, phase)}: no takeoff before it")
            leg = check_leg(goals, nxt, self.scenario.separation, self.scenario.world)
            problem = leg.problem(self.scenario.separation)
            if problem:
                raise MissionError(f"{self._where(k, phase)} {phase.target!r}: the straight "
                                   f"leg from the previous phase is unsafe: {problem}; "
                                   "this scenario needs the planners")
            goals = nxt

    def _takeoff_targets(self, phase: Phase) -> dict[int, np.ndarray]:
        return {s: np.array(phase.targets_ned_m[k], float) for k, s in enumerate(self.sysids)}

    # ------------------------------------------------------------ phases
    async def _run_phase(self, k: int, phase: Phase) -> float:
        kind = phase.kind
        if kind is PhaseKind.TAKEOFF:
            return await self._takeoff(phase)
        if kind in (PhaseKind.FORMATION, PhaseKind.WAYPOINTS):
            return await self._fly_to(self.targets(phase), phase.hold_s)
        if kind is PhaseKind.HOLD:
            await self._sleep_sim(phase.hold_s)
            return float("nan")
        await self._land(phase)
        return float("nan")

    async def _sleep_sim(self, sim_s: float) -> None:
        if sim_s > 0:
            await asyncio.sleep(self.link.clock.wall_seconds(sim_s))

    async def _takeoff(self, phase: Phase) -> float:
        targets = self._takeoff_targets(phase)
        error = await take_off(self.link, self.members, phase.height_m, targets, self.planner)
        self.goals = dict(targets)
        await self._sleep_sim(phase.hold_s)
        return error

    async def _fly_to(self, targets: dict[int, np.ndarray], hold_s: float) -> float:
        return await self._fly_from(dict(self.goals), targets, hold_s)

    async def _fly_from(self, starts: dict[int, np.ndarray], targets: dict[int, np.ndarray],
                        hold_s: float) -> float:
        clock = self.link.clock
        active = [s for s in self.members.active if s in starts]
        refs = self.planner.plan(clock.now_s(), {s: starts[s] for s in active},
                                 {s: targets[s] for s in active})
        for s, ref in refs.items():
            self.link.vehicle(s).set_reference(ref)
        self.goals = dict(targets)
        duration = max((self._leg_end(r) for r in refs.values()), default=clock.now_s())
        arrived = await self.members.wait_for(
            lambda s: np.linalg.norm(s.pos_ned_m - targets[s.sysid]) < ARRIVE_TOL_M,
            self._wall(max(duration - clock.now_s(), 0.0)), "arrived")
        arrived.raise_first()
        error = max((float(np.linalg.norm(self.link.telemetry.snapshot(s).pos_ned_m - targets[s]))
                     for s in self.members.active), default=float("nan"))
        await self._sleep_sim(hold_s)
        return error

    @staticmethod
    def _leg_end(ref: Trajectory) -> float:
        """End of the moving part (before the holding tail)."""
        return float(ref.t_s[-2]) if len(ref.t_s) > 1 else ref.t_end_s

    async def _land(self, phase: Phase) -> None:
        if phase.targets_ned_m is not None:
            self.operator.landing_ne_m = {
                s: np.array(phase.targets_ned_m[k][:2], float) for k, s in enumerate(self.sysids)}
        (await self.operator.land_all(timeout_s=self._wall(30.0))).raise_first()
        self.result.landed = True
