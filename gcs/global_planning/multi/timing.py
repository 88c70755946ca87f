"""From grid paths on the common clock to time-parametrised reference trajectories.

A whole mission is one (N, K, 3) array of *knots*: vehicle i is at ``knots[i, j]`` at time
``t0_s + j·tick_s``. Between knots every vehicle moves along the straight segment; how it moves
along it is the time parametrisation, and there are two:

- ``EXACT``: every segment is flown with the same cubic ease ``σ(u) = 3u² − 2u³`` (zero velocity
  at each knot). All vehicles then share one time scaling, so relative positions stay on the
  segments the planner checked and separation holds in continuous time exactly as planned.
- ``SMOOTH``: Catmull-Rom velocities at the knots (continuous velocity, no stop at each knot).
  The curve leaves the checked segments by a few centimetres at corners, so it is only used when
  the verifier confirms it (see :func:`gcs.global_planning.multi.mission.plan_mission`).
- ``ROUNDED``: the knots are first averaged with their neighbours (:func:`rounded_knots`), which
  cuts the grid's corners (lower accelerations), then SMOOTH; likewise only when verified.

Exact positions (spawn points, formation slots) are rarely cell centres: :func:`snap` picks, for
each, a nearby free cell such that the snapped cells obey the cell rule and the straight
"settle" moves between exact points and cells, flown simultaneously in one tick, keep the
separation (checked exactly in metres).
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum

import numpy as np

from gcs.errors import UserError
from gcs.global_planning.multi.cells import CellSeparation, MultiGrid, segment_conflict
from gcs.global_planning.multi.reservations import Cell
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory


class Parametrisation(Enum):
    EXACT = "exact"
    SMOOTH = "smooth"
    ROUNDED = "rounded"  # knots first averaged with their neighbours, then SMOOTH


ROUNDING_PASSES = 2


def rounded_knots(knots_ned_m: np.ndarray, passes: int = ROUNDING_PASSES) -> np.ndarray:
    """Knots filtered ``passes`` times with (1, 2, 1)/4 along time (first and last fixed):
    grid corners are cut, holds (repeated knots) stay where they are."""
    k = np.asarray(knots_ned_m, float).copy()
    for _ in range(passes):
        if k.shape[1] > 2:
            k[:, 1:-1] = 0.25 * k[:, :-2] + 0.5 * k[:, 1:-1] + 0.25 * k[:, 2:]
    return k


class SnapError(UserError, ValueError):
    """A point with no usable grid cell nearby (names the point)."""


def settle_conflict(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray,
                    spec: SeparationSpec) -> bool:
    """Do two vehicles flying a0→a1 and b0→b1 (NED m) over the same interval lose separation?"""
    d0 = np.asarray(b0, float) - np.asarray(a0, float)
    delta = (np.asarray(b1, float) - np.asarray(b0, float)) - (np.asarray(a1, float) - a0)
    return bool(segment_conflict(d0, delta, spec.horizontal_m, spec.vertical_m)[0])


def snap(grid: MultiGrid, sep: CellSeparation, points_ned_m: np.ndarray, what: str,
         reach: int = 1) -> list[Cell]:
    """A free cell for every point: the nearest of the cells within ``reach`` of the point's
    nearest cell that keeps the cell rule and the settle moves separated (greedy, in order)."""
    pts = np.asarray(points_ned_m, float)
    chosen: list[Cell] = []
    centres: list[np.ndarray] = []
    rng = range(-reach, reach + 1)
    for i, p in enumerate(pts):
        base = grid.cell_of(p)
        cands = [(base[0] + a, base[1] + b, base[2] + c) for a in rng for b in rng for c in rng]
        cands = [c for c in cands if grid.free(c)]
        cands.sort(key=lambda c: (float(np.sum((grid.centre(c) - p) ** 2)), c))
        for c in cands:
            cc = grid.centre(c)
            if any(sep.conflict((o[0] - c[0], o[1] - c[1], o[2] - c[2]), (0, 0, 0))
                   for o in chosen):
                continue
            if any(settle_conflict(p, cc, pts[j], centres[j], sep.spec) for j in range(i)):
                continue
            chosen.append(c)
            centres.append(cc)
            break
        else:
            raise SnapError(f"{what} {i} at {np.round(p, 3).tolist()} m: no free grid cell "
                            f"within {reach} cells keeps the separation from the others")
    return chosen


def trajectories(t0_s: float, tick_s: float, knots_ned_m: np.ndarray,
                 mode: Parametrisation = Parametrisation.EXACT) -> list[Trajectory]:
    """One :class:`Trajectory` per vehicle from (N, K, 3) knots at ``t0_s + j·tick_s``."""
    k = np.asarray(knots_ned_m, float)
    if mode is Parametrisation.ROUNDED:
        k = rounded_knots(k)
    n, m, _ = k.shape
    t = t0_s + tick_s * np.arange(m)
    vel = np.zeros_like(k)
    if mode is not Parametrisation.EXACT and m > 2:
        vel[:, 1:-1] = (k[:, 2:] - k[:, :-2]) / (2 * tick_s)
        acc = np.zeros_like(k)
        acc[:, 1:-1] = (vel[:, 2:] - vel[:, :-2]) / (2 * tick_s)
    else:
        step = np.diff(k, axis=1)
        acc = np.zeros_like(k)
        # Mean of the one-sided second derivatives of the eased segments at each knot.
        acc[:, 1:-1] = 3 * (step[:, 1:] - step[:, :-1]) / tick_s**2
    return [Trajectory(t, k[i], vel[i], acc[i]) for i in range(n)]


def path_knots(grid: MultiGrid, paths: Sequence[Sequence[Cell]], span: int | None = None
               ) -> np.ndarray:
    """(N, span + 1, 3) cell centres (m) of grid paths that all start at tick 0, each held at
    its last cell up to ``span`` ticks (default: the longest path)."""
    longest = max(len(p) for p in paths) - 1
    span = longest if span is None else span
    if span < longest:
        raise ValueError(f"span {span} is shorter than the longest path ({longest} ticks)")
    cells = np.empty((len(paths), span + 1, 3), np.int64)
    for i, p in enumerate(paths):
        c = np.asarray(p, np.int64).reshape(-1, 3)
        cells[i, :len(c)] = c
        cells[i, len(c):] = c[-1]
    return grid.centres(cells.reshape(-1, 3)).reshape(cells.shape)


def line_knots(a_ned_m: np.ndarray, b_ned_m: np.ndarray, max_step_m: float) -> np.ndarray:
    """(N, J, 3) knots moving every vehicle from a to b in equal steps, the same count J − 1
    for all, none longer than ``max_step_m`` (J ≥ 2)."""
    a, b = np.asarray(a_ned_m, float), np.asarray(b_ned_m, float)
    dist = float(np.linalg.norm(b - a, axis=1).max()) if len(a) else 0.0
    steps = max(1, int(np.ceil(dist / max_step_m - 1e-9)))
    s = np.linspace(0.0, 1.0, steps + 1)
    return a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]
