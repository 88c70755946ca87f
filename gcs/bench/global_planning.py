"""`gcs bench global`: the seed paper's Table I side by side, and the Fig 9 trade-off.

Map ("paper-sized", like Table I's 7.27 m A* path): a 9 × 6 × 4 m volume (N −1…8, E −3…3,
heights 0…4 m) with six trees (vertical cylinders, radius 0.3 m, 3.5 m tall, so nothing flies
over them), start 1.5 m up at N 0, goal 7 m north of it; the straight line is blocked by a
tree. Clearance 0.40 m (vehicle radius 0.25 m + margin 0.15 m, the scenario defaults).

Per planner and seed: plan, verify the path with the continuous segment check, then
time-parametrise it with the same function for every planner (vmax 2 m/s, amax 2 m/s²) and
fly it through sim_vehicle's dynamics + PID in-process (``gcs.bench.energy``); energy is
∫ Σ k_τ ω³ dt. Energy is normalised to the median of RRT* = 1, as the paper does.

Timing: the planners run interleaved (seed by seed, every planner in turn) after one untimed
warm-up each, so drifting machine load hits all alike. Both the planner's wall time
(``time_s``) and the process CPU time (``cpu_s``, less sensitive to other processes on a
shared machine) are reported; orderings and figures use CPU time, and ``cpu_ratio_to_rrt``
is the median over seeds of the paired ratio to RRT* on the same seed. A* is deterministic:
it is timed on every seed and flown once. JSON on stdout; ``--out`` also writes it to a
file; ``--png-dir`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.bench.global_ompl import ompl_available, seed_ompl, solve_ompl_rrtstar
from gcs.bench.stats import MAX, MEDIAN, MIN, OnEmpty, percentiles
from gcs.errors import UserError
from gcs.global_planning.catalog import LABELS, make_planner, planner_class
from gcs.global_planning.problem import PlannerStatus, PlanningProblem, PlanResult, PlanStats
from gcs.global_planning.timing import time_parametrize
from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import Cylinder
from gcs.model.trajectory import Trajectory
from gcs.model.world import Bounds, World

TREES_NE_M = ((2.0, 0.2), (3.5, -0.5), (5.0, 0.3), (3.3, 1.5), (5.4, -1.6), (1.6, -1.7))
TREE_RADIUS_M = 0.3
TREE_HEIGHT_M = 3.5
CLEARANCE_M = 0.40
VMAX_M_S = 2.0
AMAX_M_S2 = 2.0
PAPER_TABLE1 = {  # seed paper, Table I (500 iterations for the RRT methods)
    "astar": {"time_s": 9.13, "path_length_m": 7.27, "energy_norm": 0.9070},
    "rrt": {"time_s": 37.72, "path_length_m": 13.93, "energy_norm": 1.0},
    "mrrt": {"time_s": 36.27, "path_length_m": 7.50, "energy_norm": 0.9515},
}
TABLE_PLANNERS = ("astar", "astar-smooth", "rrt", "mrrt")


def paper_problem() -> PlanningProblem:
    """The Table I map and query (local NED, metres)."""
    trees = tuple(Cylinder(np.array(c), TREE_RADIUS_M, z_top_ned_m=-TREE_HEIGHT_M)
                  for c in TREES_NE_M)
    world = World(Bounds(np.array([-1.0, -3.0, -4.0]), np.array([8.0, 3.0, 0.0])), trees)
    return PlanningProblem(world, start_ned_m=[0.0, 0.0, -1.5], goal_ned_m=[7.0, 0.0, -1.5],
                           clearance_m=CLEARANCE_M, time_limit_s=120.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, default=20, help="seeds per planner (≥ 20)")
    parser.add_argument("--iterations", type=int, default=500, help="RRT* iterations")
    parser.add_argument("--sweep", default="100,200,500,1000,2000",
                        help="RRT*/M-RRT* iteration counts for the trade-off ('' = none)")
    parser.add_argument("--sweep-seeds", type=int, default=10)
    parser.add_argument("--astar-resolutions", default="0.5,0.25,0.1",
                        help="A* voxel sizes (m) for the trade-off")
    parser.add_argument("--no-energy", action="store_true", help="skip the simulated flights")
    parser.add_argument("--no-ompl", action="store_true", help="skip the OMPL RRT* peer")
    parser.add_argument("--json", action="store_true", help="JSON on stdout (the default)")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    parser.add_argument("--png-dir", type=Path, help="write the figures into this folder")


def parametrise(path_ned_m: np.ndarray, checker: ValidityChecker) -> Trajectory:
    """The one time parametrisation used for every planner (vmax, amax; blends checked)."""
    return time_parametrize(path_ned_m, VMAX_M_S, AMAX_M_S2, checker=checker)


def _pct(values: list[float]) -> dict[str, float | None]:
    """median, p99, min, max of ``values`` (in their unit); all None for no values."""
    return percentiles(values, {"median": MEDIAN, "p99": 99, "min": MIN, "max": MAX},
                       on_empty=OnEmpty.NONE)


@dataclass(frozen=True)
class Run:
    """One solve: the planner's result and the process CPU time it took (s)."""

    result: PlanResult
    cpu_s: float


