"""`gcs plan SCENARIO`: global plans as JSON and plots.

Without a single-vehicle query (no ``--vehicle``, ``--start`` or ``--goal``) it plans the
scenario's whole mission for every vehicle with the equal-level multi-UAV planner, exactly as
``gcs plan-mission`` does (DIR/plans.json, DIR/verification.json, DIR/mission.png).

With a query it plans one vehicle's path. The query is either explicit
(``--start N,E,D --goal N,E,D``, local NED metres) or taken from the scenario with
``--vehicle I``: the start is vehicle I's take-off point (its spawn point if the mission has
no take-off phase), the goal is row I of the first formation or waypoint set the mission
flies to after take-off (no slot assignment here; ``--goal`` overrides it).
Clearance = separation.vehicle_radius_m + planning.margin_m; A*'s voxel = planning.voxel_m;
the seed and time budget come from [planning] unless given.

Writes DIR/plan.json (status, path_ned_m, cost_m, stats, the query, the planner's
parameters) and DIR/plan.png (3D and top view; for RRT*/M-RRT* the top view also shows the
tree, as the paper's Fig 3). Exit 0 when a path is found, 1 when the
planner answers without one (the JSON says why), 2 on bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from gcs.config import PhaseKind, Scenario, load_scenario
from gcs.errors import UserError
from gcs.global_planning.catalog import LABELS, PLANNER_NAMES, canonical_name, make_planner
from gcs.global_planning.problem import PlannerStatus, PlanningInputError, PlanningProblem
from gcs.global_planning.rrt_star import RRTStar


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file")
    parser.add_argument("--planner", choices=PLANNER_NAMES,
                        help="planner (default: the scenario's planning.planner)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--start", help="N,E,D start (local NED, m)")
    parser.add_argument("--goal", help="N,E,D goal (local NED, m)")
    parser.add_argument("--vehicle", type=int, help="take start (and goal) from vehicle I")
    parser.add_argument("--seed", type=int, help="RNG seed (default: planning.seed)")
    parser.add_argument("--iterations", type=int, help="RRT*/M-RRT* iterations")
    parser.add_argument("--time-limit", type=float, dest="time_limit_s",
                        help="planning time limit, s (default: planning.time_budget_s); "
                             "for a whole mission, the per-leg budget")


def _is_single_vehicle(args: argparse.Namespace) -> bool:
    return any(getattr(args, name) is not None for name in ("vehicle", "start", "goal"))


def _run_mission(args: argparse.Namespace) -> int:
    from gcs.commands import plan_mission

    for option in ("planner", "iterations", "seed"):
        if getattr(args, option) is not None:
            raise UserError(f"--{option} applies to one vehicle's plan: give --vehicle I or "
                            "--start/--goal (without them gcs plan plans the whole mission)")
    mission_args = argparse.Namespace(
        scenario=args.scenario, out=args.out, resolution_m=plan_mission.DEFAULT_RESOLUTION_M,
        time_budget_s=args.time_limit_s, sample_dt_s=0.02)
    return plan_mission.run(mission_args)


def parse_point(option: str, text: str | None) -> np.ndarray:
    """``"N,E,D"`` → (3,) float array; UserError naming the option and the value."""
    parts = [] if text is None else text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UserError(f"{option}: expected N,E,D (three finite numbers, local NED metres), "
                        f"got {text!r}")
    return np.array(values)


def vehicle_query(scenario: Scenario, index: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Start and (maybe) goal of vehicle ``index`` from the scenario's mission."""
    n = scenario.fleet.count
    if not 0 <= index < n:
        raise UserError(f"--vehicle: {index} is not a vehicle of {scenario.path} "
                        f"(0…{n - 1})")
    start = scenario.fleet.spawn_ned_m[index].astype(float)
    goal = None
    for phase in scenario.mission.phases:
        if phase.kind is PhaseKind.TAKEOFF and phase.targets_ned_m is not None and goal is None:
            start = np.asarray(phase.targets_ned_m[index], float)
        elif phase.kind is PhaseKind.FORMATION and goal is None:
            goal = scenario.formation(phase.target).slots_ned_m[index]
        elif phase.kind is PhaseKind.WAYPOINTS and goal is None:
            goal = scenario.waypoint_set(phase.target).positions_ned_m[index]
    return start, None if goal is None else np.asarray(goal, float)


