"""`gcs bench multi`: equal-level prioritised SIPP vs plain prioritised space-time A*.

Instances (seeded): a 40 m × W m world (ceiling 12 m) with a band of trees (cylinders r 0.3–0.6 m,
taller than the ceiling, ≥ 1.8 m apart surface to surface) across north 12–28 m; N vehicles
start on random cells of a separated lattice (1 m apart horizontally, 2 m vertically, heights
2–8 m) in the south band and go to random lattice cells in the north band — a random pairing, so
paths cross a lot (no slot assignment here). Grid 0.5 m, margin 0.15 m, spec 0.8 m / 1.5 m.

Ours: SIPP with the BFS heuristic, longest-first order and priority raising (weight 2). Peer:
space-time A* over (cell, tick) with the same heuristic, weight, table and conflict rule, fixed
longest-first order, no retries. Each gets the same time budget per instance. Reported per N
(medians and p99 over seeds): success (every vehicle planned), planning time, sum of costs ÷
lower bound (Σ of each vehicle's static shortest path), makespan ÷ lower bound, conflicts found
by the verifier (EXACT parametrisation, sampled at tick/10), and the peer's time ÷ ours. Times
are wall clock and this process's CPU time (the ratio uses CPU time: the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

from gcs.bench.stats import MEDIAN, OnEmpty, percentiles
from gcs.config.loader import default_separation
from gcs.global_planning.multi.cells import CellSeparation, build_multi_grid
from gcs.global_planning.multi.heuristic import DistanceCache
from gcs.global_planning.multi.prioritized import MultiPlan, MultiPlanner, plan_prioritized
from gcs.global_planning.multi.timing import Parametrisation, path_knots, trajectories
from gcs.global_planning.multi.verify import verify
from gcs.model.geometry import Cylinder
from gcs.model.world import Bounds, World

RES_M = 0.5
MARGIN_M = 0.15
CEILING_M = 12.0
VMAX_M_S = 2.0
SPEC = default_separation()  # the scenario default (bench forests have no TOML)


def forest_world(rng: np.random.Generator, width_m: float, n_trees: int) -> World:
    """Trees in north 12–28 m, full width; rejection-sampled ≥ 1.8 m apart (surfaces)."""
    trees: list[tuple[float, float, float]] = []
    for _ in range(50 * n_trees):
        if len(trees) >= n_trees:
            break
        n, e, r = rng.uniform(12, 28), rng.uniform(0.6, width_m - 0.6), rng.uniform(0.3, 0.6)
        if all(math.hypot(n - a, e - b) - r - c >= 1.8 for a, b, c in trees):
            trees.append((n, e, r))
    obstacles = tuple(Cylinder(np.array([n, e]), r, z_top_ned_m=-(CEILING_M + 3.0))
                      for n, e, r in trees)
    bounds = Bounds(np.array([0.0, 0.0, -CEILING_M]), np.array([40.0, width_m, 0.0]))
    return World(bounds, obstacles)


def lattice_cells(grid, north_lo_m: float, north_hi_m: float) -> list[tuple[int, int, int]]:
    """Free cells every 2 cells horizontally and 4 vertically (heights 2–8 m) in a band."""
    out = []
    nx, ny, nz = grid.shape
    for c in np.ndindex(nx, ny, nz):
        if c[0] % 2 or c[1] % 2:
            continue
        p = grid.centre(c)
        h = -p[2]
        if north_lo_m <= p[0] <= north_hi_m and 1.9 <= h <= 8.1 and c[2] % 4 == 0 \
                and grid.free(c):
            out.append(tuple(int(v) for v in c))
    return out


def _stats(values: list[float]) -> dict:
    """median, p99 (in the values' unit) and n; None, None, 0 for no values."""
    return percentiles(values, {"median": MEDIAN, "p99": 99}, count_key="n", on_empty=OnEmpty.NONE)


def _measure(plan: MultiPlan, grid, tick_s: float, world: World, check: bool) -> dict:
    paths = [p.cells for p in plan.paths if p is not None]
    row = {
        "success": not plan.failed, "failed": len(plan.failed),
        "planning_time_s": plan.planning_time_s, "planning_cpu_s": plan.planning_cpu_s,
        "rounds": plan.rounds,
        "expansions": plan.expansions,
        "soc_ratio": plan.sum_of_costs / max(plan.lower_bound_sum, 1) if paths else None,
        "makespan_ratio": plan.makespan / max(plan.lower_bound_makespan, 1) if paths else None,
        "conflicts": None,
    }
    if check and len(paths) > 1:
        trajs = trajectories(0.0, tick_s, path_knots(grid, paths), Parametrisation.EXACT)
        v = verify(trajs, SPEC, world, sample_dt_s=tick_s / 10)
        row["conflicts"] = len(v.conflicts)
        row["min_separation_ratio"] = v.min_ratio
        row["min_static_clearance_m"] = v.min_static_clearance_m
    return row


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only format)")
    parser.add_argument("--agents", default="27,50,100,200",
                        help="comma-separated vehicle counts (default %(default)s)")
    parser.add_argument("--seeds", type=int, default=2, help="instances per count")
    parser.add_argument("--budget", type=float, default=60.0, dest="budget_s",
                        help="planning budget per instance and planner, s")
    parser.add_argument("--peer-budget", type=float, default=20.0, dest="peer_budget_s",
                        help="budget of the space-time A* peer per instance, s")
    parser.add_argument("--width", type=float, default=40.0, dest="width_m",
                        help="world width (east), m")
    parser.add_argument("--crossing-png", dest="crossing_png",
                        help="also draw the paper's two-vehicle conflict experiment (Fig 2): "
                             "independent A* vs the multi-vehicle planner, to this PNG")