Job = tuple[str, dict]  # (catalog name or "ompl-rrt", planner parameters)


def solve_once(job: Job, problem: PlanningProblem, seed: int) -> Run:
    """A fresh planner (so A* rebuilds its grid) solves once. A planner that raises is
    recorded as a failed run with the error, so one bug does not lose the other rows."""
    name, params = job
    c0, t0 = time.process_time(), time.perf_counter()
    try:
        if name == "ompl-rrt":
            res = solve_ompl_rrtstar(problem, seed=seed, **params)
        else:
            res = make_planner(name, **params).solve(problem, seed)
    except (ArithmeticError, AssertionError, LookupError, RuntimeError, ValueError) as exc:
        stats = PlanStats(time.perf_counter() - t0, extra={"error": repr(exc)})
        res = PlanResult.failure(PlannerStatus.NO_PATH, f"planner raised {exc!r}", stats)
    return Run(res, time.process_time() - c0)


def run_interleaved(jobs: dict[str, Job], problem: PlanningProblem,
                    seeds: int) -> dict[str, list[Run]]:
    """One untimed warm-up per job (numba compilation, imports), then seed by seed every job
    in turn, so a change of machine load hits all planners alike (paired runs)."""
    for job in jobs.values():
        solve_once(job, problem, seeds)
    out: dict[str, list[Run]] = {key: [] for key in jobs}
    for seed in range(seeds):
        for key, job in jobs.items():
            out[key].append(solve_once(job, problem, seed))
    return out


def _fly(path: np.ndarray, checker: ValidityChecker) -> dict:
    from gcs.bench.energy import fly_energy

    f = fly_energy(parametrise(path, checker))
    return {"energy_j": f.energy_j, "duration_s": f.duration_s,
            "mean_power_w": f.mean_power_w, "max_tracking_error_m": f.max_tracking_error_m}


def table_row(name: str, runs: list[Run], checker: ValidityChecker, energy: bool,
              deterministic: bool) -> dict:
    results = [r.result for r in runs]
    ok = [r for r in results if r.solved and checker.path_valid(r.path_ned_m)]
    row = {
        "planner": name, "label": LABELS.get(name, "OMPL RRT*"), "runs": len(results),
        "success_rate": len(ok) / len(results),
        "statuses": sorted({r.status.value for r in results}),
        "errors": sorted({r.stats.extra["error"] for r in results if "error" in r.stats.extra}),
        "time_s": _pct([r.stats.time_s for r in results]),
        "cpu_s": _pct([r.cpu_s for r in runs]),
        "path_length_m": _pct([r.cost_m for r in ok]),
        "nodes": _pct([float(r.stats.nodes) for r in results]),
    }
    if energy and ok:
        flights = []
        cache: dict[bytes, dict] = {}
        for r in (ok[:1] if deterministic else ok):
            key = r.path_ned_m.tobytes()
            cache[key] = cache.get(key) or _fly(r.path_ned_m, checker)
            flights.append(cache[key])
        row["flights"] = len(cache)
        for k in ("energy_j", "duration_s", "mean_power_w", "max_tracking_error_m"):
            row[k] = _pct([f[k] for f in flights])
    return row


