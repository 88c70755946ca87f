"""From grid paths on the common clock to time-parametrised reference trajectories.

A whole mission is one (N, K, 3) array of *knots*: vehicle i is at ``knots[i, j]`` at time
``t0_s + j·tick_s``. Between knots every vehicle moves along the straight segment; how it moves
along it is the time parametrisation, and there are three:

- ``EXACT``: every segment is flown with the same *bang-bang* time scaling
  ``s(u) = 2u²`` (u ≤ ½), ``1 − 2(1 − u)²`` (u ≥ ½) — rest at each knot, constant acceleration
  ``+4Δ/tick²`` then ``−4Δ/tick²`` for a step Δ. All vehicles share one time scaling, so
  relative positions stay on the segments the planner checked and separation (and clearance)
  holds in continuous time exactly as planned. With :func:`tick_for` as the tick, every step of
  at most :func:`step_bound_m` stays within vmax (peak ``2|Δ|/tick``) and amax (``4|Δ|/tick²``)
  by construction; jerk is impulsive (acceleration jumps at knots and mid-ticks).
- ``SMOOTH``: Catmull-Rom velocities at the knots (continuous velocity, no stop at each knot),
  made monotone per axis (zero where an axis turns or holds, at most 3× the smaller adjacent
  step): each piece then stays inside the bounding box of its two knots — for a grid move the
  box the corner rule checked free, so static clearance holds by construction on planned grid
  moves (settle moves, and ROUNDED's off-grid knots, rely on the verifier).
  The curve leaves the checked segments by a few centimetres at corners, so it is only used when
  the verifier confirms separation, clearance *and* the vmax / amax limits (see
  :func:`gcs.global_planning.multi.mission.plan_mission`).
- ``ROUNDED``: the knots are first averaged with their neighbours (:func:`rounded_knots`), which
  cuts the grid's corners (lower accelerations), then SMOOTH; likewise only when verified.
  For both, the acceleration feed-forward is the curve's own (averaged across each knot, where
  it jumps).

Exact positions (spawn points, formation slots) are rarely cell centres: :func:`snap` picks, for
each, a nearby free cell such that the snapped cells obey the cell rule and the straight
"settle" moves between exact points and cells, flown simultaneously, keep the separation
(checked exactly in metres).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import Enum

import numpy as np

from gcs.errors import UserError
from gcs.global_planning.multi.cells import SQRT3, CellSeparation, MultiGrid, segment_conflict
from gcs.global_planning.multi.reservations import Cell
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory


class Parametrisation(Enum):
    EXACT = "exact"
    SMOOTH = "smooth"
    ROUNDED = "rounded"  # knots first averaged with their neighbours, then SMOOTH


ROUNDING_PASSES = 2
_EPS_U = 0.01  # EXACT: samples this fraction of a tick either side of each acceleration jump


def step_bound_m(resolution_m: float) -> float:
    """The longest step (m) any vehicle makes in one tick: a grid corner step, √3·resolution
    (settle and straight-line phases are split into steps no longer than this)."""
    return SQRT3 * resolution_m


def tick_for(resolution_m: float, vmax_m_s: float, amax_m_s2: float) -> float:
    """The shortest tick (s) in which the EXACT (bang-bang) parametrisation flies a step of
    :func:`step_bound_m` within vmax (peak speed ``2L/tick``) and amax (``4L/tick²``)."""
    for name, value in (("resolution_m", resolution_m), ("vmax_m_s", vmax_m_s),
                        ("amax_m_s2", amax_m_s2)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    step = step_bound_m(resolution_m)
    return max(2.0 * step / vmax_m_s, 2.0 * math.sqrt(step / amax_m_s2))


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
    if mode is Parametrisation.EXACT:
        return _bang_bang(t0_s, tick_s, k)
    if mode is Parametrisation.ROUNDED:
        k = rounded_knots(k)
    n, m, _ = k.shape
    t = t0_s + tick_s * np.arange(m)
    vel = np.zeros_like(k)
    acc = np.zeros_like(k)
    if m > 2:
        d_in, d_out = k[:, 1:-1] - k[:, :-2], k[:, 2:] - k[:, 1:-1]
        cr = (d_in + d_out) / (2 * tick_s)  # Catmull-Rom
        # Monotone per axis (Fritsch-Carlson): zero at an axis' turning point or hold, at most
        # 3× the smaller adjacent step, so each piece stays in its two knots' bounding box
        # (no overshoot below the ground at a landing, none past a corner's cells).
        cap = 3 * np.minimum(np.abs(d_in), np.abs(d_out)) / tick_s
        vel[:, 1:-1] = np.where(d_in * d_out > 0, np.clip(cr, -cap, cap), 0.0)
    if m > 1:
        # Feed-forward = the Hermite curve's own acceleration: its one-sided values at each
        # knot (it is linear in each piece), averaged where they differ.
        d = np.diff(k, axis=1)
        m0, m1 = tick_s * vel[:, :-1], tick_s * vel[:, 1:]
        start = (6 * d - 4 * m0 - 2 * m1) / tick_s**2
        end = (-6 * d + 2 * m0 + 4 * m1) / tick_s**2
        acc[:, 0], acc[:, -1] = start[:, 0], end[:, -1]
        acc[:, 1:-1] = 0.5 * (end[:, :-1] + start[:, 1:])
    return [Trajectory(t, k[i], vel[i], acc[i]) for i in range(n)]


def _bang_bang(t0_s: float, tick_s: float, k: np.ndarray) -> list[Trajectory]:
    """EXACT: per tick, samples at u = 0, ε, ½ − ε, ½, ½ + ε, 1 − ε (and the last knot).

    Every piece between samples is one of the two quadratics of the tick, which the Hermite
    interpolation of :class:`Trajectory` reproduces exactly from the sampled positions and
    velocities; the acceleration feed-forward (interpolated linearly) is the mean of the two
    sides at u = 0 and ½ and changes over ε·tick there."""
    n, m, _ = k.shape
    if m < 2:
        z = np.zeros((1, 3))
        return [Trajectory(np.array([t0_s]), k[i], z, z) for i in range(n)]
    step = np.diff(k, axis=1)  # (n, m - 1, 3)
    e = _EPS_U
    u = np.array([0.0, e, 0.5 - e, 0.5, 0.5 + e, 1.0 - e])
    s = np.where(u <= 0.5, 2 * u**2, 1 - 2 * (1 - u) ** 2)
    sd = np.where(u <= 0.5, 4 * u, 4 * (1 - u)) / tick_s
    sdd = np.array([0.0, 4, 4, 0, -4, -4]) / tick_s**2
    pos = k[:, :-1, None, :] + s[None, None, :, None] * step[:, :, None, :]
    vel = sd[None, None, :, None] * step[:, :, None, :]
    acc = sdd[None, None, :, None] * step[:, :, None, :]
    # At a knot the acceleration jumps from −4·Δ_prev to +4·Δ_next (over tick²): the mean.
    prev = np.concatenate([np.zeros((n, 1, 3)), step[:, :-1]], axis=1)
    acc[:, :, 0, :] = 2 * (step - prev) / tick_s**2
    times = t0_s + tick_s * (np.arange(m - 1)[:, None] + u[None, :])
    t = np.append(times.ravel(), t0_s + tick_s * (m - 1))
    end_acc = -2 * step[:, -1] / tick_s**2
    out = []
    for i in range(n):
        out.append(Trajectory(t, np.vstack([pos[i].reshape(-1, 3), k[i, -1]]),
                              np.vstack([vel[i].reshape(-1, 3), np.zeros(3)]),
                              np.vstack([acc[i].reshape(-1, 3), end_acc[i]])))
    return out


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