def crossing_figure(out_png: str) -> dict:
    """Two vehicles whose own shortest paths cross mid-way, planned alone and together."""
    from gcs.global_planning.multi.plots import plot_mission
    from gcs.global_planning.multi.reservations import ReservationTable
    from gcs.global_planning.multi.sipp import sipp

    world = World(Bounds(np.array([0.0, 0.0, -6.0]), np.array([12.0, 12.0, 0.0])))
    grid = build_multi_grid(world, SPEC, RES_M, MARGIN_M)
    sep = CellSeparation(SPEC, RES_M, MARGIN_M)
    mid = grid.shape[2] // 2
    starts = [(0, 11, mid), (11, 0, mid)]
    goals = [(grid.shape[0] - 1, 11, mid), (11, grid.shape[1] - 1, mid)]
    tick_s = 1.5 * math.sqrt(3) * RES_M / VMAX_M_S
    empty = ReservationTable(grid, sep)
    alone = [sipp(grid, empty, s, g).cells for s, g in zip(starts, goals, strict=True)]
    plan = plan_prioritized(grid, sep, starts, goals)
    together = [p.cells for p in plan.paths if p is not None]
    out = {}
    for name, paths in (("independent_astar", alone), ("multi_sipp", together)):
        trajs = trajectories(0.0, tick_s, path_knots(grid, paths), Parametrisation.EXACT)
        v = verify(trajs, SPEC, world)
        out[name] = {"conflicts": len(v.conflicts), "min_separation_ratio": v.min_ratio}
        path = out_png if name == "multi_sipp" else out_png.replace(".png", "_alone.png")
        plot_mission(path, world, trajs, title=f"{name}: min separation ratio "
                     f"{v.min_ratio:.2f}, {len(v.conflicts)} conflicting pair(s)")
    return out


