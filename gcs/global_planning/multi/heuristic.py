"""Exact static distance-to-goal in ticks: a breadth-first search back from the goal.

Every grid move takes one tick, so the fewest ticks from a cell to the goal on the static grid
(other vehicles and moving obstacles ignored) is a breadth-first distance. It is SIPP's
heuristic — admissible and consistent (a move changes it by at most 1), and exact in open space,
so an unobstructed vehicle expands only its own path — and each vehicle's lower bound.
Moves are symmetric (the corner rule's box is the same both ways), so searching from the goal
with the forward move table gives distances *to* the goal.
"""

from __future__ import annotations

import numpy as np

from gcs.global_planning.multi.cells import MOVES, MultiGrid

try:  # numba is a declared dependency (see pyproject); without it the search runs slowly.
    import numba

    _jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - exercised only where numba is missing
    def _jit(fn):
        return fn

UNREACHABLE = np.iinfo(np.int32).max


@_jit
def _bfs(allowed: np.ndarray, offsets: np.ndarray, goal: int, out: np.ndarray) -> None:
    n = out.shape[0]
    for i in range(n):
        out[i] = 2147483647
    queue = np.empty(n, np.int64)
    head, tail = 0, 0
    out[goal] = 0
    queue[tail] = goal
    tail += 1
    n_moves = offsets.shape[0]
    while head < tail:
        u = queue[head]
        head += 1
        d = out[u] + 1
        for m in range(1, n_moves):
            if allowed[m, u]:
                v = u + offsets[m]
                if out[v] > d:
                    out[v] = d
                    queue[tail] = v
                    tail += 1


class DistanceCache:
    """Distance fields of a grid's goals, computed on first use and kept."""

    def __init__(self, grid: MultiGrid) -> None:
        self.grid = grid
        self._allowed = np.stack([np.frombuffer(row, np.uint8) for row in grid.allowed])
        _, ny, nz = grid.shape
        self._offsets = np.array([(m[0] * ny + m[1]) * nz + m[2] for m in MOVES], np.int64)
        self._fields: dict[int, np.ndarray] = {}

    def field(self, goal_flat: int) -> memoryview:
        """Ticks from every flat cell to ``goal_flat`` (UNREACHABLE where none), as a
        memoryview whose items index as plain ints."""
        got = self._fields.get(goal_flat)
        if got is None:
            got = np.empty(self._allowed.shape[1], np.int32)
            if self.grid.allowed[0][goal_flat]:
                _bfs(self._allowed, self._offsets, goal_flat, got)
            else:
                got.fill(UNREACHABLE)
            self._fields[goal_flat] = got
        return memoryview(got)
