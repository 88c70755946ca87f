"""`gcs plan-mission SCENARIO --out DIR`: plan and verify every vehicle's whole mission.

Equal-level prioritised SIPP on the common clock (see docs/planning_multi.md). Writes
DIR/plans.json (per vehicle: the time-parametrised trajectory t_s, pos_ned_m, vel_ned_m_s,
acc_ned_m_s2; the knots; per leg: assignment, costs, lower bounds, planning time, failures),
DIR/verification.json (minimum separation ratio, clearances, offending pairs and times) and
DIR/mission.png (3D and top view, like the paper's Fig 8). Prints a one-screen JSON summary.
Exit 0 when the plan is verified, 1 when planning failed or the verifier found violations,
2 on bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from gcs.config import PhaseKind, load_scenario
from gcs.errors import UserError
from gcs.global_planning.multi.mission import (
    DEFAULT_RESOLUTION_M,
    MissionPlan,
    MissionStatus,
    plan_mission,
)
from gcs.global_planning.multi.plots import plot_mission


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--resolution", type=float, default=DEFAULT_RESOLUTION_M,
                        dest="resolution_m", help="planning grid cell, m (default %(default)s)")
    parser.add_argument("--time-budget", type=float, dest="time_budget_s",
                        help="per-leg planning budget, s (default: planning.time_budget_s)")
    parser.add_argument("--sample-dt", type=float, default=0.02, dest="sample_dt_s",
                        help="verifier sample spacing, s (default %(default)s)")


def _plans_json(plan: MissionPlan) -> dict:
    return {
        "status": plan.status.value,
        "tick_s": plan.tick_s,
        "resolution_m": plan.resolution_m,
        "parametrisation": plan.parametrisation.value if plan.parametrisation else None,
        "notes": list(plan.notes),
        "legs": [leg.summary() for leg in plan.legs],
        "knots_ned_m": np.round(plan.knots_ned_m, 4).tolist(),
        "vehicles": [
            {"vehicle": i, "t_s": t.t_s.tolist(), "pos_ned_m": np.round(t.pos_ned_m, 4).tolist(),
             "vel_ned_m_s": np.round(t.vel_ned_m_s, 4).tolist(),
             "acc_ned_m_s2": np.round(t.acc_ned_m_s2, 4).tolist()}
            for i, t in enumerate(plan.trajectories)],
    }


def run(args: argparse.Namespace) -> int:
    for name in ("resolution_m", "sample_dt_s", "time_budget_s"):
        value = getattr(args, name)
        if value is not None and not (np.isfinite(value) and value > 0):
            raise UserError(f"--{name.rsplit('_', 1)[0].replace('_', '-')}: must be a positive "
                            f"number, got {value!r}")
    scenario = load_scenario(args.scenario)
    t0 = time.perf_counter()
    try:
        plan = plan_mission(scenario, resolution_m=args.resolution_m,
                            time_budget_s=args.time_budget_s, sample_dt_s=args.sample_dt_s)
    except ValueError as exc:  # e.g. a resolution the voxel grid refuses
        raise UserError(f"{args.scenario}: {exc}") from None
    wall = time.perf_counter() - t0
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "plans.json").write_text(json.dumps(_plans_json(plan)) + "\n", encoding="utf-8")
    ver = plan.verification.summary() if plan.verification else None
    attempts = [{"parametrisation": m.value, **a.summary()} for m, a in plan.attempts]
    (out / "verification.json").write_text(
        json.dumps({"chosen": ver, "attempts": attempts}, indent=1) + "\n", encoding="utf-8")
    if plan.trajectories:
        marks = [scenario.formation(p.target).slots_ned_m for p in scenario.mission.phases
                 if p.kind is PhaseKind.FORMATION and p.target is not None]
        plot_mission(out / "mission.png", scenario.world, plan.trajectories, marks,
                     f"{scenario.name}: {scenario.fleet.count} vehicles, {plan.status.value}")
    summary = {
        "scenario": str(args.scenario), "status": plan.status.value,
        "vehicles": scenario.fleet.count, "wall_time_s": wall,
        "planning_time_s": sum(leg.planning_time_s for leg in plan.legs),
        "failed_vehicles": sorted({v for leg in plan.legs for v in leg.failed}),
        "parametrisation": plan.parametrisation.value if plan.parametrisation else None,
        "mission_duration_s": plan.trajectories[0].t_end_s if plan.trajectories else None,
        "verification": None if ver is None else {
            k: ver[k] for k in ("ok", "conflicts", "min_separation_ratio",
                                "min_separation_ratio_lower_bound", "min_static_clearance_m",
                                "min_moving_clearance_m", "required_clearance_m",
                                "clearance_violations")},
        "out": str(out),
    }
    print(json.dumps(summary, indent=1))
    return 0 if plan.status is MissionStatus.VERIFIED else 1
