"""Safe-interval path planning (SIPP, Phillips & Likhachev 2011) on the common-clock grid.

A search state is a cell and one of its safe intervals (from the reservation table); its g is
the earliest arrival tick. A successor is a 26-neighbour's safe interval reached by waiting in
the current interval (implicitly) and then moving; the earliest departure whose move passes the
table's exact move check is taken. With unit-tick moves this finds the earliest possible arrival
at the goal among all plans that respect the reservations, like space-time A* over (cell, tick)
states, but with far fewer states (no explicit wait states).

Cost is lexicographic: first the arrival tick (the Chebyshev distance in cells is an admissible,
consistent heuristic), then the path length in cells (Euclidean heuristic) to break the many ties
of the tick cost towards straight paths. The goal must be reached in a safe interval that lasts
for ever, because the vehicle then waits there.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

from gcs.global_planning.multi.cells import MOVES, MultiGrid
from gcs.global_planning.multi.heuristic import UNREACHABLE
from gcs.global_planning.multi.reservations import (
    INF,
    MOVE_BLOCKED,
    MOVE_BLOCKED_FOREVER,
    MOVE_OK,
    TICK_BITS,
    Cell,
    ReservationTable,
    check_move,
)

_IV_BITS = 12  # state key = (flat << _IV_BITS) | interval index
MOVE_T = [tuple(int(v) for v in m) for m in MOVES]
MOVE_LEN = [math.sqrt(sum(v * v for v in m)) for m in MOVE_T]


class SearchStatus(Enum):
    FOUND = "found"
    NO_PATH = "no_path"  # every reachable state was expanded (or the horizon was passed)
    BUDGET = "budget"  # expansion or time budget spent
    START_BLOCKED = "start_blocked"  # the start cell is not free (static or reserved) at t0
    GOAL_BLOCKED = "goal_blocked"  # the goal cell is not free of static obstacles


@dataclass(frozen=True)
class GridPath:
    """Result of one search: ``cells[k]`` is the vehicle's cell at tick ``t0 + k`` (waits
    repeat a cell); empty unless ``status`` is FOUND. ``arrival`` = t0 + len(cells) - 1."""

    status: SearchStatus
    t0: int
    cells: list[Cell] = field(default_factory=list)
    expansions: int = 0

    @property
    def found(self) -> bool:
        return self.status is SearchStatus.FOUND

    @property
    def arrival(self) -> int:
        return self.t0 + len(self.cells) - 1


def start_heuristic(heuristic: Sequence[int] | None, s_flat: int, start: Cell,
                    goal: Cell) -> int:
    """Heuristic of the start: the distance field's value, else the Chebyshev distance."""
    if heuristic is not None:
        return int(heuristic[s_flat])
    return max(abs(goal[a] - start[a]) for a in range(3))


def check_ends(grid: MultiGrid, start: Cell, goal: Cell) -> SearchStatus | None:
    if not grid.free(start):
        return SearchStatus.START_BLOCKED
    if not grid.free(goal):
        return SearchStatus.GOAL_BLOCKED
    return None


