"""Any-angle smoothing of grid paths by line-of-sight shortcutting (the paper's future work 1).

The seed paper notes that its A* paths have grid corners and are therefore sub-optimal. We
remove them by *string pulling* with the exact continuous validity checker:

1. drop collinear interior vertices (a grid path has many);
2. greedy shortcut: from the current anchor, jump to the farthest later vertex that it sees
   (``ValidityChecker.segments_valid``, proven against the exact primitives), repeat;
3. repeat ``rounds`` times on a densified copy (vertices every ``spacing_m`` along the path),
   so the corners can slide off the grid vertices towards the taut (shortest) path;
4. pull corners: move each interior vertex towards the chord of its neighbours as far as
   both new segments stay clear (bisection on the fraction), sweeping until it settles.

Every replacement is a straight segment between two points of the current path, so by the
triangle inequality the length never grows; every kept segment was proven clear, so the
clearance of the input is kept (re-verified at the end).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import replace

import numpy as np

from gcs.global_planning.astar import AStarPlanner
from gcs.global_planning.problem import (
    ParamSpec,
    PlanningProblem,
    PlanResult,
    drop_collinear,
    path_length_m,
)
from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import as_points


def shortcut(path_ned_m: np.ndarray, checker: ValidityChecker) -> np.ndarray:
    """One greedy pass: from each anchor, jump to the farthest vertex it sees."""
    p = as_points(path_ned_m)
    out = [0]
    i = 0
    while i < len(p) - 1:
        later = np.arange(i + 1, len(p))
        seen = checker.segments_valid(np.repeat(p[i:i + 1], len(later), axis=0), p[later])
        seen[0] = True  # the original segment: valid by the input's precondition
        i = int(later[np.flatnonzero(seen)[-1]])
        out.append(i)
    return p[out]


def densify(path_ned_m: np.ndarray, spacing_m: float,
            checker: ValidityChecker | None = None) -> np.ndarray:
    """The same polyline with extra vertices so no segment is longer than ``spacing_m``.

    With ``checker``, a segment whose pieces are not all accepted stays whole. A segment that
    corner pulling left touching the clearance boundary (margin ~0) can have pieces whose
    computed margin is a rounding error below 0; splitting it would hand the next round an
    "invalid" input segment (hypothesis found one: seed 654 of test_smoothing)."""
    p = as_points(path_ned_m)
    pieces = [p[:1]]
    for a, b in itertools.pairwise(p):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
        t = np.arange(1, n + 1)[:, None] / n
        split = a + t * (b - a)
        if checker is not None and n > 1:
            starts = np.vstack([a[None], split[:-1]])
            if not checker.segments_valid(starts, split).all():
                split = b[None]
        pieces.append(split)
    return np.vstack(pieces)


def pull_corners(path_ned_m: np.ndarray, checker: ValidityChecker, sweeps: int = 12,
                 steps: int = 8, settle_m: float = 1e-4) -> np.ndarray:
    """Elastic-band tightening: move each interior vertex v towards the chord a–b of its
    neighbours as far as a→v' and v'→b stay clear (bisection on the fraction). Odd and even
    vertices move in alternate half-sweeps, all of one parity at once (their moves are
    independent). ``|a − q| + |q − b|`` is convex along each move and least on the chord, so
    every accepted move shortens the path."""
    p = as_points(path_ned_m).copy()
    for _ in range(sweeps):
        before = path_length_m(p)
        for parity in (1, 0):
            k = np.arange(1, len(p) - 1)
            k = k[k % 2 == parity]
            if len(k) == 0:
                continue
            a, v, b = p[k - 1], p[k], p[k + 1]
            ab = b - a
            t = np.clip(np.einsum("ij,ij->i", v - a, ab)
                        / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0.0, 1.0)
            move = a + t[:, None] * ab - v
            busy = np.linalg.norm(move, axis=1) > 1e-6  # vertices already on the chord rest
            k, a, v, b, move = k[busy], a[busy], v[busy], b[busy], move[busy]
            if len(k) == 0:
                continue
            lo, hi = np.zeros(len(k)), np.ones(len(k))
            for step in range(steps + 1):
                mid = np.ones(len(k)) if step == 0 else 0.5 * (lo + hi)  # the full move first
                q = v + mid[:, None] * move
                both = checker.segments_valid(np.vstack([a, q]), np.vstack([q, b]))
                ok = both[:len(k)] & both[len(k):]
                lo = np.where(ok, mid, lo)
                hi = np.where(ok, hi, mid)
                if np.all(lo == hi):
                    break
            p[k] = v + lo[:, None] * move
        if before - path_length_m(p) < settle_m:
            break
    return drop_collinear(p)


def smooth_path(path_ned_m: np.ndarray, checker: ValidityChecker, rounds: int = 3,
                spacing_m: float = 0.25, sweeps: int = 12) -> np.ndarray:
    """Shortcut a valid (K, 3) path; the result is never longer and stays valid.

    Raises ValueError if the input path itself has a segment the checker does not accept.
    """
    p = as_points(path_ned_m)
    if len(p) >= 2:
        bad = np.flatnonzero(~checker.segments_valid(p[:-1], p[1:]))
        if len(bad):
            raise ValueError(f"smooth_path: input segment {int(bad[0])} "
                             f"{p[bad[0]].tolist()} → {p[bad[0] + 1].tolist()} is not clear")
    best = drop_collinear(p)
    best = shortcut(best, checker)
    for _ in range(rounds):
        candidate = pull_corners(densify(best, spacing_m, checker), checker, sweeps)
        candidate = shortcut(candidate, checker)
        gain = path_length_m(best) - path_length_m(candidate)
        if gain > 0 and checker.segments_valid(candidate[:-1], candidate[1:]).all():
            best = candidate
        if gain < 1e-3:
            break
    if len(best) >= 2 and not checker.segments_valid(best[:-1], best[1:]).all():
        raise AssertionError("smooth_path produced an invalid segment")  # pragma: no cover
    return best


class SmoothedAStarPlanner(AStarPlanner):
    """A* on the voxel grid followed by :func:`smooth_path` ("A*+smoothing" in Table I)."""

    name = "astar_smooth"
    PARAMS = (
        *AStarPlanner.PARAMS,
        ParamSpec("smooth_rounds", int, 3, (0, 20), "densify+shortcut refinement rounds"),
        ParamSpec("smooth_spacing_m", float, 0.25, (0.01, 10.0),
                  "vertex spacing (m) of the densified path in each refinement round"),
        ParamSpec("smooth_sweeps", int, 12, (0, 200),
                  "elastic-band corner-pulling sweeps per round (more: tauter, slower)"),
    )

    def solve(self, problem: PlanningProblem, seed: int = 0) -> PlanResult:
        raw = super().solve(problem, seed)
        if not raw.solved:
            return raw
        t0 = time.perf_counter()
        checker = ValidityChecker(problem.world, problem.clearance_m)
        path = smooth_path(raw.path_ned_m, checker, self.config["smooth_rounds"],
                           self.config["smooth_spacing_m"], self.config["smooth_sweeps"])
        t_smooth = time.perf_counter() - t0
        extra = dict(raw.stats.extra, smooth_s=t_smooth, grid_path_m=raw.cost_m)
        stats = replace(raw.stats, time_s=raw.stats.time_s + t_smooth, extra=extra)
        return PlanResult.success(raw.status, path, stats, raw.message)