def build_query(args: argparse.Namespace, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    if args.vehicle is not None:
        if args.start is not None:
            raise UserError("--vehicle and --start exclude each other")
        start, goal = vehicle_query(scenario, args.vehicle)
        if args.goal is not None:
            goal = parse_point("--goal", args.goal)
        if goal is None:
            raise UserError(f"--vehicle {args.vehicle}: the mission of {scenario.path} flies "
                            "to no formation or waypoint set; give --goal N,E,D")
        return start, goal
    if args.start is None or args.goal is None:
        raise UserError("give --start N,E,D and --goal N,E,D, or --vehicle I")
    return parse_point("--start", args.start), parse_point("--goal", args.goal)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run(args: argparse.Namespace) -> int:
    from gcs.global_planning.plot import plot_plan

    if not _is_single_vehicle(args):
        return _run_mission(args)
    scenario = load_scenario(args.scenario)
    name = canonical_name(args.planner or scenario.planning.planner)
    start, goal = build_query(args, scenario)
    overrides: dict = {}
    if name in ("astar", "astar-smooth"):
        overrides["resolution_m"] = scenario.planning.voxel_m
    if args.iterations is not None:
        if name not in ("rrt", "mrrt"):
            raise UserError(f"--iterations applies to rrt and mrrt, not {name}")
        overrides["iterations"] = args.iterations
    clearance = scenario.separation.clearance_m(scenario.planning.margin_m)
    try:
        planner = make_planner(name, **overrides)
        problem = PlanningProblem(
            scenario.world, start, goal, clearance_m=clearance,
            time_limit_s=args.time_limit_s or scenario.planning.time_budget_s)
    except PlanningInputError as exc:
        raise UserError(str(exc)) from None
    seed = scenario.planning.seed if args.seed is None else args.seed
    tree = None
    if isinstance(planner, RRTStar):
        result, tree = planner.solve_with_tree(problem, seed)
    else:
        result = planner.solve(problem, seed)
    if result.status in (PlannerStatus.INVALID_START, PlannerStatus.INVALID_GOAL):
        raise UserError(f"{args.scenario}: {result.message}")
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {
        "scenario": str(args.scenario), "planner": name, "params": planner.describe(),
        "seed": seed, "status": result.status.value, "message": result.message,
        "start_ned_m": start, "goal_ned_m": goal, "clearance_m": clearance,
        "straight_line_m": problem.straight_line_m, "cost_m": result.cost_m,
        "path_ned_m": result.path_ned_m,
        "stats": {"time_s": result.stats.time_s, "expansions": result.stats.expansions,
                  "iterations": result.stats.iterations, "nodes": result.stats.nodes,
                  "extra": result.stats.extra},
    }
    json_path = args.out / "plan.json"
    json_path.write_text(json.dumps(_jsonable(doc), indent=2) + "\n")
    title = (f"{scenario.name}: {LABELS[name]}, {result.status.value}, "
             f"{result.cost_m:.2f} m in {result.stats.time_s:.3f} s")
    png_path = plot_plan(args.out / "plan.png", scenario.world, start, goal,
                         {LABELS[name]: result.path_ned_m}, title=title,
                         tree_edges_ned_m=None if tree is None else tree.edges_ned_m())
    print(f"{name}: {result.status.value}, {result.cost_m:.3f} m, {result.stats.time_s:.3f} s "
          f"-> {json_path}, {png_path}")
    return 0 if result.solved else 1