def normalise(rows: list[dict], runs: dict[str, list[Run]]) -> None:
    """Add, in place: energy_norm (median energy / RRT*'s median energy, the paper's
    normalisation) and cpu_ratio_to_rrt (median over seeds of CPU time / RRT*'s CPU time on
    the same seed, a paired ratio)."""
    ref = next((r for r in rows if r["planner"] == "rrt"), None)
    if ref is None:
        return
    ref_cpu = np.array([r.cpu_s for r in runs["rrt"]])
    for r in rows:
        cpu = np.array([x.cpu_s for x in runs[r["planner"]]])
        r["cpu_ratio_to_rrt"] = float(np.median(cpu / ref_cpu))
        if "energy_j" in r and "energy_j" in ref:
            r["energy_norm"] = r["energy_j"]["median"] / ref["energy_j"]["median"]


def orderings(rows: list[dict]) -> dict:
    keys = {"time": lambda r: r["cpu_s"]["median"],
            "path_length": lambda r: r["path_length_m"]["median"],
            "energy": lambda r: r.get("energy_norm")}
    out = {}
    for what, key in keys.items():
        have = [r for r in rows if r["planner"] in PAPER_TABLE1 and key(r) is not None]
        out[what] = [r["planner"] for r in sorted(have, key=key)]
    paper = {"time": ["astar", "mrrt", "rrt"], "path_length": ["astar", "mrrt", "rrt"],
             "energy": ["astar", "mrrt", "rrt"]}
    return {"measured": out, "paper": paper}


def _sweep_point(tag: str, value: float, row: dict) -> dict:
    return {tag: value, "time_s": row["time_s"]["median"], "cpu_s": row["cpu_s"]["median"],
            "path_length_m": row["path_length_m"]["median"],
            "success_rate": row["success_rate"], "errors": row["errors"]}


def sweep(problem: PlanningProblem, checker: ValidityChecker, iterations: list[int],
          seeds: int, resolutions: list[float]) -> dict[str, list[dict]]:
    """RRT*/M-RRT* over iteration counts (paired per seed), A*/A*+smoothing over voxel
    sizes (3 runs each: they are deterministic)."""
    out: dict[str, list[dict]] = {"rrt": [], "mrrt": [], "astar": [], "astar-smooth": []}
    for it in iterations:
        runs = run_interleaved({n: (n, {"iterations": it}) for n in ("rrt", "mrrt")}, problem,
                               seeds)
        for n in ("rrt", "mrrt"):
            row = table_row(n, runs[n], checker, energy=False, deterministic=False)
            out[n].append(_sweep_point("iterations", it, row))
    for res_m in resolutions:
        runs = run_interleaved({n: (n, {"resolution_m": res_m}) for n in ("astar",
                                                                         "astar-smooth")},
                               problem, 3)
        for n in ("astar", "astar-smooth"):
            row = table_row(n, runs[n], checker, energy=False, deterministic=True)
            out[n].append(_sweep_point("resolution_m", res_m, row))
    return out


def _figures(png_dir: Path, problem: PlanningProblem, rows: list[dict], sweeps: dict,
             sample_paths: dict[str, np.ndarray]) -> list[str]:
    from gcs.bench.global_plots import plot_table1, plot_trees
    from gcs.global_planning.plot import plot_plan, plot_tradeoff

    png_dir.mkdir(parents=True, exist_ok=True)
    files = [plot_table1(png_dir / "global_table1.png", rows, PAPER_TABLE1)]
    files.append(plot_plan(png_dir / "global_paths.png", problem.world, problem.start_ned_m,
                           problem.goal_ned_m, sample_paths,
                           title="Table I map, seed 0 (RRT*/M-RRT*: 500 iterations)"))
    panels = []
    for name in ("rrt", "mrrt"):
        planner = make_planner(name)
        res, t = planner.solve_with_tree(problem, 0)
        panels.append((f"{LABELS[name]}, seed 0, {planner.config['iterations']} iterations: "
                       f"{res.cost_m:.2f} m", t.points.copy(), t.parent[: t.size].copy(),
                       res.path_ned_m))
    files.append(plot_trees(png_dir / "global_trees.png", problem.world, problem.start_ned_m,
                            problem.goal_ned_m, panels))
    series = {}
    for name, pts in sweeps.items():
        tag = "iterations" if name in ("rrt", "mrrt") else "resolution_m"
        series[LABELS[name]] = [(p["cpu_s"], p["path_length_m"],
                                 f"{p[tag]:g}" + ("" if tag == "iterations" else " m"))
                                for p in pts if p["path_length_m"] is not None]
    files.append(plot_tradeoff(png_dir / "global_tradeoff.png", series,
                               title="Planning CPU time vs path length (medians)",
                               straight_line_m=problem.straight_line_m,
                               xlabel="planning CPU time, median (s, log)"))
    return [str(f) for f in files]


