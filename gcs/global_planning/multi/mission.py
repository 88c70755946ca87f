"""Whole missions on one common clock: spawn → takeoff → formations / waypoints → landing.

Every phase appends *knots* (one per tick, all vehicles) to one (N, K, 3) array (see
:mod:`.timing`). Takeoff and a straight-down landing are vertical lines flown in parallel;
formation, waypoint and landing-approach phases are *legs* planned with equal-level prioritised
SIPP against each other's reservations and against the moving obstacles' scripted paths at the
leg's absolute time. A leg starts with one tick that moves every vehicle from its exact position
onto its snapped start cell and ends with one that moves it from its goal cell onto its exact
target; then the phase's hold. Formation slots (and landing spots) are assigned first, by the
scenario's rule (Hungarian on squared distances, or fixed).

The knots become trajectories with the first parametrisation the verifier passes, trying ROUNDED
(corners cut), SMOOTH, then EXACT (which keeps the planner's guarantee); all attempts are
reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from gcs.config.types import Phase, PhaseKind, Scenario
from gcs.errors import UserError
from gcs.global_planning.multi.assignment import AssignmentRule, assign
from gcs.global_planning.multi.cells import SQRT3, CellSeparation, MultiGrid, build_multi_grid
from gcs.global_planning.multi.prioritized import MultiPlan, plan_prioritized
from gcs.global_planning.multi.reservations import ObstacleLayer
from gcs.global_planning.multi.timing import (
    Parametrisation,
    line_knots,
    path_knots,
    snap,
    trajectories,
)
from gcs.global_planning.multi.verify import Verification, verify
from gcs.model.trajectory import Trajectory

DEFAULT_RESOLUTION_M = 0.5  # the cell rule's footprint grows as 1/res³; see docs/planning_multi.md
APPROACH_HEIGHT_M = 2.0  # landing legs end this high above their spots, then descend


class MissionStatus(Enum):
    VERIFIED = "verified"  # planned, and the verifier found no conflict or clearance violation
    UNVERIFIED = "unverified"  # planned, but the verifier reports violations (see verification)
    FAILED = "failed"  # a leg left vehicles without a path (see the leg's ``failed``)


@dataclass(frozen=True)
class LegReport:
    """One planned phase. Costs in ticks; ``failed`` lists vehicles with no path."""

    phase: int
    kind: str
    target: str | None
    t_start_s: float
    t_end_s: float
    failed: tuple[int, ...] = ()
    planning_time_s: float = 0.0
    sum_of_costs: int = 0
    lower_bound_sum: int = 0
    makespan: int = 0
    lower_bound_makespan: int = 0
    rounds: int = 0
    slot_of: tuple[int, ...] = ()

    def summary(self) -> dict:
        return {"phase": self.phase, "kind": self.kind, "target": self.target,
                "t_start_s": self.t_start_s, "t_end_s": self.t_end_s,
                "failed_vehicles": list(self.failed), "planning_time_s": self.planning_time_s,
                "sum_of_costs_ticks": self.sum_of_costs,
                "lower_bound_sum_ticks": self.lower_bound_sum,
                "makespan_ticks": self.makespan,
                "lower_bound_makespan_ticks": self.lower_bound_makespan,
                "rounds": self.rounds, "slot_of_vehicle": list(self.slot_of)}


@dataclass(frozen=True)
class MissionPlan:
    status: MissionStatus
    tick_s: float
    resolution_m: float
    knots_ned_m: np.ndarray  # (N, K, 3), knot j at t = j * tick_s
    legs: tuple[LegReport, ...]
    parametrisation: Parametrisation | None = None
    trajectories: tuple[Trajectory, ...] = ()
    verification: Verification | None = None
    attempts: tuple[tuple[Parametrisation, Verification], ...] = ()  # in the order tried
    notes: tuple[str, ...] = field(default_factory=tuple)


class _Builder:
    """Accumulates knots; ``cur`` is every vehicle's position at the last knot."""

    def __init__(self, spawn_ned_m: np.ndarray, tick_s: float) -> None:
        self.knots: list[np.ndarray] = [np.asarray(spawn_ned_m, float)[:, None, :]]
        self.tick_s = tick_s

    @property
    def cur(self) -> np.ndarray:
        return self.knots[-1][:, -1, :]

    @property
    def ticks(self) -> int:
        return sum(k.shape[1] for k in self.knots) - 1

    def append(self, knots: np.ndarray) -> None:
        """Append knots that start at ``cur`` (the first is dropped)."""
        if knots.shape[1] > 1:
            self.knots.append(knots[:, 1:, :])

    def hold(self, hold_s: float) -> None:
        n = math.ceil(hold_s / self.tick_s - 1e-9)
        if n > 0:
            self.knots.append(np.repeat(self.cur[:, None, :], n, axis=1))


