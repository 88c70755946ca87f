"""Equal-level prioritised planning: every vehicle in one space-time table, none privileged.

The order is a rule, not a user choice: longest own shortest path first (ties by index).
Vehicles are planned one after another against the reservations of those before them; the
start cells of vehicles not planned yet are held for their first ``START_HOLD_TICKS`` ticks, so
an earlier vehicle cannot sweep past a waiting vehicle before it can leave. When a
vehicle finds no path, it is raised to the front of the order and the whole round is re-planned,
while the time budget lasts; the best round (fewest failures, then lowest sum of costs) is
returned, and failed vehicles are *reported* — they get no path, never a colliding one.

``planner="sipp"`` uses :func:`.sipp.sipp` with priority raising; ``planner="spacetime_astar"``
is the benchmark peer: plain space-time A*, fixed order, one round, no retries.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

from gcs.global_planning.multi.cells import CellSeparation, MultiGrid
from gcs.global_planning.multi.heuristic import UNREACHABLE, DistanceCache
from gcs.global_planning.multi.reservations import Cell, ObstacleLayer, ReservationTable
from gcs.global_planning.multi.sipp import GridPath, SearchStatus, sipp
from gcs.global_planning.multi.spacetime_astar import spacetime_astar

WEIGHT = 2.0  # heuristic weight of every search (1 = optimal per vehicle); see the docs


START_HOLD_TICKS = 10  # vehicles not planned yet hold their start this long (see the docs)


class MultiStatus(Enum):
    SOLVED = "solved"  # every vehicle has a conflict-free path
    PARTIAL = "partial"  # some vehicles failed (see ``failed``); the others are conflict-free


class MultiPlanner(Enum):
    SIPP = "sipp"
    SPACETIME_ASTAR = "spacetime_astar"


@dataclass(frozen=True)
class MultiPlan:
    """Paths on the common clock: ``paths[i]`` is vehicle i's :class:`GridPath` (None = failed).

    ``lower_bounds[i]`` is vehicle i's own shortest path in ticks ignoring the others;
    ``order`` the priority order of the returned round; ``rounds`` how many rounds were tried.
    """

    status: MultiStatus
    paths: tuple[GridPath | None, ...]
    failed: tuple[int, ...]
    order: tuple[int, ...]
    lower_bounds: tuple[int, ...]
    rounds: int
    planning_time_s: float  # wall clock
    expansions: int
    table: ReservationTable = field(repr=False)
    planning_cpu_s: float = 0.0  # this process's CPU time (robust to a shared machine)

    @property
    def sum_of_costs(self) -> int:
        """Sum over planned vehicles of arrival ticks (relative to each path's t0)."""
        return sum(p.arrival - p.t0 for p in self.paths if p is not None)

    @property
    def makespan(self) -> int:
        return max((p.arrival - p.t0 for p in self.paths if p is not None), default=0)

    @property
    def lower_bound_sum(self) -> int:
        return sum(lb for i, lb in enumerate(self.lower_bounds) if self.paths[i] is not None)

    @property
    def lower_bound_makespan(self) -> int:
        return max((lb for i, lb in enumerate(self.lower_bounds) if self.paths[i] is not None),
                   default=0)


def _search(planner: MultiPlanner, grid: MultiGrid, table: ReservationTable, start: Cell,
            goal: Cell, max_expansions: int, deadline: float, horizon: int,
            weight: float, heuristic: memoryview) -> GridPath:
    if planner is MultiPlanner.SIPP:
        return sipp(grid, table, start, goal, max_expansions=max_expansions, deadline=deadline,
                    horizon=horizon, weight=weight, heuristic=heuristic)
    return spacetime_astar(grid, table, start, goal, max_expansions=max_expansions,
                           deadline=deadline, horizon=horizon, weight=weight, heuristic=heuristic)


def plan_prioritized(grid: MultiGrid, sep: CellSeparation, starts: Sequence[Cell],
                     goals: Sequence[Cell], *, obstacles: ObstacleLayer | None = None,
                     planner: MultiPlanner = MultiPlanner.SIPP, time_budget_s: float = 30.0,
                     max_expansions: int = 100_000, horizon: int | None = None,
                     max_rounds: int = 50, weight: float = WEIGHT,
                     distances: DistanceCache | None = None) -> MultiPlan:
    """Plan every vehicle from ``starts[i]`` to ``goals[i]`` (cells) from tick 0.

    Priority raising and re-planning only for SIPP; the space-time A* peer plans one round in
    the fixed longest-first order. ``horizon`` (ticks) defaults to the obstacle horizon, else
    4 × the longest lower bound + 100.
    """
    n = len(starts)
    if len(goals) != n:
        raise ValueError(f"{n} starts but {len(goals)} goals")
    if len(set(goals)) != n:
        raise ValueError("two vehicles share a goal cell")
    t_begin = time.perf_counter()
    cpu_begin = time.process_time()
    deadline = t_begin + time_budget_s
    distances = distances or DistanceCache(grid)
    fields = [distances.field(grid.flat(g)) if grid.free(g) else None for g in goals]
    lbs = []  # own static shortest path (moving obstacles and other vehicles ignored)
    for s, f in zip(starts, fields, strict=True):
        d = f[grid.flat(s)] if f is not None and grid.free(s) else UNREACHABLE
        lbs.append(int(d) if d < UNREACHABLE else -1)
    if horizon is None:
        horizon = (obstacles.horizon_ticks if obstacles and obstacles.horizon_ticks
                   else 4 * max([*lbs, 0]) + 100)
    order = sorted(range(n), key=lambda i: (-lbs[i], i))
    best: tuple[tuple[int, int], list[GridPath | None], ReservationTable, list[int]] | None = None
    rounds = expansions = 0
    seen_orders: set[tuple[int, ...]] = set()
    while True:
        rounds += 1
        seen_orders.add(tuple(order))
        table = ReservationTable(grid, sep, obstacles)
        for i in order:
            table.reserve_start(i, starts[i], START_HOLD_TICKS)
        paths: list[GridPath | None] = [None] * n
        failed: list[int] = []
        for i in order:
            if lbs[i] < 0:  # no path even alone: nothing to retry
                failed.append(i)
                continue
            table.release_start(i)
            res = _search(planner, grid, table, starts[i], goals[i], max_expansions, deadline,
                          horizon, weight, fields[i])
            expansions += res.expansions
            if res.found:
                table.add_path(i, res.cells, res.t0)
                paths[i] = res
            else:
                failed.append(i)
                table.reserve_start(i, starts[i], START_HOLD_TICKS)  # it stays where it is
                if res.status is SearchStatus.BUDGET and time.perf_counter() > deadline:
                    failed.extend(j for j in order if paths[j] is None and j not in failed)
                    break
        soc = sum(p.arrival for p in paths if p is not None)
        score = (len(failed), soc)
        if best is None or score < best[0]:
            best = (score, paths, table, list(order))
        if not failed or planner is MultiPlanner.SPACETIME_ASTAR:
            break
        if time.perf_counter() > deadline or rounds >= max_rounds:
            break
        retry = [i for i in failed if lbs[i] >= 0]
        if not retry:
            break
        new_order = retry + [i for i in order if i not in retry]
        if tuple(new_order) in seen_orders:
            break
        order = new_order
    assert best is not None
    _, paths, table, order = best
    failed_ids = tuple(sorted(i for i in range(n) if paths[i] is None))
    return MultiPlan(
        status=MultiStatus.SOLVED if not failed_ids else MultiStatus.PARTIAL,
        paths=tuple(paths), failed=failed_ids, order=tuple(order), lower_bounds=tuple(lbs),
        rounds=rounds, planning_time_s=time.perf_counter() - t_begin, expansions=expansions,
        table=table, planning_cpu_s=time.process_time() - cpu_begin)