def _number_list(option: str, text: str, kind: type) -> list:
    try:
        values = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"{option}: expected comma-separated numbers, got {text!r}") from None
    if any(not v > 0 for v in values):
        raise UserError(f"{option}: every value must be > 0, got {text!r}")
    return values


def run(args: argparse.Namespace) -> int:
    for option, value in (("--seeds", args.seeds), ("--iterations", args.iterations),
                          ("--sweep-seeds", args.sweep_seeds)):
        if value < 1:
            raise UserError(f"{option} must be ≥ 1, got {value}")
    iters = _number_list("--sweep", args.sweep, int)
    resolutions = _number_list("--astar-resolutions", args.astar_resolutions, float)
    problem = paper_problem()
    checker = ValidityChecker(problem.world, problem.clearance_m)
    energy = not args.no_energy
    notes: dict[str, str] = {}
    jobs: dict[str, Job] = {}
    for name in TABLE_PLANNERS:
        try:
            planner_class(name)
        except ImportError as exc:  # a planner module not merged yet
            notes[name] = f"unavailable: {exc}"
            continue
        jobs[name] = (name, {"iterations": args.iterations} if name in ("rrt", "mrrt") else {})
    reason = "skipped (--no-ompl)" if args.no_ompl else ompl_available()
    if reason is None:
        seed_ompl(1)
        jobs["ompl-rrt"] = ("ompl-rrt", {"iterations": args.iterations, "step_m": 1.0,
                                         "goal_bias": 0.05, "goal_connect_m": 1.0})
    else:
        notes["ompl-rrt"] = reason
    runs = run_interleaved(jobs, problem, args.seeds)
    rows = [table_row(key, runs[key], checker, energy, key.startswith("astar"))
            for key in jobs]
    samples = {LABELS[k]: runs[k][0].result.path_ned_m for k in jobs
               if k in LABELS and runs[k][0].result.solved}
    normalise(rows, runs)
    sweeps = sweep(problem, checker, iters, args.sweep_seeds, resolutions)
    out = {
        "bench": "global",
        "map": {"bounds_min_ned_m": problem.world.bounds.min_ned_m.tolist(),
                "bounds_max_ned_m": problem.world.bounds.max_ned_m.tolist(),
                "trees_ne_m": [list(t) for t in TREES_NE_M], "tree_radius_m": TREE_RADIUS_M,
                "tree_height_m": TREE_HEIGHT_M, "start_ned_m": problem.start_ned_m.tolist(),
                "goal_ned_m": problem.goal_ned_m.tolist(),
                "straight_line_m": problem.straight_line_m, "clearance_m": CLEARANCE_M},
        "config": {"seeds": args.seeds, "rrt_iterations": args.iterations,
                   "vmax_m_s": VMAX_M_S, "amax_m_s2": AMAX_M_S2, "energy": energy,
                   "rrt_params": make_planner("rrt").describe(),
                   "astar_params": make_planner("astar").describe() if "astar" not in notes
                   else None},
        "table1": rows, "paper_table1": PAPER_TABLE1, "ordering": orderings(rows),
        "sweep": sweeps, "notes": notes,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "loadavg_1_5_15_at_end": list(os.getloadavg())},
    }
    if args.png_dir is not None:
        out["figures"] = _figures(args.png_dir, problem, rows, sweeps, samples)
    text = json.dumps(out, indent=2)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    sys.stdout.write(text + "\n")
    return 0
