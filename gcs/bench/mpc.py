"""`gcs bench mpc`: per-vehicle cost of one local-planning step (planes + APF + OSQP MPC).

Scenario: K vehicles on 1.6 m formation slots (a cube-ish grid) translating north at 1 m/s
through three spheres crossing their path at 1 m/s (moving planes), neighbours predicted from
the trajectories they published on the previous tick; closed loop on the linear model at
20 Hz. Planning runs as a worker does it (``fleet.FleetStep``): per tick, the neighbour table
and every vehicle's planes are built in one vectorised pass (shared), then each vehicle's
APF + OSQP solve runs. A vehicle's step time is its own part plus 1/K of the tick's shared
part (wall: perf_counter, CPU: thread_time), giving p50 / p99 / max per vehicle and, per
tick, the sum over vehicles against the 20 Hz and 50 Hz deadlines on one core, for
K = ``--vehicles`` and K = 100. A shorter run with ``LocalPlanner.step`` per vehicle (no
batching) is reported alongside (``single_*``), and one as the worker configures it with two
static cylinders beside the path (``static_*``): shapes in every planner's field, and as
per-vehicle plane obstacles (the potential field is then evaluated per vehicle).

Peers, in the same run, on QPs recorded from that run (the exact planes the OSQP path used):
the same MPC written the straightforward way in cvxpy and rebuilt every step (as the seed
implementation did), and cvxpy with Parameters (DPP, compiled once). Both solve with OSQP at
the same tolerances; a Clarabel (interior point) solve of the same QP gives the reference
first input, and the report lists the largest first-input difference of each solver from it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from gcs.bench.mpc_peers import CvxpyDpp, cvxpy_rebuilt
from gcs.bench.stats import MAX, MEDIAN, percentiles
from gcs.config.loader import default_separation
from gcs.errors import UserError
from gcs.local_planning.apf import shape_of
from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.fleet import FleetStep
from gcs.local_planning.model import DoubleIntegrator
from gcs.local_planning.mpc import MpcSolver, QpRecord
from gcs.local_planning.params import MpcParams
from gcs.local_planning.planes import (
    NeighbourObservation,
    NeighbourTable,
    ObstacleObservation,
)
from gcs.model.trajectory import Trajectory
from gcs.model.world import MovingObstacle, PathMode

SLOT_SPACING_M = 1.6
CONTROL_HZ = 20.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    parser.add_argument("--vehicles", type=int, default=27, help="formation size (default 27)")
    parser.add_argument("--seconds", type=float, default=8.0,
                        help="simulated seconds of the K-vehicle run (default 8)")
    parser.add_argument("--seconds-100", type=float, default=3.0,
                        help="simulated seconds of the 100-vehicle run (default 3)")
    parser.add_argument("--seconds-single", type=float, default=3.0,
                        help="simulated seconds of the unbatched K-vehicle run (default 3)")
    parser.add_argument("--peer-problems", type=int, default=30,
                        help="recorded QPs replayed through the cvxpy peers (default 30)")


def qp_data(planner: LocalPlanner) -> QpRecord:
    """The QP the planner's solver just solved (recording must be on)."""
    return planner.solver.last_qp


def _slots(count: int) -> np.ndarray:
    side = int(np.ceil(count ** (1 / 3)))
    grid = np.array([(i, j, k) for k in range(side) for j in range(side) for i in range(side)])
    return grid[:count] * SLOT_SPACING_M + np.array([0.0, 0.0, -3.0 - SLOT_SPACING_M * side])


def _obstacles(slots: np.ndarray) -> list[MovingObstacle]:
    """Three spheres crossing the formation's northward path at different times and heights."""
    lo, hi = slots.min(axis=0), slots.max(axis=0)
    out = []
    for i, frac in enumerate((0.2, 0.5, 0.8)):
        north = hi[0] + 3.0 + 2.0 * i
        down = lo[2] + frac * (hi[2] - lo[2])
        east0, east1 = lo[1] - 8.0, hi[1] + 8.0
        out.append(MovingObstacle(f"crosser{i}", 0.5,
                                  np.array([[north, east0, down], [north, east1, down]]),
                                  speed_m_s=1.0, mode=PathMode.PINGPONG, start_time_s=-2.0 * i))
    return out