def _assignment_rule(name: str, scenario: Scenario) -> AssignmentRule:
    try:
        return AssignmentRule(name)
    except ValueError:
        raise UserError(f"{scenario.path}: planning.assignment {name!r} is not one of "
                        f"{', '.join(r.value for r in AssignmentRule)}") from None


def _plan_leg(grid: MultiGrid, sep: CellSeparation, scenario: Scenario, b: _Builder,
              targets: np.ndarray, index: int, phase: Phase, hold_s: float,
              time_budget_s: float, slot_of: tuple[int, ...]) -> LegReport:
    tick_s = b.tick_s
    t_start = b.ticks * tick_s
    starts = snap(grid, sep, b.cur, f"phase {index} ({phase.kind.value}) start of vehicle")
    goals = snap(grid, sep, targets, f"phase {index} ({phase.kind.value}) target of vehicle")
    reach = max(max(abs(g[a] - s[a]) for a in range(3)) for s, g in zip(starts, goals,
                                                                         strict=True))
    hold_ticks = math.ceil(hold_s / tick_s) + 2
    horizon = 3 * reach + 100 + hold_ticks
    spec = scenario.separation
    obstacles = ObstacleLayer.build(grid, scenario.world.moving, spec.vehicle_radius_m,
                                    scenario.planning.margin_m, t_start + tick_s, tick_s,
                                    horizon)
    plan: MultiPlan = plan_prioritized(grid, sep, starts, goals, obstacles=obstacles,
                                       time_budget_s=time_budget_s, horizon=horizon)
    report = dict(phase=index, kind=phase.kind.value, target=phase.target,
                  failed=plan.failed, planning_time_s=plan.planning_time_s,
                  sum_of_costs=plan.sum_of_costs, lower_bound_sum=plan.lower_bound_sum,
                  makespan=plan.makespan, lower_bound_makespan=plan.lower_bound_makespan,
                  rounds=plan.rounds, slot_of=slot_of)
    if plan.failed:
        return LegReport(t_start_s=t_start, t_end_s=t_start, **report)
    centres = path_knots(grid, [p.cells for p in plan.paths if p is not None], plan.makespan)
    leg = np.concatenate([b.cur[:, None, :], centres, targets[:, None, :]], axis=1)
    b.append(leg)
    t_end = b.ticks * tick_s
    b.hold(hold_s)
    return LegReport(t_start_s=t_start, t_end_s=t_end, **report)


