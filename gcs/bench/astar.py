"""`gcs bench astar`: our grid A* against networkx and pathfinding3d on the same graph.

Maps (100×100×30 voxels of 0.5 m, built from primitives through the planner's own voxeliser):
a forest of vertical cylinders, and walls across the flight direction with small holes (on
open maps A* with the octile heuristic expands a few hundred nodes and says little).

Peers, same occupancy, same start/goal cells, same 26 moves and lengths (1, √2, √3), same
corner rule and same octile heuristic:
- networkx ``astar_path`` on an undirected ``nx.Graph`` of the allowed moves (the graph is
  built from our corner rule, vectorised; its build time is reported apart, not in the query).
- pathfinding3d ``AStarFinder(diagonal_movement=only_when_no_obstacle)``: its neighbour rule
  allows an edge move only with both face neighbours walkable and a corner move only with its
  3 face and 3 edge neighbours walkable — exactly our rule; costs are Euclidean (1, √2, √3)
  and its default heuristic for diagonal movement is the same 3D octile. Its Grid build is
  reported apart.
Costs are asserted equal (all are optimal). Medians and p99 over repeats. Every peer run is
bracketed by three runs of ours before and after it; a ratio is the peer's median over the
median of those bracketing runs, so both sides of a ratio saw the same load.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import json
import platform
import sys
import time

import numpy as np

from gcs.bench.stats import MEDIAN, MIN, percentiles
from gcs.global_planning.astar import AStarPlanner, grid_astar
from gcs.global_planning.problem import PlanningProblem
from gcs.global_planning.smoothing import SmoothedAStarPlanner
from gcs.global_planning.validity import ValidityChecker
from gcs.global_planning.voxel import VoxelGrid
from gcs.model.geometry import Box, Cylinder
from gcs.model.world import Bounds, World

RES_M = 0.5
CLEARANCE_M = 0.3


def forest_world(n: int, m: int, k: int, seed: int = 7, trees_per_100m2: float = 6.0) -> World:
    """An (n×m×k)-voxel forest of vertical cylinders of various heights."""
    size = np.array([n, m, k]) * RES_M
    rng = np.random.default_rng(seed)
    count = int(trees_per_100m2 * size[0] * size[1] / 100)
    trees = []
    for _ in range(count):
        c = rng.uniform([3.0, 3.0], size[:2] - 3.0)
        h = rng.uniform(0.5, 1.0) * size[2]
        trees.append(Cylinder(c, rng.uniform(0.3, 0.9), z_top_ned_m=-h, z_bottom_ned_m=0.0))
    return World(Bounds([0, 0, -size[2]], [size[0], size[1], 0]), tuple(trees))


def _wall_with_holes(north: float, thick: float, east: float, down: float,
                     holes: list[tuple[float, float]], hole_m: float) -> list[Box]:
    """Boxes of a wall at ``north`` across all east/down with square holes at (e, d) centres."""
    boxes: list[Box] = []
    cuts = [0.0] + [0.5 * (a[0] + b[0]) for a, b in itertools.pairwise(holes)] + [east]
    for (e, d), e_lo, e_hi in zip(holes, cuts[:-1], cuts[1:], strict=True):
        h = 0.5 * hole_m
        parts = [((e_lo, -down), (e - h, 0.0)), ((e + h, -down), (e_hi, 0.0)),
                 ((e - h, -down), (e + h, d - h)), ((e - h, d + h), (e + h, 0.0))]
        for (e0, d0), (e1, d1) in parts:
            if e1 > e0 and d1 > d0:
                boxes.append(Box([north, e0, d0], [north + thick, e1, d1]))
    return boxes


def walls_world(n: int, m: int, k: int, seed: int = 3, spacing_m: float = 7.0,
                hole_m: float = 2.5) -> World:
    """Walls across north every ``spacing_m`` with two small holes each, at random spots."""
    size = np.array([n, m, k]) * RES_M
    rng = np.random.default_rng(seed)
    boxes: list[Box] = []
    for north in np.arange(spacing_m, size[0] - 3.0, spacing_m):
        e = np.sort(rng.uniform(hole_m, size[1] - hole_m, 2))
        if e[1] - e[0] < 2 * hole_m:
            e[1] = min(e[0] + 2 * hole_m, size[1] - hole_m)
        d = rng.uniform(-size[2] + hole_m, -hole_m, 2)
        boxes += _wall_with_holes(float(north), 1.0, float(size[1]), float(size[2]),
                                  [(float(e[0]), float(d[0])), (float(e[1]), float(d[1]))],
                                  hole_m)
    return World(Bounds([0, 0, -size[2]], [size[0], size[1], 0]), tuple(boxes))


def _stats(times: list[float]) -> dict:
    """Timings in seconds: median_s, p99_s, min_s, repeats."""
    return percentiles(times, {"median_s": MEDIAN, "p99_s": 99, "min_s": MIN}, count_key="repeats")


def _timed(fn, repeats: int) -> tuple[list[float], object]:
    """Wall times of ``repeats`` calls, with Python's cyclic GC collected first and paused
    during the calls (the same for every implementation)."""
    times, out = [], None
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    return times, out


def _interleaved(ours_fn, peer_fn, repeats: int, ours_each: int = 3):
    """Each peer call is bracketed by ``ours_each`` calls of ours before and after, so both
    sides see the same load on this shared machine. Returns (ours times, peer times, peer
    result)."""
    ours_t: list[float] = []
    peer_t: list[float] = []
    out = None
    for _ in range(repeats):
        t, _ = _timed(ours_fn, ours_each)
        ours_t += t
        t, out = _timed(peer_fn, 1)
        peer_t += t
        t, _ = _timed(ours_fn, ours_each)
        ours_t += t
    return ours_t, peer_t, out


def _peer_entry(ours_t: list[float], peer_t: list[float]) -> dict:
    return {**_stats(peer_t), "ours_adjacent_median_s": float(np.median(ours_t)),
            "speedup": float(np.median(peer_t) / np.median(ours_t))}


def _networkx_graph(free: np.ndarray):
    import networkx as nx

    shape = np.array(free.shape)
    flat = np.arange(free.size).reshape(free.shape)
    graph = nx.Graph()
    graph.add_nodes_from(flat[free].tolist())
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d <= (0, 0, 0):
            continue  # undirected: one of each ±d pair
        dv = np.array(d)
        lo, hi = np.maximum(0, -dv), shape - np.maximum(0, dv)
        ok = np.ones(tuple(hi - lo), bool)
        for e in itertools.product(*[(0, x) if x else (0,) for x in d]):  # the corner rule
            ok &= free[tuple(slice(lo[a] + e[a], hi[a] + e[a]) for a in range(3))]
        src = flat[tuple(slice(lo[a], hi[a]) for a in range(3))][ok]
        dst = flat[tuple(slice(lo[a] + d[a], hi[a] + d[a]) for a in range(3))][ok]
        w = float(np.sqrt(np.abs(dv).sum()))
        graph.add_weighted_edges_from(zip(src.tolist(), dst.tolist(), itertools.repeat(w)))
    return graph


def _compare_on_map(name: str, grid: VoxelGrid, start: np.ndarray, goal: np.ndarray,
                    repeats: int, peer_repeats: int) -> dict:
    occ = grid.occupied
    out: dict = {"grid": list(grid.shape), "resolution_m": RES_M,
                 "occupied_fraction": float(occ.mean()), "start_cell": start.tolist(),
                 "goal_cell": goal.tolist()}
    t0 = time.perf_counter()
    ours = grid_astar(occ, start, goal)
    first = time.perf_counter() - t0
    def ours_fn():
        return grid_astar(occ, start, goal)

    pooled, ours = _timed(ours_fn, repeats)
    o_t, p_t, ref = _interleaved(ours_fn, lambda: grid_astar(occ, start, goal,
                                                              backend="python"), peer_repeats)
    pooled += o_t
    out["ours_python_reference"] = {**_peer_entry(o_t, p_t), "expansions": ref.expansions,
                                    "cost_m": ref.cost_cells * RES_M}
    costs = {"ours": ours.cost_cells, "ours_python_reference": ref.cost_cells}

    import networkx as nx

    t0 = time.perf_counter()
    graph = _networkx_graph(~occ)
    build = time.perf_counter() - t0
    dims = occ.shape
    s_idx = int(np.ravel_multi_index(tuple(start), dims))
    g_idx = int(np.ravel_multi_index(tuple(goal), dims))
    gi, gj, gk = (int(x) for x in goal)
    plane, row = dims[1] * dims[2], dims[2]
    sqrt2, sqrt3 = float(np.sqrt(2.0)), float(np.sqrt(3.0))

    def heuristic(u: int, v: int) -> float:  # the same 3D octile, in plain Python
        i, r = divmod(u, plane)
        j, k = divmod(r, row)
        c, b, a = sorted((abs(i - gi), abs(j - gj), abs(k - gk)))
        return sqrt3 * c + sqrt2 * (b - c) + (a - b)

    o_t, p_t, path = _interleaved(
        ours_fn, lambda: nx.astar_path(graph, s_idx, g_idx, heuristic, "weight"), peer_repeats)
    pooled += o_t
    cost_nx = nx.path_weight(graph, path, "weight")
    out["networkx"] = {**_peer_entry(o_t, p_t), "graph_build_s": build,
                       "nodes": graph.number_of_nodes(), "edges": graph.number_of_edges(),
                       "cost_m": cost_nx * RES_M}
    costs["networkx"] = cost_nx
    graph = None  # free the graph (≈1 GB) before building the next peer

    from pathfinding3d.core.diagonal_movement import DiagonalMovement
    from pathfinding3d.core.grid import Grid
    from pathfinding3d.finder.a_star import AStarFinder

    t0 = time.perf_counter()
    pf_grid = Grid(matrix=(~occ).astype(np.int64))
    build = time.perf_counter() - t0
    finder = AStarFinder(diagonal_movement=DiagonalMovement.only_when_no_obstacle,
                         time_limit=600.0, max_runs=10**9)

    def pf_query():
        pf_grid.cleanup()
        p, _runs = finder.find_path(pf_grid.node(*start.tolist()), pf_grid.node(*goal.tolist()),
                                    pf_grid)
        return np.array([[q.x, q.y, q.z] for q in p])

    o_t, p_t, pf_path = _interleaved(ours_fn, pf_query, peer_repeats)
    pooled += o_t
    cost_pf = float(np.linalg.norm(np.diff(pf_path, axis=0), axis=1).sum())
    out["pathfinding3d"] = {**_peer_entry(o_t, p_t), "grid_build_s": build,
                            "cost_m": cost_pf * RES_M}
    costs["pathfinding3d"] = cost_pf
    spread = max(costs.values()) - min(costs.values())
    if not np.isfinite(spread) or spread > 1e-9 * max(costs.values()):
        raise AssertionError(f"{name}: A* costs differ between implementations: {costs}")
    out["ours"] = {**_stats(pooled), "first_call_s": first,
                   "expansions": ours.expansions, "cost_m": ours.cost_cells * RES_M}
    out["cost_equal"] = True
    # Ratios: peer median over the median of our runs bracketing that peer's runs.
    out["speedup_vs_networkx"] = out["networkx"]["speedup"]
    out["speedup_vs_pathfinding3d"] = out["pathfinding3d"]["speedup"]
    out["speedup_numba_vs_python_reference"] = out["ours_python_reference"]["speedup"]
    out["target_20x_vs_networkx_met"] = bool(out["speedup_vs_networkx"] >= 20.0)
    return out


def _cells(grid: VoxelGrid, p: list[float]) -> np.ndarray:
    c = grid.index_of(np.array(p))[0]
    if not grid.is_free(c[None])[0]:
        raise AssertionError(f"bench cell {c.tolist()} for {p} is occupied")
    return c


def _smoothing(world: World, start: list[float], goal: list[float]) -> dict:
    problem = PlanningProblem(world, start, goal, clearance_m=CLEARANCE_M, time_limit_s=60.0)
    raw = AStarPlanner(resolution_m=RES_M).solve(problem)
    smooth = SmoothedAStarPlanner(resolution_m=RES_M).solve(problem)
    checker = ValidityChecker(world, CLEARANCE_M)
    line_free = checker.segment_valid(problem.start_ned_m, problem.goal_ned_m)
    straight = problem.straight_line_m
    return {"start_ned_m": start, "goal_ned_m": goal, "status": smooth.status.name,
            "grid_astar_m": raw.cost_m, "smoothed_m": smooth.cost_m, "straight_line_m": straight,
            "straight_line_free": bool(line_free),
            "smoothed_over_grid": smooth.cost_m / raw.cost_m,
            "smoothed_over_straight": smooth.cost_m / straight,
            "smoothed_vertices": len(smooth.path_ned_m),
            "smoothed_path_valid": bool(checker.path_valid(smooth.path_ned_m)),
            "smooth_s": smooth.stats.extra["smooth_s"],
            "target_1_02_straight_met": (bool(smooth.cost_m <= 1.02 * straight)
                                         if line_free else None)}


def _scaling(sizes: list[tuple[int, int, int]], repeats: int) -> list[dict]:
    rows = []
    for n, m, k in sizes:
        world = walls_world(n, m, k)
        t0 = time.perf_counter()
        grid = AStarPlanner(resolution_m=RES_M).grid_for(PlanningProblem(
            world, [1.0, 1.0, -1.0], [2.0, 2.0, -1.0], clearance_m=CLEARANCE_M))
        build = time.perf_counter() - t0
        size = np.array([n, m, k]) * RES_M
        start = _cells(grid, [1.0, size[1] / 2, -size[2] / 2])
        goal = _cells(grid, [size[0] - 1.0, size[1] / 2, -size[2] / 2])
        times, res = _timed(lambda: grid_astar(grid.occupied, start, goal), repeats)  # noqa: B023
        rows.append({"map": "walls", "grid": [n, m, k], "voxels": n * m * k,
                     "voxel_build_s": build, **_stats(times), "expansions": res.expansions,
                     "status": res.status.name, "cost_m": res.cost_cells * RES_M,
                     "expansions_per_s": res.expansions / float(np.median(times))})
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only format)")
    parser.add_argument("--repeats", type=int, default=21, help="repeats of our A*")
    parser.add_argument("--peer-repeats", type=int, default=2,
                        help="repeats of networkx, pathfinding3d and the Python reference")
    parser.add_argument("--scaling-repeats", type=int, default=3,
                        help="repeats per row of the scaling table")
    parser.add_argument("--quick", action="store_true",
                        help="small maps (40×40×12) and no 400×400×50 scaling row")


def run(args: argparse.Namespace) -> int:
    t_all = time.perf_counter()
    dims = (40, 40, 12) if args.quick else (100, 100, 30)
    size = np.array(dims) * RES_M
    planner = AStarPlanner(resolution_m=RES_M)
    report: dict = {"bench": "astar", "command": " ".join(["gcs", *sys.argv[1:]]),
                    "python": platform.python_version(), "versions": _versions(),
                    "clearance_m": CLEARANCE_M, "maps": {}}
    mid = [1.0, size[1] / 2, -size[2] / 2]
    far = [size[0] - 1.0, size[1] / 2, -size[2] / 2]
    maps = {"forest": (forest_world(*dims), [1.0, 1.0, -2.0], [size[0] - 1, size[1] - 1,
                                                               -size[2] + 2]),
            "walls": (walls_world(*dims), mid, far)}
    for name, (world, s, g) in maps.items():
        grid = planner.grid_for(PlanningProblem(world, s, g, clearance_m=CLEARANCE_M))
        report["maps"][name] = _compare_on_map(name, grid, _cells(grid, s), _cells(grid, g),
                                               args.repeats, args.peer_repeats)
    walls = maps["walls"][0]
    # Same wall map: once through the holes, once along the first corridor (north < 7 m),
    # where the straight line is free.
    report["smoothing"] = {
        "walls_through_holes": _smoothing(walls, mid, far),
        "walls_free_line": _smoothing(walls, [3.0, 2.0, -2.0], [3.5, size[1] - 2.0, -5.0]),
    }
    sizes = [(100, 100, 30), (200, 200, 40), (400, 400, 50)]
    report["scaling"] = _scaling(sizes[:1] if args.quick else sizes, args.scaling_repeats)
    report["bench_wall_s"] = time.perf_counter() - t_all
    print(json.dumps(report, indent=2))
    return 0


def _versions() -> dict:
    import importlib.metadata as md

    out = {}
    for pkg in ("numpy", "numba", "networkx", "pathfinding3d", "scipy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out
