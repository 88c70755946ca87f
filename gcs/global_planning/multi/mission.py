"""Whole missions on one common clock: spawn → takeoff → formations / waypoints → landing.

Every phase appends *knots* (one per tick, all vehicles) to one (N, K, 3) array (see
:mod:`.timing`). Takeoff and a straight-down landing are vertical lines flown in parallel;
formation, waypoint and landing-approach phases are *legs* planned with equal-level prioritised
SIPP against each other's reservations and against the moving obstacles' scripted paths at the
leg's absolute time. A leg starts with ticks that move every vehicle from its exact position
onto its snapped start cell and ends with ticks that move it from its goal cell onto its exact
target (straight "settle" moves, split into steps no longer than a grid corner step); then the
phase's hold. Formation slots (and landing spots) are assigned first, by the
scenario's rule (Hungarian on squared distances, or fixed).

The knots become trajectories with the first parametrisation the verifier passes —
separation, clearance *and* the scenario's vmax / amax — trying ROUNDED (corners cut), then
SMOOTH; when neither passes, the whole mission is planned again on a longer tick (moving
obstacles keep their own clock, so the time scale is changed before reservation, never after),
at most up to :func:`.timing.tick_for`, where EXACT too is tried and keeps the planner's
guarantee and the limits by construction (see :func:`plan_mission`). All attempts are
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
from gcs.global_planning.multi.cells import CellSeparation, MultiGrid, build_multi_grid
from gcs.global_planning.multi.heuristic import DistanceCache
from gcs.global_planning.multi.prioritized import MultiPlan, plan_prioritized
from gcs.global_planning.multi.reservations import ObstacleLayer
from gcs.global_planning.multi.timing import (
    ROUNDING_PASSES,
    Parametrisation,
    line_knots,
    path_knots,
    snap,
    step_bound_m,
    tick_for,
    trajectories,
)
from gcs.global_planning.multi.verify import MotionLimits, Verification, motion_limits, verify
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
              time_budget_s: float, slot_of: tuple[int, ...],
              distances: DistanceCache) -> LegReport:
    tick_s = b.tick_s
    t_start = b.ticks * tick_s
    starts = snap(grid, sep, b.cur, f"phase {index} ({phase.kind.value}) start of vehicle")
    goals = snap(grid, sep, targets, f"phase {index} ({phase.kind.value}) target of vehicle")
    reach = max(max(abs(g[a] - s[a]) for a in range(3)) for s, g in zip(starts, goals,
                                                                         strict=True))
    step = step_bound_m(grid.resolution_m)
    settle_in = line_knots(b.cur, grid.centres(np.asarray(starts, np.int64)), step)
    t_path = t_start + (settle_in.shape[1] - 1) * tick_s  # the planned paths' tick 0
    hold_ticks = math.ceil(hold_s / tick_s) + 2
    horizon = 3 * reach + 100 + hold_ticks
    spec = scenario.separation
    obstacles = ObstacleLayer.build(grid, scenario.world.moving,
                                    spec.clearance_m(scenario.planning.margin_m), t_path, tick_s,
                                    horizon)
    plan: MultiPlan = plan_prioritized(grid, sep, starts, goals, obstacles=obstacles,
                                       time_budget_s=time_budget_s, horizon=horizon,
                                       distances=distances)
    report = dict(phase=index, kind=phase.kind.value, target=phase.target,
                  failed=plan.failed, planning_time_s=plan.planning_time_s,
                  sum_of_costs=plan.sum_of_costs, lower_bound_sum=plan.lower_bound_sum,
                  makespan=plan.makespan, lower_bound_makespan=plan.lower_bound_makespan,
                  rounds=plan.rounds, slot_of=slot_of)
    if plan.failed:
        return LegReport(t_start_s=t_start, t_end_s=t_start, **report)
    centres = path_knots(grid, [p.cells for p in plan.paths if p is not None], plan.makespan)
    settle_out = line_knots(centres[:, -1], targets, step)
    leg = np.concatenate([settle_in, centres[:, 1:], settle_out[:, 1:]], axis=1)
    b.append(leg)
    t_end = b.ticks * tick_s
    b.hold(hold_s)
    return LegReport(t_start_s=t_start, t_end_s=t_end, **report)


@dataclass(frozen=True)
class _Knots:
    """The phases' knots on one tick; ``failed`` when a leg left vehicles without a path."""

    knots_ned_m: np.ndarray
    legs: tuple[LegReport, ...]
    failed: bool