def plan_mission(scenario: Scenario, *, resolution_m: float = DEFAULT_RESOLUTION_M,
                 time_budget_s: float | None = None, sample_dt_s: float = 0.02) -> MissionPlan:
    """Plan and verify ``scenario``'s whole mission for every vehicle (NED, seconds from 0)."""
    spec = scenario.separation
    margin = scenario.planning.margin_m
    budget = scenario.planning.time_budget_s if time_budget_s is None else time_budget_s
    sep = CellSeparation(spec, resolution_m, margin)
    grid = build_multi_grid(scenario.world, spec, resolution_m, margin)
    # Even the stop-at-every-knot (EXACT) parametrisation peaks at 1.5× the mean speed of a
    # tick: size the tick so a cell diagonal then stays within vmax.
    tick_s = 1.5 * SQRT3 * resolution_m / scenario.planning.vmax_m_s
    b = _Builder(scenario.fleet.spawn_ned_m, tick_s)
    rule = _assignment_rule(scenario.planning.assignment, scenario)
    legs: list[LegReport] = []
    for index, phase in enumerate(scenario.mission.phases):
        t0 = b.ticks * tick_s
        if phase.kind is PhaseKind.TAKEOFF:
            assert phase.targets_ned_m is not None
            b.append(line_knots(b.cur, phase.targets_ned_m, resolution_m))
            legs.append(LegReport(index, phase.kind.value, None, t0, b.ticks * tick_s))
            b.hold(phase.hold_s)
        elif phase.kind in (PhaseKind.FORMATION, PhaseKind.WAYPOINTS):
            assert phase.target is not None
            if phase.kind is PhaseKind.FORMATION:
                slots = scenario.formation(phase.target).slots_ned_m
                a = assign(b.cur, slots, rule)
                targets, slot_of = a.targets(slots), tuple(a.slot_of.tolist())
            else:
                targets = scenario.waypoint_set(phase.target).positions_ned_m
                slot_of = tuple(range(len(targets)))
            leg = _plan_leg(grid, sep, scenario, b, np.asarray(targets, float), index, phase,
                            phase.hold_s, budget, slot_of)
            legs.append(leg)
            if leg.failed:
                return MissionPlan(MissionStatus.FAILED, tick_s, resolution_m,
                                   np.concatenate(b.knots, axis=1), tuple(legs))
        elif phase.kind is PhaseKind.HOLD:
            b.hold(phase.hold_s)
            legs.append(LegReport(index, phase.kind.value, None, t0, b.ticks * tick_s))
        elif phase.kind is PhaseKind.LAND:
            if phase.targets_ned_m is None:  # straight down from where the fleet is
                ground = b.cur.copy()
                ground[:, 2] = 0.0
                b.append(line_knots(b.cur, ground, resolution_m))
                legs.append(LegReport(index, phase.kind.value, None, t0, b.ticks * tick_s))
            else:
                spots = np.asarray(phase.targets_ned_m, float)
                above = spots.copy()
                above[:, 2] = -APPROACH_HEIGHT_M
                a = assign(b.cur, above, AssignmentRule.HUNGARIAN)
                leg = _plan_leg(grid, sep, scenario, b, a.targets(above), index, phase, 0.0,
                                budget, tuple(a.slot_of.tolist()))
                legs.append(leg)
                if leg.failed:
                    return MissionPlan(MissionStatus.FAILED, tick_s, resolution_m,
                                       np.concatenate(b.knots, axis=1), tuple(legs))
                b.append(line_knots(b.cur, a.targets(spots), resolution_m))
            b.hold(phase.hold_s)
    knots = np.concatenate(b.knots, axis=1)
    attempts: list[tuple[Parametrisation, Verification]] = []
    for mode in (Parametrisation.ROUNDED, Parametrisation.SMOOTH, Parametrisation.EXACT):
        chosen = trajectories(0.0, tick_s, knots, mode)
        v = verify(chosen, spec, scenario.world, sample_dt_s=sample_dt_s)
        attempts.append((mode, v))
        if v.ok:
            break
    notes = tuple(f"{m.value} parametrisation failed verification" for m, a in attempts
                  if not a.ok)
    status = MissionStatus.VERIFIED if v.ok else MissionStatus.UNVERIFIED
    return MissionPlan(status, tick_s, resolution_m, knots, tuple(legs), mode, tuple(chosen), v,
                       tuple(attempts), notes)