def _reference(slot: np.ndarray, duration_s: float) -> Trajectory:
    t = np.linspace(0.0, duration_s + 3.0, 30)
    pos = slot + np.outer(t, [1.0, 0.0, 0.0])
    return Trajectory(t, pos, np.tile([1.0, 0.0, 0.0], (len(t), 1)), np.zeros_like(pos))


def _static(slots: np.ndarray) -> list[ObstacleObservation]:
    """Two tall static cylinders just beside the formation's path (within plane range)."""
    lo, hi = slots.min(axis=0), slots.max(axis=0)
    return [ObstacleObservation(np.array([hi[0] + 3.0, east, 0.0]), np.zeros(3), 0.4,
                                height_m=-lo[2] + 5.0) for east in (lo[1] - 1.2, hi[1] + 1.2)]


def _run(count: int, seconds: float, record: int, batched: bool = True,
         static: bool = False) -> dict:
    """Closed loop of ``count`` planners; per-step times and (optionally) recorded QPs.
    ``batched``: plan through fleet.FleetStep (shared build + per-vehicle part), else
    ``LocalPlanner.step`` per vehicle. ``static``: with :func:`_static` cylinders."""
    slots = _slots(count)
    moving = _obstacles(slots)
    refs = [_reference(s, seconds) for s in slots]
    fixed = _static(slots) if static else []
    shapes = tuple(shape_of(o.pos_ned_m, o.radius_m, o.height_m) for o in fixed)
    spec = default_separation()  # the scenario default: the bench has no TOML
    planners = [LocalPlanner(spec, vehicle_id=i, static_obstacles=shapes) for i in range(count)]
    for planner in planners[:1]:
        planner.solver.record = record > 0  # vehicle 0's QPs are replayed through the peers
    dt = 1.0 / CONTROL_HZ
    model = DoubleIntegrator(dt)
    x = np.hstack([slots, np.tile([1.0, 0.0, 0.0], (count, 1))])
    published: list[Trajectory | None] = [None] * count
    wall, cpu, tick_wall, tick_cpu, statuses, updated, iters = [], [], [], [], {}, 0, []
    parts = {"build": [], "solve": [], "apf": []}
    recorded = []
    ticks = round(seconds * CONTROL_HZ)
    for tick in range(ticks):
        t = tick * dt
        obs = [ObstacleObservation.of(m, t) for m in moving]
        # Shared per tick (a worker does this once for all its vehicles): counted per vehicle.
        c0, w0 = time.thread_time(), time.perf_counter()
        table = NeighbourTable.build(
            [NeighbourObservation(i, x[i, :3], x[i, 3:], published[i]) for i in range(count)],
            t, planners[0].mpc_params.dt_s, planners[0].mpc_params.horizon_steps)
        fleet = (FleetStep(planners, t, x[:, :3], x[:, 3:], refs, obs, table,
                           [fixed] * count if fixed else None) if batched else None)
        shared_w, shared_c = (time.perf_counter() - w0) / count, (time.thread_time() - c0) / count
        this_tick = this_tick_cpu = 0.0
        for i, planner in enumerate(planners):
            c0, w0 = time.thread_time(), time.perf_counter()
            plan = (fleet.plan(i) if fleet is not None
                    else planner.step(t, x[i, :3], x[i, 3:], refs[i], obs + fixed, table))
            w = time.perf_counter() - w0 + shared_w
            wall.append(w)
            cpu.append(time.thread_time() - c0 + shared_c)
            this_tick += w
            this_tick_cpu += cpu[-1]
            statuses[plan.status.value] = statuses.get(plan.status.value, 0) + 1
            updated += plan.stats.matrix_updated
            parts["build"].append(plan.stats.build_s)
            parts["solve"].append(plan.stats.solve_s)
            parts["apf"].append(plan.stats.apf_s)
            iters.append(plan.stats.iterations)
            published[i] = plan.trajectory
            x[i] = model.rollout(x[i], plan.first_acc_ned_m_s2[None])[1]
            if i == 0 and record and planner.solver.last_qp is not None:
                recorded.append(qp_data(planner))
        tick_wall.append(this_tick)
        tick_cpu.append(this_tick_cpu)
    min_sep = _min_separation(x)
    # Replay consecutive warm-started steps after the first second (the cold first solve is
    # reported on its own).
    skip = max(1, min(int(CONTROL_HZ), len(recorded) - record))
    recorded = recorded[:1] + recorded[skip:skip + record] if record else []
    return {"wall": np.array(wall), "cpu": np.array(cpu), "tick_wall": np.array(tick_wall),
            "tick_cpu": np.array(tick_cpu),
            "statuses": statuses, "matrix_update_share": updated / len(wall),
            "iterations_p50": float(np.median(iters)), "iterations_max": int(max(iters)),
            "final_min_separation_m": min_sep, "recorded": recorded, "ticks": ticks,
            "parts_wall_ms_p50": {k: float(np.median(v) * 1e3) for k, v in parts.items()}}


