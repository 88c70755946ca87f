"""Plain space-time A* over (cell, tick) states with an explicit wait action — the peer of SIPP.

Same grid, same reservation table, same conflict rule and same lexicographic cost as
:func:`~gcs.global_planning.multi.sipp.sipp`, so both return paths of the same arrival tick; this
one simply enumerates every tick a vehicle could be in a cell, which is what SIPP avoids.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence

from gcs.global_planning.multi.cells import MultiGrid
from gcs.global_planning.multi.heuristic import UNREACHABLE
from gcs.global_planning.multi.reservations import INF, Cell, ReservationTable
from gcs.global_planning.multi.sipp import (
    MOVE_LEN,
    MOVE_T,
    GridPath,
    SearchStatus,
    check_ends,
    start_heuristic,
)

_T_BITS = 22


def spacetime_astar(grid: MultiGrid, table: ReservationTable, start: Cell, goal: Cell,
                    t0: int = 0, *, max_expansions: int = 200_000, deadline: float | None = None,
                    horizon: int = 4_000, weight: float = 1.0,
                    heuristic: Sequence[int] | None = None) -> GridPath:
    """Earliest-arrival path from ``start`` at ``t0`` to ``goal`` (held for ever), or a failure.

    ``horizon`` (ticks, < 2**22) bounds the search in time.
    """
    bad = check_ends(grid, start, goal)
    if bad is not None:
        return GridPath(bad, t0)
    _, ny, nz = grid.shape
    offs = [(m[0] * ny + m[1]) * nz + m[2] for m in MOVE_T]
    allowed = grid.allowed
    gx, gy, gz = goal
    s_flat = grid.flat(start)
    if table.interval_at(s_flat, t0) < 0:
        return GridPath(SearchStatus.START_BLOCKED, t0)
    s_key = (s_flat << _T_BITS) | t0
    h1 = start_heuristic(heuristic, s_flat, start, goal)
    if h1 >= UNREACHABLE:
        return GridPath(SearchStatus.NO_PATH, t0)
    heap = [(t0 + weight * h1, h1, 0.0, t0, s_flat, start, 0.0)]
    parent: dict[int, int] = {s_key: -1}
    best_g2: dict[int, float] = {s_key: 0.0}
    closed: set[int] = set()
    expansions = 0
    while heap:
        _, _, _, t, flat, cell, g2 = heapq.heappop(heap)
        key = (flat << _T_BITS) | t
        if key in closed:
            continue
        closed.add(key)
        expansions += 1
        ivs = table.safe_intervals(flat)
        iv = table.interval_at(flat, t)
        if cell == goal and ivs[iv][1] >= INF:
            return GridPath(SearchStatus.FOUND, t0, _unwind(parent, key, grid), expansions)
        if expansions >= max_expansions or (
                deadline is not None and expansions % 256 == 0 and time.perf_counter() > deadline):
            return GridPath(SearchStatus.BUDGET, t0, expansions=expansions)
        if t + 1 > horizon:
            continue
        x, y, z = cell
        for mi in range(27):
            if not allowed[mi][flat]:
                continue
            mx, my, mz = MOVE_T[mi]
            n_flat = flat + offs[mi]
            n_key = (n_flat << _T_BITS) | (t + 1)
            n_g2 = g2 + MOVE_LEN[mi]
            if n_key in closed or n_g2 >= best_g2.get(n_key, math.inf):
                continue
            if mi == 0:
                if ivs[iv][1] < t + 1:  # waiting through the tick leaves the safe interval
                    continue
            else:
                if table.interval_at(n_flat, t + 1) < 0 or \
                        table.move_check(x, y, z, mi, t, flat, n_flat):
                    continue
            parent[n_key] = key
            best_g2[n_key] = n_g2
            n_cell = (x + mx, y + my, z + mz)
            h1 = heuristic[n_flat] if heuristic is not None else max(
                abs(gx - n_cell[0]), abs(gy - n_cell[1]), abs(gz - n_cell[2]))
            h2 = math.sqrt((gx - n_cell[0]) ** 2 + (gy - n_cell[1]) ** 2 + (gz - n_cell[2]) ** 2)
            heapq.heappush(heap, (t + 1 + weight * h1, h1, n_g2 + h2, t + 1, n_flat, n_cell, n_g2))
    return GridPath(SearchStatus.NO_PATH, t0, expansions=expansions)


def _unwind(parent: dict[int, int], key: int, grid: MultiGrid) -> list[Cell]:
    _, ny, nz = grid.shape
    cells = []
    while key != -1:
        flat = key >> _T_BITS
        cells.append((flat // (ny * nz), (flat // nz) % ny, flat % nz))
        key = parent[key]
    cells.reverse()
    return cells
