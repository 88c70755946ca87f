"""``gcs bench barrier``: the safety filter's cost (gcs/safety/barrier.py) for 27 and 100
vehicles, against an interior-point peer solving the same QP in the same run.

Each case flies a closed loop of double integrators (20 Hz, the supervisor's rate) from
a jittered 2 m grid, levels 2.5 m apart (3 × 3 × 3 for 27; every pair's h ≥ 0), each
vehicle's nominal command a PD pull (2 /s², 2 /s, within the 3 m/s² box) to another vehicle's
start, so paths cross and rows bind. Per step the whole filter is timed (row construction,
pair selection, OSQP setup + solve); the peer, Clarabel, gets the rows the filter built and
solves the same QP (cost Σ‖u − u_nom‖², those rows, the box), timed setup + solve. Reported:
p50/p99 of both,
their ratio (filter / peer, p50), rows per QP, statuses, and the largest difference between
the two answers. JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import scipy.sparse as sp

from gcs.bench.stats import P50_P99, percentiles
from gcs.config.loader import default_separation
from gcs.errors import UserError
from gcs.model.separation import SeparationSpec
from gcs.safety.barrier import BarrierParams, BarrierResult, FilterStatus, filter_accelerations

PERIOD_S = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only format)")
    parser.add_argument("--steps", type=int, default=60, help="closed-loop steps per case")
    parser.add_argument("--sizes", default="27,100", help="vehicle counts, comma separated")
    parser.add_argument("--seed", type=int, default=1)


def _clarabel_solve(res: BarrierResult, a_max: float) -> tuple[float, np.ndarray | None]:
    """Seconds for Clarabel's setup + solve of the filter's QP, and its answer (N, 3)."""
    import clarabel  # the peer; a test extra, imported only here

    involved = np.flatnonzero(res.involved)
    m = 3 * len(involved)
    slot = np.full(len(res.u_ned_m_s2), -1)
    slot[involved] = np.arange(len(involved))
    k = len(res.pair_i)
    t0 = time.perf_counter()
    rows = np.repeat(np.arange(k), 6)
    xyz = np.arange(3)
    cols = np.concatenate([3 * slot[res.pair_i][:, None] + xyz,
                           3 * slot[res.pair_j][:, None] + xyz], axis=1).ravel()
    vals = np.concatenate([-res.normal, res.normal], axis=1).ravel()  # −nᵀΔu + s = −b
    eye = sp.identity(m, format="csc")
    a_mat = sp.vstack([sp.csc_matrix((vals, (rows, cols)), shape=(k, m)), eye, -eye],
                      format="csc")
    rhs = np.concatenate([-res.bound_m_s2, np.full(2 * m, a_max)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(2.0 * eye, -2.0 * res.u_nom_ned_m_s2[involved].ravel(),
                                    a_mat, rhs, [clarabel.NonnegativeConeT(len(rhs))], settings)
    sol = solver.solve()
    elapsed = time.perf_counter() - t0
    if str(sol.status) != "Solved":
        return elapsed, None
    u = res.u_nom_ned_m_s2.copy()
    u[involved] = np.array(sol.x).reshape(-1, 3)
    return elapsed, u


def _start(count: int, spec: SeparationSpec, params: BarrierParams,
           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grid 2 m apart horizontally, 2.5 m between its levels (3 × 3 × 3 for 27), each cell
    jittered by ±0.2 m; speeds ≤ 1 m/s per axis, redrawn 20 % slower until every pair has
    h ≥ 0; each
    vehicle's goal another vehicle's start (so paths cross)."""
    side = int(np.ceil(count ** (1.0 / 3.0)))
    cells = np.array([(k % side, (k // side) % side, k // side**2) for k in range(count)], float)
    pos = np.array([2.0, 2.0, 2.5]) * cells + rng.uniform(-0.2, 0.2, (count, 3))
    pos[:, 2] -= 4.0
    speed = 1.0
    for _ in range(60):
        vel = rng.uniform(-speed, speed, (count, 3))
        res = filter_accelerations(pos, vel, np.zeros((count, 3)), spec, params)
        if res.h_m_s.size == 0 or np.min(res.h_m_s) >= 0.0:
            return pos, vel, pos[rng.permutation(count)]
        speed *= 0.8
    raise UserError(f"bench barrier: no start with h ≥ 0 for {count} vehicles")


def _case(count: int, steps: int, rng: np.random.Generator) -> dict:
    spec, params = default_separation(), BarrierParams()
    pos, vel, goal = _start(count, spec, params, rng)
    ours, peer, rows, diffs = [], [], [], []
    statuses: dict[str, int] = {}
    worst = np.inf
    for _ in range(steps):
        u_nom = np.clip(2.0 * (goal - pos) - 2.0 * vel, -params.a_max_m_s2, params.a_max_m_s2)
        t0 = time.perf_counter()
        res = filter_accelerations(pos, vel, u_nom, spec, params, period_s=PERIOD_S)
        ours.append(time.perf_counter() - t0)
        statuses[res.status.value] = statuses.get(res.status.value, 0) + 1
        if res.status is FilterStatus.FILTERED:
            rows.append(len(res.pair_i))
            elapsed, u_peer = _clarabel_solve(res, params.a_max_m_s2)
            peer.append(elapsed)
            if u_peer is not None:
                diffs.append(float(np.max(np.abs(u_peer - res.u_ned_m_s2))))
        u = res.u_ned_m_s2
        pos = pos + vel * PERIOD_S + 0.5 * u * PERIOD_S**2
        vel = vel + u * PERIOD_S
        worst = min(worst, spec.pairwise_min_ratio(pos)[0])
    ms = {"scale": 1e3, "ndigits": 3}
    out = {"vehicles": count, "steps": steps, "statuses": statuses,
           "filter_ms": percentiles(ours, P50_P99, **ms),
           "rows_per_qp": percentiles(rows, {"p50": 50, "max": "max"}, ndigits=1)
           if rows else None,
           "min_ratio_at_steps": round(float(worst), 4)}
    if peer:
        out["clarabel_same_qp_ms"] = percentiles(peer, P50_P99, **ms)
        out["ratio_filter_to_clarabel_p50"] = round(
            float(np.median(ours)) / float(np.median(peer)), 3)
        out["max_answer_diff_m_s2"] = round(max(diffs), 6) if diffs else None
    return out


def run(args: argparse.Namespace) -> int:
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError as exc:
        raise UserError(f"--sizes {args.sizes!r}: comma-separated integers expected") from exc
    if any(s < 2 for s in sizes) or args.steps < 1:
        raise UserError("--sizes must be ≥ 2 vehicles each and --steps ≥ 1")
    rng = np.random.default_rng(args.seed)
    result = {"bench": "barrier", "python": platform.python_version(),
              "cases": [_case(n, args.steps, rng) for n in sizes]}
    print(json.dumps(result, indent=2))
    return 0