def _min_separation(x: np.ndarray) -> float:
    d = np.linalg.norm(x[:, None, :3] - x[None, :, :3], axis=-1)
    d[np.diag_indices(len(x))] = np.inf
    return float(d.min())


def _stats_ms(samples: np.ndarray) -> dict:
    """Times in seconds summarised in milliseconds: p50 (the median), p99, max, n."""
    return percentiles(samples, {"p50": MEDIAN, "p99": 99, "max": MAX}, scale=1e3, count_key="n")


def _deadlines(run: dict) -> dict:
    """Ticks whose summed per-vehicle step time (one core) exceeds the period, by wall clock
    and by CPU time (the wall count includes time this process was not scheduled)."""
    wall, cpu = run["tick_wall"], run["tick_cpu"]
    return {f"{hz:g}hz": {"deadline_ms": 1e3 / hz, "missed_ticks_wall": int(np.sum(wall > 1 / hz)),
                          "missed_ticks_cpu": int(np.sum(cpu > 1 / hz)), "ticks": len(wall),
                          "tick_cpu_ms_p50": float(np.median(cpu) * 1e3),
                          "tick_wall_ms_p50": float(np.median(wall) * 1e3)}
            for hz in (20.0, 50.0)}


def _time_peers(recorded: list, params: MpcParams) -> dict:
    """Replay the recorded QPs: our OSQP solver, cvxpy rebuilt, cvxpy DPP; first inputs."""
    ours_t, rebuilt_t, dpp_t = [], [], []
    cold = recorded[0]
    cold_diff = float(np.abs(cold.first_acc - cvxpy_rebuilt(params, cold, "CLARABEL")).max())
    recorded = recorded[1:]
    diff = {"osqp_ours": 0.0, "cvxpy_rebuilt_osqp": 0.0, "cvxpy_dpp_osqp": 0.0}
    solver = MpcSolver(params)
    dpp = CvxpyDpp(params)
    for data in recorded:
        reference = cvxpy_rebuilt(params, data, solver_name="CLARABEL")
        w0 = time.perf_counter()
        plan = solver.solve(data.problem)
        ours_t.append(time.perf_counter() - w0)
        del plan  # timing only: the comparison uses the production solve (data.first_acc)
        w0 = time.perf_counter()
        rebuilt = cvxpy_rebuilt(params, data, solver_name="OSQP")
        rebuilt_t.append(time.perf_counter() - w0)
        w0 = time.perf_counter()
        dpp_first = dpp.solve(data)
        dpp_t.append(time.perf_counter() - w0)
        diff["osqp_ours"] = max(diff["osqp_ours"], float(np.abs(data.first_acc - reference).max()))
        diff["cvxpy_rebuilt_osqp"] = max(diff["cvxpy_rebuilt_osqp"],
                                         float(np.abs(rebuilt - reference).max()))
        diff["cvxpy_dpp_osqp"] = max(diff["cvxpy_dpp_osqp"],
                                     float(np.abs(dpp_first - reference).max()))
    return {"problems": len(recorded), "osqp_replay_ms": _stats_ms(np.array(ours_t)),
            "cvxpy_rebuilt_ms": _stats_ms(np.array(rebuilt_t)),
            "cvxpy_dpp_ms": _stats_ms(np.array(dpp_t)), "dpp_compile_s": dpp.compile_s,
            "max_first_input_diff_vs_clarabel_m_s2": diff,
            "first_step_cold_diff_vs_clarabel_m_s2": cold_diff,
            "replay_note": "osqp_replay: our solver fed the recorded steps in order (warm)"}


