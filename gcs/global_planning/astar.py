"""26-connected grid A* on a :class:`VoxelGrid`, and the single-vehicle A* planner.

Moves: from voxel ``c`` to ``c + d`` for every ``d ∈ {-1, 0, 1}³ \\ {0}`` (6 face, 12 edge,
8 corner moves) of length ``|d|`` voxels (1, √2, √3).

Corner rule (no corner cutting): the move ``c → c + d`` is allowed iff *every* voxel
``c + e`` with ``e_a ∈ {0, d_a}`` on each axis is free, i.e. the whole axis-aligned box of
voxels spanned by ``c`` and ``c + d``. A face move needs its target; an edge move its target
and the two face neighbours it passes; a corner move its target, three face and three edge
neighbours.

Heuristic: the 3D octile distance, the exact shortest-path cost on the obstacle-free grid.
Obstacles only remove moves, so it never overestimates (admissible), and being a
shortest-path distance it obeys the triangle inequality h(u) ≤ cost(u, v) + h(v) for every
move (consistent). Hence the first time the goal is taken from the open set its cost is
optimal, and no closed node needs reopening.

The planner inflates by ``clearance_m + extra_margin_m + (√3/2)·resolution_m``. The last term
makes every grid move provably clear: both ends of a move of length ≤ √3·resolution_m keep
margin ≥ (√3/2)·resolution_m, and the 1-Lipschitz distance cannot drop by more than half the
length in between.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from gcs.global_planning import astar_kernel as kern
from gcs.global_planning.problem import (
    ConfigurablePlanner,
    ParamSpec,
    PlannerStatus,
    PlanningProblem,
    PlanResult,
    PlanStats,
)
from gcs.global_planning.validity import ValidityChecker, check_endpoints
from gcs.global_planning.voxel import MAX_RESOLUTION_M, VoxelGrid, build_voxel_grid

MOVES = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], np.int64)
CHUNK_EXPANSIONS = 100_000  # numba kernel runs this many expansions between deadline checks


def swept_moves(d: np.ndarray) -> np.ndarray:
    """(S, 3) the non-zero steps ``e`` (``e_a ∈ {0, d_a}``) that move ``d`` sweeps, target last."""
    options = [(0, int(x)) if x else (0,) for x in d]
    steps = [e for e in itertools.product(*options) if any(e)]
    steps.sort(key=lambda e: (sum(map(abs, e)), e))
    return np.array(steps, np.int64)


@dataclass(frozen=True)
class GridSearchResult:
    """``status`` is EXACT, NO_PATH or TIMEOUT; ``cells`` (K, 3) start cell → goal cell;
    ``cost_cells`` the grid part's length in voxel edges (plus the start's ``start_cost``)."""

    status: PlannerStatus
    cells: np.ndarray
    cost_cells: float
    expansions: int
    touched: int


@functools.lru_cache(maxsize=16)
def _move_tables(stride_i: int, stride_j: int) -> tuple[np.ndarray, ...]:
    """Flat offsets, lengths and swept-voxel offsets of the 26 moves for given strides."""
    strides = np.array([stride_i, stride_j, 1], np.int64)
    offsets = MOVES @ strides
    costs = np.sqrt(np.abs(MOVES).sum(axis=1)).astype(float)
    swept = np.zeros((len(MOVES), 7), np.int64)
    swept_n = np.zeros(len(MOVES), np.int64)
    need = np.zeros(len(MOVES), np.int64)  # bit m' set: move m sweeps move m''s target
    index = {tuple(d): m for m, d in enumerate(MOVES.tolist())}
    for m, d in enumerate(MOVES):
        steps = swept_moves(d)
        swept[m, :len(steps)] = steps @ strides
        swept_n[m] = len(steps)
        for e in steps.tolist():
            need[m] |= 1 << index[tuple(e)]
    for table in (offsets, costs, swept, swept_n, need):
        table.flags.writeable = False
    return offsets, costs, swept, swept_n, need


class _Padded:
    """The grid padded by one occupied voxel per side, flattened, with the move tables."""

    def __init__(self, occupied: np.ndarray) -> None:
        nx, ny, nz = occupied.shape
        pad = np.ones((nx + 2, ny + 2, nz + 2), np.uint8)
        pad[1:-1, 1:-1, 1:-1] = occupied
        self.occ = pad.ravel()
        self.stride_j = nz + 2
        self.stride_i = (ny + 2) * (nz + 2)
        (self.offsets, self.costs, self.swept, self.swept_n,
         self.need) = _move_tables(self.stride_i, self.stride_j)

    def to_flat(self, cells: np.ndarray) -> np.ndarray:
        c = np.asarray(cells, np.int64).reshape(-1, 3) + 1
        return c[:, 0] * self.stride_i + c[:, 1] * self.stride_j + c[:, 2]

    def to_cells(self, flat: np.ndarray) -> np.ndarray:
        f = np.asarray(flat, np.int64)
        i, r = np.divmod(f, self.stride_i)
        j, k = np.divmod(r, self.stride_j)
        return np.stack([i, j, k], axis=1) - 1


def grid_astar(occupied: np.ndarray, starts: np.ndarray, goal: np.ndarray,
               start_cost: np.ndarray | None = None, backend: str = "numba",
               deadline_s: float = math.inf) -> GridSearchResult:
    """A* from any of the free ``starts`` (S, 3) cells (initial costs ``start_cost``, voxel
    edges, default 0) to the free ``goal`` cell on the (nx, ny, nz) bool grid ``occupied``.

    ``backend`` is "numba" (the compiled kernel) or "python" (the plain reference).
    """
    occupied = np.asarray(occupied, bool)
    starts = np.asarray(starts, np.int64).reshape(-1, 3)
    goal = np.asarray(goal, np.int64).reshape(3)
    cost0 = np.zeros(len(starts)) if start_cost is None else np.asarray(start_cost, float)
    for name, cells in (("start", starts), ("goal", goal[None])):
        inside = np.all((cells >= 0) & (cells < occupied.shape), axis=1)
        if not inside.all() or occupied[tuple(cells.T)].any():
            raise ValueError(f"grid_astar: every {name} cell must be a free cell of the grid")
    grid = _Padded(occupied)
    s_flat, g_flat = grid.to_flat(starts), int(grid.to_flat(goal)[0])
    if backend == "python":
        code, g, parent, expansions = kern.search_reference(
            grid.occ, grid.stride_i, grid.stride_j, g_flat, grid.offsets, grid.costs,
            grid.swept, grid.swept_n, s_flat, cost0, deadline_s)
    elif backend == "numba":
        code, g, parent, expansions = _run_kernel(grid, s_flat, cost0, g_flat, deadline_s)
    else:
        raise ValueError(f"grid_astar backend must be 'numba' or 'python', got {backend!r}")
    touched = int(np.count_nonzero(g < math.inf))
    if code != kern.FOUND:
        status = PlannerStatus.TIMEOUT if code == kern.BUDGET_SPENT else PlannerStatus.NO_PATH
        return GridSearchResult(status, np.empty((0, 3), np.int64), math.inf, expansions,
                                touched)
    chain = [g_flat]
    while parent[chain[-1]] >= 0:
        chain.append(int(parent[chain[-1]]))
    cells = grid.to_cells(np.array(chain[::-1]))
    return GridSearchResult(PlannerStatus.EXACT, cells, float(g[g_flat]), expansions, touched)


def _run_kernel(grid: _Padded, s_flat: np.ndarray, cost0: np.ndarray, goal: int,
                deadline_s: float) -> tuple[int, np.ndarray, np.ndarray, int]:
    n = len(grid.occ)
    g = np.full(n, np.inf)
    parent = np.empty(n, np.int64)  # written whenever g is; starts get -1 below
    parent[s_flat] = -1
    state = np.zeros(n, np.uint8)
    pos = np.empty(n, np.int64)  # read only for OPEN nodes, written on insertion
    capacity = max(4096, min(n, 1 << 16), len(s_flat) + 2 * len(MOVES))
    heap_node = np.zeros(capacity, np.int64)
    heap_f, heap_h = np.zeros(capacity), np.zeros(capacity)
    heap_size = np.zeros(1, np.int64)
    counters = np.zeros(1, np.int64)
    for s, gs in zip(s_flat.tolist(), cost0.tolist(), strict=True):
        if gs < g[s]:
            g[s] = gs
            h = _octile_flat(grid, s, goal)
            kern.push(heap_node, heap_f, heap_h, pos, state, heap_size, s, gs + h, h)
    while True:
        code = kern.search_chunk(grid.occ, grid.stride_i, grid.stride_j, goal, grid.offsets,
                                 MOVES, grid.costs, grid.need, g, parent, state,
                                 heap_node, heap_f, heap_h, pos, heap_size,
                                 CHUNK_EXPANSIONS, counters)
        if code == kern.HEAP_FULL:
            grow = len(heap_node)
            heap_node = np.concatenate([heap_node, np.zeros(grow, np.int64)])
            heap_f = np.concatenate([heap_f, np.zeros(grow)])
            heap_h = np.concatenate([heap_h, np.zeros(grow)])
            continue
        if code != kern.BUDGET_SPENT or time.perf_counter() > deadline_s:
            return code, g, parent, int(counters[0])


def _octile_flat(grid: _Padded, a: int, b: int) -> float:
    ca, cb = grid.to_cells(np.array([a, b]))
    d = ca - cb
    return float(kern.octile(int(d[0]), int(d[1]), int(d[2])))


def octile_m(a_cells: np.ndarray, b_cells: np.ndarray, resolution_m: float = 1.0) -> np.ndarray:
    """Vectorised 3D octile distance between (M, 3) cell indices, times ``resolution_m``."""
    d = np.sort(np.abs(np.asarray(a_cells) - np.asarray(b_cells)).reshape(-1, 3), axis=1)
    c, b, a = d[:, 0], d[:, 1], d[:, 2]
    return (kern.SQRT3 * c + kern.SQRT2 * (b - c) + (a - b)) * resolution_m


class AStarPlanner(ConfigurablePlanner):
    """Seed paper III.A's A* for one vehicle: voxelise, connect start/goal, grid A*.

    The start connects to every free voxel within ``connect_radius_cells`` whose centre it
    sees in a straight line (exact segment check); those seed the search with their distance.
    The goal connects to the nearest such voxel. The result is start → voxel centres → goal,
    EXACT when found. The grid of the last world is kept for the next query.
    """

    name = "astar"
    PARAMS = (
        ParamSpec("resolution_m", float, 0.25, (0.02, MAX_RESOLUTION_M),
                  "voxel edge (m); ≤ 0.5 m so 1.6 m formation slots stay apart"),
        ParamSpec("extra_margin_m", float, 0.0, (0.0, 10.0),
                  "inflation beyond clearance_m (m), on top of the √3/2·resolution edge term"),
        ParamSpec("connect_radius_cells", int, 3, (1, 10),
                  "how far (voxels) around start/goal to look for connectable free voxels"),
        ParamSpec("backend", str, "numba", ("numba", "python"),
                  "compiled kernel or the plain-Python reference"),
    )

    def __init__(self, **overrides: object) -> None:
        super().__init__(**overrides)
        self._cache: tuple[object, float, float, VoxelGrid] | None = None

    def inflation_m(self, clearance_m: float) -> float:
        """Voxel inflation (m) used for a problem with ``clearance_m``."""
        res = self.config["resolution_m"]
        return clearance_m + self.config["extra_margin_m"] + 0.5 * math.sqrt(3.0) * res

    def grid_for(self, problem: PlanningProblem) -> VoxelGrid:
        """The inflated voxel grid of ``problem.world`` (cached for the same world object)."""
        res = self.config["resolution_m"]
        infl = self.inflation_m(problem.clearance_m)
        c = self._cache
        if c is not None and c[0] is problem.world and c[1] == res and c[2] == infl:
            return c[3]
        grid = build_voxel_grid(problem.world, res, infl)
        self._cache = (problem.world, res, infl, grid)
        return grid

    def solve(self, problem: PlanningProblem, seed: int = 0) -> PlanResult:
        """Plan start → goal; ``seed`` is unused (A* is deterministic)."""
        t0 = time.perf_counter()
        deadline = t0 + problem.time_limit_s
        checker = ValidityChecker(problem.world, problem.clearance_m)
        bad = check_endpoints(problem, checker, t0)
        if bad is not None:
            return bad
        grid = self.grid_for(problem)
        t_grid = time.perf_counter() - t0
        extra = {"grid_shape": list(grid.shape), "resolution_m": grid.resolution_m,
                 "inflation_m": grid.inflation_m, "grid_build_s": t_grid}

        def stats(expansions: int = 0, touched: int = 0) -> PlanStats:
            return PlanStats(time.perf_counter() - t0, expansions=expansions, nodes=touched,
                             extra=extra)

        starts, d_start = self._connectable(grid, checker, problem.start_ned_m)
        goals, d_goal = self._connectable(grid, checker, problem.goal_ned_m)
        for which, cells in (("start", starts), ("goal", goals)):
            if len(cells) == 0:
                return PlanResult.failure(
                    PlannerStatus.NO_PATH,
                    f"{which} is valid but sees no free voxel within "
                    f"{self.config['connect_radius_cells']} cells of the grid inflated by "
                    f"{grid.inflation_m:.3f} m; try a finer resolution_m", stats())
        k = int(np.lexsort((grid.flat(goals), d_goal))[0])  # nearest, then lowest index
        goal_cell = goals[k]
        res = grid.resolution_m
        out = grid_astar(grid.occupied, starts, goal_cell, d_start / res,
                         self.config["backend"], deadline)
        extra["search_s"] = time.perf_counter() - t0 - t_grid
        if not out.status.solved:
            why = ("time_limit_s ran out" if out.status is PlannerStatus.TIMEOUT
                   else "the free voxels around start and goal are not connected")
            return PlanResult.failure(out.status, f"A*: {why} after {out.expansions} "
                                      "expansions", stats(out.expansions, out.touched))
        pts = np.vstack([problem.start_ned_m, grid.centres(out.cells), problem.goal_ned_m])
        keep = np.ones(len(pts), bool)
        keep[1:] = np.any(np.diff(pts, axis=0) != 0, axis=1)
        extra["grid_cost_m"] = out.cost_cells * res + float(d_goal[k])
        return PlanResult.success(PlannerStatus.EXACT, pts[keep],
                                  stats(out.expansions, out.touched))

    def _connectable(self, grid: VoxelGrid, checker: ValidityChecker,
                     p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Free voxels within the connect radius whose centre ``p`` sees; their distances."""
        r = self.config["connect_radius_cells"]
        base = grid.index_of(p)[0]
        span = np.arange(-r, r + 1)
        cube = np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)
        cells = base + cube
        cells = cells[grid.is_free(cells)]
        if len(cells) == 0:
            return cells, np.empty(0)
        centres = grid.centres(cells)
        seen = checker.segments_valid(np.repeat(p[None], len(cells), axis=0), centres)
        cells = cells[seen]
        return cells, np.linalg.norm(centres[seen] - p, axis=1)