def run(args: argparse.Namespace) -> int:
    t_all = time.perf_counter()
    counts = [int(a) for a in str(args.agents).split(",") if a.strip()]
    sep = CellSeparation(SPEC, RES_M, MARGIN_M)
    tick_s = 1.5 * math.sqrt(3) * RES_M / VMAX_M_S
    rows = []
    for n in counts:
        ours_runs, peer_runs, ratios = [], [], []
        for seed in range(args.seeds):
            rng = np.random.default_rng(1000 * n + seed)
            world = forest_world(rng, args.width_m, n_trees=int(0.06 * 16 * args.width_m))
            grid = build_multi_grid(world, SPEC, RES_M, MARGIN_M)
            south, north = lattice_cells(grid, 1.0, 7.0), lattice_cells(grid, 33.0, 39.0)
            if n > min(len(south), len(north)):
                raise SystemExit(f"bench multi: {n} vehicles do not fit ({len(south)} cells)")
            starts = [south[i] for i in rng.choice(len(south), n, replace=False)]
            goals = [north[i] for i in rng.choice(len(north), n, replace=False)]
            dist = DistanceCache(grid)
            for g in goals:  # heuristic fields: shared set-up, not counted for either side
                dist.field(grid.flat(g))
            ours = plan_prioritized(grid, sep, starts, goals, time_budget_s=args.budget_s,
                                    distances=dist)
            peer = plan_prioritized(grid, sep, starts, goals, distances=dist,
                                    planner=MultiPlanner.SPACETIME_ASTAR,
                                    time_budget_s=args.peer_budget_s)
            o = _measure(ours, grid, tick_s, world, check=True)
            p = _measure(peer, grid, tick_s, world, check=False)
            o["seed"] = p["seed"] = seed
            ours_runs.append(o)
            peer_runs.append(p)
            ratios.append(peer.planning_cpu_s / max(ours.planning_cpu_s, 1e-9))
        rows.append({
            "agents": n,
            "ours": {
                "success_rate": float(np.mean([r["success"] for r in ours_runs])),
                "planning_time_s": _stats([r["planning_time_s"] for r in ours_runs]),
                "planning_cpu_s": _stats([r["planning_cpu_s"] for r in ours_runs]),
                "soc_ratio": _stats([r["soc_ratio"] for r in ours_runs if r["soc_ratio"]]),
                "makespan_ratio": _stats([r["makespan_ratio"] for r in ours_runs
                                          if r["makespan_ratio"]]),
                "conflicts_total": int(sum(r["conflicts"] or 0 for r in ours_runs)),
                "runs": ours_runs,
            },
            "peer_spacetime_astar": {
                "success_rate": float(np.mean([r["success"] for r in peer_runs])),
                "planning_time_s": _stats([r["planning_time_s"] for r in peer_runs]),
                "planning_cpu_s": _stats([r["planning_cpu_s"] for r in peer_runs]),
                "soc_ratio": _stats([r["soc_ratio"] for r in peer_runs if r["soc_ratio"]]),
                "runs": peer_runs,
            },
            "peer_cpu_over_ours": _stats(ratios),
            "note": "ratio of planning CPU times; the peer is capped by its budget, so a ratio "
                    "from a peer that ran out of budget is a lower bound",
        })
        print(json.dumps({"agents": n, "ours_time_median_s":
                          rows[-1]["ours"]["planning_time_s"]["median"],
                          "ours_cpu_median_s": rows[-1]["ours"]["planning_cpu_s"]["median"],
                          "peer_cpu_over_ours_median":
                              rows[-1]["peer_cpu_over_ours"]["median"]}),
              file=sys.stderr)
    out = {
        "bench": "multi",
        "crossing": crossing_figure(args.crossing_png) if args.crossing_png else None,
        "command": "gcs bench multi --agents " + ",".join(map(str, counts))
                   + f" --seeds {args.seeds} --json",
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "load_average_at_end": os.getloadavg()},
        "setup": {"resolution_m": RES_M, "margin_m": MARGIN_M, "ceiling_m": CEILING_M,
                  "width_m": args.width_m, "tick_s": tick_s, "budget_s": args.budget_s,
                  "peer_budget_s": args.peer_budget_s,
                  "spec": {"horizontal_m": SPEC.horizontal_m, "vertical_m": SPEC.vertical_m,
                           "vehicle_radius_m": SPEC.vehicle_radius_m}},
        "rows": rows,
        "wall_time_s": time.perf_counter() - t_all,
    }
    print(json.dumps(out, indent=1))
    return 0