def sipp(grid: MultiGrid, table: ReservationTable, start: Cell, goal: Cell, t0: int = 0, *,
         max_expansions: int = 200_000, deadline: float | None = None,
         horizon: int = 100_000, weight: float = 1.0,
         heuristic: Sequence[int] | None = None) -> GridPath:
    """Earliest-arrival path from ``start`` (at tick ``t0``) to ``goal``, then held for ever.

    ``deadline`` is a ``time.perf_counter()`` value; ``horizon`` the last tick a move may end.
    """
    bad = check_ends(grid, start, goal)
    if bad is not None:
        return GridPath(bad, t0)
    _, ny, nz = grid.shape
    offs = [(m[0] * ny + m[1]) * nz + m[2] for m in MOVE_T]
    allowed = grid.allowed
    kargs = table.kernel_args()
    blocks = table.obstacles.move_block
    obs_horizon = table.obstacles.horizon_ticks
    gx, gy, gz = goal
    s_flat = grid.flat(start)
    iv0 = table.interval_at(s_flat, t0)
    if iv0 < 0:
        return GridPath(SearchStatus.START_BLOCKED, t0)
    quiet_after = table.last_tick + 1  # beyond it, a refused move is refused for ever
    s_key = (s_flat << _IV_BITS) | iv0
    h1 = start_heuristic(heuristic, s_flat, start, goal)
    if h1 >= UNREACHABLE:
        return GridPath(SearchStatus.NO_PATH, t0)
    heap = [(t0 + weight * h1, h1, 0.0, t0, s_key, start, 0.0)]
    best = {s_key: t0}
    parent: dict[int, tuple[int, int, Cell]] = {s_key: (-1, t0, start)}
    closed: set[int] = set()
    expansions = 0
    while heap:
        _, _, _, t, key, cell, g2 = heapq.heappop(heap)
        if key in closed:
            continue
        closed.add(key)
        expansions += 1
        flat, iv = key >> _IV_BITS, key & ((1 << _IV_BITS) - 1)
        iv_end = table.safe_intervals(flat)[iv][1]
        if cell == goal and iv_end >= INF:
            return GridPath(SearchStatus.FOUND, t0, _unwind(parent, key), expansions)
        if expansions >= max_expansions or (
                deadline is not None and expansions % 256 == 0 and time.perf_counter() > deadline):
            return GridPath(SearchStatus.BUDGET, t0, expansions=expansions)
        x, y, z = cell
        for mi in range(1, 27):
            if not allowed[mi][flat]:
                continue
            mx, my, mz = MOVE_T[mi]
            n_flat = flat + offs[mi]
            n_cell = (x + mx, y + my, z + mz)
            for j, (a, b) in enumerate(table.safe_intervals(n_flat)):
                if b < t + 1:
                    continue
                if a - 1 > iv_end or a > horizon:
                    break
                n_key = (n_flat << _IV_BITS) | j
                if n_key in closed:
                    continue
                td = max(t, a - 1)
                if td + 1 >= best.get(n_key, INF):  # reached as early already
                    continue
                t_max = min(iv_end, b - 1, horizon - 1)
                while td <= t_max:
                    if blocks and td < obs_horizon and (
                            ((flat << TICK_BITS) | td) in blocks
                            or ((n_flat << TICK_BITS) | td) in blocks):
                        verdict = MOVE_BLOCKED
                    else:
                        verdict = check_move(x, y, z, mx, my, mz, td, *kargs)
                    if verdict == MOVE_OK:
                        break
                    td = t_max + 1 if verdict == MOVE_BLOCKED_FOREVER or td > quiet_after \
                        else td + 1
                if td > t_max:
                    continue
                ta = td + 1
                if ta >= best.get(n_key, INF):
                    continue
                best[n_key] = ta
                parent[n_key] = (key, td, n_cell)
                h1 = heuristic[n_flat] if heuristic is not None else max(
                    abs(gx - n_cell[0]), abs(gy - n_cell[1]), abs(gz - n_cell[2]))
                h2 = math.sqrt((gx - n_cell[0]) ** 2 + (gy - n_cell[1]) ** 2
                               + (gz - n_cell[2]) ** 2)
                n_g2 = g2 + MOVE_LEN[mi]
                heapq.heappush(heap, (ta + weight * h1, h1, n_g2 + h2, ta, n_key, n_cell, n_g2))
    return GridPath(SearchStatus.NO_PATH, t0, expansions=expansions)


def _unwind(parent: dict[int, tuple[int, int, Cell]], key: int) -> list[Cell]:
    """Cells at every tick from t0 to the arrival, waits expanded."""
    chain = []
    while key != -1:
        prev, t_dep, cell = parent[key]
        chain.append((prev, t_dep, cell))
        key = prev
    chain.reverse()
    # chain[0] = (-1, t0, start); chain[i] = (.., departure tick from chain[i-1], cell)
    cells: list[Cell] = [chain[0][2]]
    for i in range(1, len(chain)):
        _, t_dep, cell = chain[i]
        t_now = chain[0][1] + len(cells) - 1
        cells.extend([cells[-1]] * (t_dep - t_now))
        cells.append(cell)
    return cells