def run(args: argparse.Namespace) -> int:
    if not 2 <= args.vehicles <= 400:
        raise UserError(f"--vehicles must be in [2, 400], got {args.vehicles}")
    if not all(0 < v <= 60 for v in (args.seconds, args.seconds_100, args.seconds_single)):
        raise UserError("--seconds, --seconds-100 and --seconds-single must be in (0, 60], got "
                        f"{args.seconds}, {args.seconds_100}, {args.seconds_single}")
    t_start, c_start = time.perf_counter(), time.process_time()
    params = MpcParams()
    main = _run(args.vehicles, args.seconds, args.peer_problems)
    hundred = _run(100, args.seconds_100, 0)
    single = _run(args.vehicles, args.seconds_single, 0, batched=False)
    static = _run(args.vehicles, args.seconds_single, 0, static=True)
    static_single = _run(args.vehicles, args.seconds_single, 0, batched=False, static=True)
    peers = _time_peers(main["recorded"], params)
    step = _stats_ms(main["wall"])
    report = {
        "bench": "mpc",
        "command": f"gcs bench mpc --vehicles {args.vehicles} --json",
        "mode": "batched (fleet.FleetStep): own part + 1/K of the tick's shared build",
        "load_average_1_5_15": list(os.getloadavg()),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "params": {"horizon_steps": params.horizon_steps, "dt_s": params.dt_s,
                   "max_planes_per_step": params.max_planes_per_step,
                   "eps_abs": params.eps_abs, "normal_update_deg": params.normal_update_deg},
        "vehicles": args.vehicles,
        "step_wall_ms": step,
        "step_cpu_ms": _stats_ms(main["cpu"]),
        "step_parts_wall_ms_p50": main["parts_wall_ms_p50"],
        "statuses": main["statuses"],
        "matrix_update_share": main["matrix_update_share"],
        "iterations_p50": main["iterations_p50"],
        "iterations_max": main["iterations_max"],
        "final_min_separation_m": main["final_min_separation_m"],
        "deadlines": {str(args.vehicles): _deadlines(main), "100": _deadlines(hundred)},
        "step_wall_ms_100": _stats_ms(hundred["wall"]),
        "step_cpu_ms_100": _stats_ms(hundred["cpu"]),
        "statuses_100": hundred["statuses"],
        "single_step_wall_ms": _stats_ms(single["wall"]),
        "single_step_cpu_ms": _stats_ms(single["cpu"]),
        "single_statuses": single["statuses"],
        "static_step_cpu_ms": _stats_ms(static["cpu"]),
        "static_step_wall_ms": _stats_ms(static["wall"]),
        "static_statuses": static["statuses"],
        "static_single_step_cpu_ms": _stats_ms(static_single["cpu"]),
        "static_single_step_wall_ms": _stats_ms(static_single["wall"]),
        "peers": peers,
        "speedup_vs_cvxpy_rebuilt_p50": peers["cvxpy_rebuilt_ms"]["p50"] / step["p50"],
        "speedup_vs_cvxpy_dpp_p50": peers["cvxpy_dpp_ms"]["p50"] / step["p50"],
        "speedup_batched_vs_single_cpu_p50": (float(np.median(single["cpu"]))
                                              / float(np.median(main["cpu"]))),
        "bench_wall_s": time.perf_counter() - t_start,
        "bench_cpu_s": time.process_time() - c_start,
    }
    print(json.dumps(report, indent=2))
    return 0
