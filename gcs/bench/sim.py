"""`gcs bench sim`: cost of a physics step and a control step of sim_vehicle's VehicleBank.

Measures, in one run and on one core, the wall time of ``physics_step`` (one RK4 step of eq.10
with motor lag + ground contact) and ``control_step`` (the whole PID cascade + allocation) for
K = 1 (the single-vehicle numpy path, the peer) and batched K = 10, 100, 200 vehicles in flight.
Reports medians and p99 per call and per vehicle, the batching speed-up against K single banks
(ratio to the peer measured in the same run), and how many vehicles fit in real time at the
sim's default rates (500 Hz physics + 250 Hz control; --physics-hz, --control-hz) on one core,
derived from the measured per-step costs:
load(K) = physics_hz * t_physics(K) + control_hz * t_control(K) seconds of CPU per simulated
second; K fits when load(K) <= 1. JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from gcs.bench.stats import MEDIAN, percentiles
from gcs.errors import UserError
from sim_vehicle.core import (
    CONTROL_HZ_DEFAULT,
    PHYSICS_HZ_DEFAULT,
    BankError,
    Target,
    VehicleBank,
)
from sim_vehicle.params import load_airframe

SIZES = (1, 10, 100, 200)
MAX_CHECK_VEHICLES = 5000
MAX_CHECKS = 4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    parser.add_argument("--seconds", type=float, default=1.5,
                        help="wall-time budget per measured case [s] (default 1.5)")
    parser.add_argument("--physics-hz", type=float, default=PHYSICS_HZ_DEFAULT,
                        help=f"default {PHYSICS_HZ_DEFAULT:g}, the sim's own default")
    parser.add_argument("--control-hz", type=float, default=CONTROL_HZ_DEFAULT,
                        help=f"default {CONTROL_HZ_DEFAULT:g}, the sim's own default")


def _flying_bank(count: int, physics_hz: float, control_hz: float) -> VehicleBank:
    """K vehicles on a grid, armed, climbing to 5 m and moving (so no one rests on the ground)."""
    params = load_airframe()
    side = int(np.ceil(np.sqrt(count)))
    home = np.array([[3.0 * (i % side), 3.0 * (i // side), 0.0] for i in range(count)])
    bank = VehicleBank(params, home, physics_hz=physics_hz, control_hz=control_hz)
    for i in range(count):
        bank.set_armed(i, True)
        bank.set_target(i, Target(pos_ned_m=home[i] + np.array([2.0, 1.0, -5.0])))
    bank.step(1.0)
    return bank


def _time_calls(fn, budget_s: float, max_calls: int = 20000) -> np.ndarray:
    """Per-call wall times [s] of fn() for about budget_s seconds (after a short warm-up)."""
    for _ in range(20):
        fn()
    samples = []
    end = time.perf_counter() + budget_s
    while len(samples) < max_calls and (len(samples) < 50 or time.perf_counter() < end):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    return np.array(samples, dtype=float) * 1e-9


def _stats_us(samples_s: np.ndarray, count: int) -> dict[str, float]:
    """Call times in seconds summarised in microseconds, per call and per vehicle (÷ count)."""
    us = percentiles(samples_s, {"median_us": MEDIAN, "p99_us": 99}, scale=1e6,
                     count_key="samples")
    # np.round, not round(): NumPy's rounding is what these keys always had (it differs from
    # Python's correctly rounded round() on some half-way values, e.g. 2.675 -> 2.68).
    return {
        "median_us": float(np.round(us["median_us"], 2)),
        "p99_us": float(np.round(us["p99_us"], 2)),
        "per_vehicle_median_us": float(np.round(us["median_us"] / count, 3)),
        "samples": us["samples"],
    }


def _measure_case(k: int, budget_s: float, physics_hz: float, control_hz: float) -> dict:
    bank = _flying_bank(k, physics_hz, control_hz)
    dt = 1.0 / physics_hz
    phys = _time_calls(lambda: bank.physics_step(dt), budget_s / 2)
    ctrl = _time_calls(bank.control_step, budget_s / 2)
    if bank.landed().any():
        raise RuntimeError(f"K={k}: benchmark vehicles must be flying, some are landed")
    load = physics_hz * np.median(phys) + control_hz * np.median(ctrl)
    load_p99 = physics_hz * np.percentile(phys, 99) + control_hz * np.percentile(ctrl, 99)
    return {
        "vehicles": k,
        "physics_step": _stats_us(phys, k),
        "control_step": _stats_us(ctrl, k),
        "cpu_load_per_sim_second": round(float(load), 4),
        "cpu_load_per_sim_second_at_p99": round(float(load_p99), 4),
        "fits_real_time_one_core": bool(load <= 1.0),
    }


def measure(budget_s: float, physics_hz: float, control_hz: float) -> dict:
    """Run all cases; returns the JSON-ready report."""
    cases = {k: _measure_case(k, budget_s, physics_hz, control_hz) for k in SIZES}
    single = cases[1]["cpu_load_per_sim_second"]
    for k, case in cases.items():
        case["speedup_vs_k_single_banks"] = round(single * k / case["cpu_load_per_sim_second"], 2)
    # Linear model load(K) = a + b K through the two largest batches -> capacity of one core.
    k_lo, k_hi = SIZES[-2], SIZES[-1]
    l_lo, l_hi = (cases[k]["cpu_load_per_sim_second"] for k in (k_lo, k_hi))
    slope = (l_hi - l_lo) / (k_hi - k_lo)
    intercept = l_lo - slope * k_lo
    batched_capacity = int((1.0 - intercept) / slope) if slope > 0 else None
    single_capacity = int(1.0 / single)
    # Check the extrapolation by measuring a bank of that size; rescale K by the measured load
    # until a bank keeps up with at most 10 % to spare.
    checks = []
    k_try = None if batched_capacity is None else min(batched_capacity, MAX_CHECK_VEHICLES)
    while k_try is not None and len(checks) < MAX_CHECKS:
        case = _measure_case(k_try, budget_s, physics_hz, control_hz)
        checks.append(case)
        load = case["cpu_load_per_sim_second"]
        if 0.9 <= load <= 1.0:
            break
        k_try = min(max(1, int(0.97 * k_try / load)), MAX_CHECK_VEHICLES)
    fitting = [c["vehicles"] for c in checks if c["fits_real_time_one_core"]]
    measured_capacity = max(fitting) if fitting else None
    return {
        "bench": "sim",
        "physics_hz": physics_hz,
        "control_hz": control_hz,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "cases": [cases[k] for k in SIZES],
        "peer": "K=1 VehicleBank (single-vehicle numpy path), same run",
        "capacity": {
            "definition": "vehicles whose physics+control keep up with real time on one core: "
                          "load(K) = physics_hz*median t_physics + control_hz*median t_control "
                          f"<= 1; extrapolated linearly through K={k_lo} and K={k_hi}, then "
                          "measured at that K (rescaled by the measured load until "
                          "0.9 <= load <= 1); "
                          "two cores = two such processes",
            "batched_one_core_extrapolated": batched_capacity,
            "batched_one_core_measured": measured_capacity,
            "batched_two_cores": None if measured_capacity is None else 2 * measured_capacity,
            "single_vehicle_banks_one_core": single_capacity,
            "ratio_batched_to_single": (None if measured_capacity is None
                                        else round(measured_capacity / max(single_capacity, 1),
                                                   2)),
            "target": f">= 100 vehicles at {physics_hz:g} Hz physics on 2 cores with batching",
            "target_met": measured_capacity is not None and 2 * measured_capacity >= 100,
            "checks": checks,
        },
    }


def run(args: argparse.Namespace) -> int:
    if not 0.05 <= args.seconds <= 60.0:
        raise UserError(f"--seconds {args.seconds}: must be in [0.05, 60]")
    t0 = time.perf_counter()
    try:
        report = measure(args.seconds, args.physics_hz, args.control_hz)
    except BankError as exc:
        raise UserError(f"--physics-hz/--control-hz: {exc}") from exc
    report["bench_wall_s"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(report, indent=2))
    return 0