def _mission_knots(scenario: Scenario, grid: MultiGrid, sep: CellSeparation, tick_s: float,
                   budget_s: float, distances: DistanceCache) -> _Knots:
    """Every phase of ``scenario`` planned on a common clock of ``tick_s`` (see module doc);
    ``distances`` (the goals' heuristic fields, tick-independent) is shared between ticks."""
    step = step_bound_m(grid.resolution_m)
    b = _Builder(scenario.fleet.spawn_ned_m, tick_s)
    b.hold((ROUNDING_PASSES + 1) * tick_s)  # rest first: ROUNDED accelerates over these ticks
    rule = _assignment_rule(scenario.planning.assignment, scenario)
    legs: list[LegReport] = []
    for index, phase in enumerate(scenario.mission.phases):
        t0 = b.ticks * tick_s
        if phase.kind is PhaseKind.TAKEOFF:
            assert phase.targets_ned_m is not None
            b.append(line_knots(b.cur, phase.targets_ned_m, step))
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
                            phase.hold_s, budget_s, slot_of, distances)
            legs.append(leg)
            if leg.failed:
                return _Knots(np.concatenate(b.knots, axis=1), tuple(legs), True)
        elif phase.kind is PhaseKind.HOLD:
            b.hold(phase.hold_s)
            legs.append(LegReport(index, phase.kind.value, None, t0, b.ticks * tick_s))
        elif phase.kind is PhaseKind.LAND:
            if phase.targets_ned_m is None:  # straight down from where the fleet is
                ground = b.cur.copy()
                ground[:, 2] = 0.0
                b.append(line_knots(b.cur, ground, step))
                legs.append(LegReport(index, phase.kind.value, None, t0, b.ticks * tick_s))
            else:
                spots = np.asarray(phase.targets_ned_m, float)
                above = spots.copy()
                above[:, 2] = -APPROACH_HEIGHT_M
                a = assign(b.cur, above, AssignmentRule.HUNGARIAN)
                leg = _plan_leg(grid, sep, scenario, b, a.targets(above), index, phase, 0.0,
                                budget_s, tuple(a.slot_of.tolist()), distances)
                legs.append(leg)
                if leg.failed:
                    return _Knots(np.concatenate(b.knots, axis=1), tuple(legs), True)
                b.append(line_knots(b.cur, a.targets(spots), step))
            b.hold(phase.hold_s)
    # Rest at the end, so that ROUNDED brakes over these ticks instead of at the last knot.
    b.hold((ROUNDING_PASSES + 1) * tick_s)
    return _Knots(np.concatenate(b.knots, axis=1), tuple(legs), False)


def fast_tick_s(resolution_m: float, vmax_m_s: float) -> float:
    """The first tick tried: 1.5·√3·resolution / vmax (a corner step at vmax / 1.5)."""
    return 1.5 * step_bound_m(resolution_m) / vmax_m_s


TICK_MARGIN = 1.02  # the second tick is this much longer than the limits ask for


def plan_mission(scenario: Scenario, *, resolution_m: float = DEFAULT_RESOLUTION_M,
                 time_budget_s: float | None = None, sample_dt_s: float = 0.02) -> MissionPlan:
    """Plan and verify ``scenario``'s whole mission for every vehicle (NED, seconds from 0).

    Ticks tried in turn (each a full re-plan, since moving obstacles keep their own clock):
    :func:`fast_tick_s`; then, if neither ROUNDED nor SMOOTH kept vmax / amax there, the tick
    at which ROUNDED's measured maxima would (speed scales as 1/tick, acceleration as 1/tick²,
    times :data:`TICK_MARGIN`); last :func:`.timing.tick_for`, where EXACT keeps both by
    construction. The first tick with a verified parametrisation is kept."""
    spec = scenario.separation
    vmax, amax = scenario.planning.vmax_m_s, scenario.planning.amax_m_s2
    margin = scenario.planning.margin_m
    budget = scenario.planning.time_budget_s if time_budget_s is None else time_budget_s
    sep = CellSeparation(spec, resolution_m, margin)
    grid = build_multi_grid(scenario.world, spec, resolution_m, margin)
    distances = DistanceCache(grid)
    safe_tick = tick_for(resolution_m, vmax, amax)
    tick_s = min(fast_tick_s(resolution_m, vmax), safe_tick)
    notes: list[str] = []
    rung = 0
    while True:
        plan = _mission_knots(scenario, grid, sep, tick_s, budget, distances)
        if plan.failed:
            return MissionPlan(MissionStatus.FAILED, tick_s, resolution_m, plan.knots_ned_m,
                               plan.legs, notes=tuple(notes))
        final = tick_s >= safe_tick
        modes = [Parametrisation.ROUNDED, Parametrisation.SMOOTH]
        if final:
            modes.append(Parametrisation.EXACT)
        attempts: list[tuple[Parametrisation, Verification]] = []
        rounded: MotionLimits | None = None
        for mode in modes:
            chosen = trajectories(0.0, tick_s, plan.knots_ned_m, mode)
            lim = motion_limits(chosen, vmax, amax)
            rounded = rounded or lim
            if lim.violations and not final:  # a longer tick follows: skip the sampling
                notes.append(f"tick {tick_s:.3f} s: {mode.value} exceeds vmax / amax "
                             f"(max {max(lim.max_speed_m_s):.2f} m/s, "
                             f"{max(lim.max_acc_m_s2):.2f} m/s²)")
                continue
            v = verify(chosen, spec, scenario.world, sample_dt_s=sample_dt_s,
                       vmax_m_s=vmax, amax_m_s2=amax)
            attempts.append((mode, v))
            if v.ok:
                break
            notes.append(f"tick {tick_s:.3f} s: {mode.value} parametrisation failed verification")
        if final or (attempts and attempts[-1][1].ok):
            break
        assert rounded is not None
        need = tick_s * TICK_MARGIN * max(math.sqrt(max(rounded.max_acc_m_s2) / amax),
                                          max(rounded.max_speed_m_s) / vmax)
        # A second, predicted tick only after the first and only when ROUNDED exceeded the
        # limits there (a longer tick does not mend a separation failure): else the safe one.
        tick_s = need if rung == 0 and rounded.violations and need < safe_tick else safe_tick
        rung += 1
    v = attempts[-1][1]
    status = MissionStatus.VERIFIED if v.ok else MissionStatus.UNVERIFIED
    return MissionPlan(status, tick_s, resolution_m, plan.knots_ned_m, plan.legs, mode,
                       tuple(chosen), v, tuple(attempts), tuple(notes))
