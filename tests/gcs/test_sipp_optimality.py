"""SIPP is optimal: on small random instances with reservations it arrives exactly when plain
space-time A* (explicit waits, every (cell, tick) state) does, and its path obeys the table
(budget: ~5 s)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.global_planning.multi.cells import MOVE_OF
from gcs.global_planning.multi.heuristic import DistanceCache
from gcs.global_planning.multi.reservations import ReservationTable
from gcs.global_planning.multi.sipp import SearchStatus, sipp
from gcs.global_planning.multi.spacetime_astar import spacetime_astar
from tests.gcs.multi_helpers import open_grid, sep

HORIZON = 40


def _random_walk(rng, grid, start, steps):
    path = [start]
    moves = [m for m in MOVE_OF if m != (0, 0, 0)] + [(0, 0, 0)] * 4
    for _ in range(steps):
        x, y, z = path[-1]
        for _ in range(20):
            m = moves[rng.integers(len(moves))]
            c = (x + m[0], y + m[1], z + m[2])
            if grid.free(c) and (m == (0, 0, 0) or grid.allowed[MOVE_OF[m]][grid.flat(path[-1])]):
                path.append(c)
                break
        else:
            path.append(path[-1])
    return path


def _instance(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((9, 9, 5)) < 0.15
    grid = open_grid(9, 9, 5, occ)
    free = [tuple(int(v) for v in c) for c in np.argwhere(~occ)]
    pick = rng.choice(len(free), 2 + 3, replace=False)
    start, goal = free[pick[0]], free[pick[1]]
    table = ReservationTable(grid, sep())
    for a in range(3):
        table.add_path(a, _random_walk(rng, grid, free[pick[2 + a]], int(rng.integers(3, 15))))
    return grid, table, start, goal


def _respects(table, grid, cells):
    """Every wait stays in a safe interval and every move passes the exact check."""
    for k, (a, b) in enumerate(itertools.pairwise(cells)):
        if table.interval_at(grid.flat(a), k) < 0:
            return False
        m = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
        if m == (0, 0, 0):
            if table.interval_at(grid.flat(a), k + 1) != table.interval_at(grid.flat(a), k):
                return False
        elif table.move_check(*a, MOVE_OF[m], k, grid.flat(a), grid.flat(b)) != 0:
            return False
    return table.interval_at(grid.flat(cells[-1]), len(cells) - 1) >= 0


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 100_000), exact_h=st.booleans())
def test_sipp_arrives_when_spacetime_astar_does(seed, exact_h):
    grid, table, start, goal = _instance(seed)
    h = DistanceCache(grid).field(grid.flat(goal)) if exact_h and grid.free(goal) else None
    a = sipp(grid, table, start, goal, horizon=HORIZON, heuristic=h, max_expansions=10**6)
    b = spacetime_astar(grid, table, start, goal, horizon=HORIZON, heuristic=h,
                        max_expansions=10**6)
    assert a.found == b.found, (a.status, b.status)
    if a.found:
        assert a.arrival == b.arrival
        assert a.cells[0] == start
        assert a.cells[-1] == goal
        assert _respects(table, grid, a.cells)
        assert _respects(table, grid, b.cells)
    else:
        assert a.status in (SearchStatus.NO_PATH, SearchStatus.START_BLOCKED,
                            SearchStatus.GOAL_BLOCKED)


def test_sipp_expands_far_fewer_states_when_it_must_wait():
    # A long wait at the start: vehicle 0 parks on the only exit for 30 ticks, then leaves.
    occ = np.ones((12, 3, 1), bool)
    occ[:, 1, 0] = False
    grid = open_grid(12, 3, 1, occ)
    table = ReservationTable(grid, sep())
    table.add_path(0, [(3, 1, 0)] * 30 + [(4, 1, 0), (5, 1, 0), (6, 1, 0), (7, 1, 0),
                                          (8, 1, 0), (9, 1, 0), (10, 1, 0), (11, 1, 0)])
    a = sipp(grid, table, (0, 1, 0), (8, 1, 0), horizon=200)
    b = spacetime_astar(grid, table, (0, 1, 0), (8, 1, 0), horizon=200)
    assert a.found
    assert b.found
    assert a.arrival == b.arrival > 30
    assert a.expansions * 3 < b.expansions
