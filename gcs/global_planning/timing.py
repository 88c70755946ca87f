"""Time parametrisation: a polyline path becomes a reference trajectory r(t) within vmax, amax.

Method: *linear segments with parabolic blends* in 3D, with a per-corner speed limit and a
trapezoidal speed profile on the straight parts.

- Corner ``k`` (vertex ``p_k``, unit directions ``u_in``, ``u_out``, ``w = |u_out − u_in|``)
  is replaced by a parabolic blend that starts ``d_k`` before the vertex on the incoming
  segment and ends ``d_k`` after it on the outgoing one. It is the quadratic Bézier curve with
  control points ``p_k − d_k·u_in, p_k, p_k + d_k·u_out``, flown at constant acceleration
  ``a = v_k·(u_out − u_in)/T`` for ``T = 2·d_k / v_k``. It passes the vertex at distance
  ``d_k·w/4``, so ``d_k = min(half of each adjacent segment, 4·corner_tolerance_m / w)``
  keeps the trajectory within ``corner_tolerance_m`` of the path. Its acceleration magnitude
  ``v_k²·w/(2·d_k)`` stays ≤ amax for ``v_k = min(vmax, √(2·d_k·amax / w))``.
- With a ``checker``, each blend is verified against the exact primitives (samples with the
  chord deviation added to the clearance); a blend that fails is halved, down to a stop at the
  vertex (``d_k = 0``, exactly on the path, which the caller guarantees is clear).
- Straight parts go from one blend speed to the next with a trapezoidal profile (|a| = amax,
  cruise at ≤ vmax); a forward/backward pass lowers corner speeds that cannot be reached or
  shed within a straight part. The trajectory starts and ends at rest.

Guarantees: speed ≤ vmax and |acceleration| ≤ amax everywhere (acceleration is piecewise
constant, so jerk is *not* limited); position within corner_tolerance_m of the path, exactly
on it along the straight parts; velocity continuous. The result is sampled every ``dt_s`` and
at every piece boundary into a :class:`gcs.model.trajectory.Trajectory`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.global_planning.problem import drop_collinear
from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import as_points
from gcs.model.trajectory import Trajectory

_BLEND_SAMPLES = 17  # samples per blend when verifying it against the primitives
_MAX_HALVINGS = 10  # then the blend collapses to a stop at the vertex


@dataclass(frozen=True)
class _Piece:
    """Constant-acceleration motion: p(τ) = p0 + v0·τ + ½·a·τ² for τ in [0, duration]."""

    t0_s: float
    duration_s: float
    p0: np.ndarray
    v0: np.ndarray
    a: np.ndarray


def _check_positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"time parametrisation {name} must be a finite number > 0, got {value!r}")
    return v


def _blend_clear(checker: ValidityChecker, p: np.ndarray, u_in: np.ndarray,
                 u_out: np.ndarray, d: float) -> bool:
    s = np.linspace(0.0, 1.0, _BLEND_SAMPLES)[:, None]
    c0, c1, c2 = p - d * u_in, p, p + d * u_out
    curve = (1 - s) ** 2 * c0 + 2 * s * (1 - s) * c1 + s**2 * c2
    # Chord-to-curve deviation of a quadratic Bézier: |B''|·Δs²/8 with |B''| = 2·d·w.
    dev = 2 * d * np.linalg.norm(u_out - u_in) / (8 * (_BLEND_SAMPLES - 1) ** 2)
    strict = ValidityChecker(checker.world, checker.clearance_m + dev, checker.tol_m)
    return bool(strict.segments_valid(curve[:-1], curve[1:]).all())


def _trapezoid(t0: float, start: np.ndarray, u: np.ndarray, length: float, v0: float,
               v1: float, vmax: float, amax: float) -> list[_Piece]:
    """Accelerate / cruise / decelerate along ``u`` over ``length`` from v0 to v1 (m/s)."""
    vp = min(vmax, math.sqrt(max(amax * length + 0.5 * (v0 * v0 + v1 * v1), 0.0)))
    vp = max(vp, v0, v1)
    s_acc = (vp * vp - v0 * v0) / (2 * amax)
    s_dec = (vp * vp - v1 * v1) / (2 * amax)
    s_cru = max(length - s_acc - s_dec, 0.0)
    phases = [((vp - v0) / amax, v0, amax), (s_cru / vp if vp > 0 else 0.0, vp, 0.0),
              ((vp - v1) / amax, vp, -amax)]
    out, t, pos = [], t0, start
    for dur, v, acc in phases:
        if dur <= 1e-12:
            continue
        out.append(_Piece(t, dur, pos, v * u, acc * u))
        pos = pos + u * (v * dur + 0.5 * acc * dur * dur)
        t += dur
    return out


def time_parametrize(path_ned_m: np.ndarray, vmax_m_s: float, amax_m_s2: float, *,
                     corner_tolerance_m: float = 0.1, dt_s: float = 0.05, t0_s: float = 0.0,
                     checker: ValidityChecker | None = None) -> Trajectory:
    """Reference trajectory along a (K, 3) NED path (m) from rest to rest; see the module doc."""
    vmax = _check_positive("vmax_m_s", vmax_m_s)
    amax = _check_positive("amax_m_s2", amax_m_s2)
    tol = _check_positive("corner_tolerance_m", corner_tolerance_m)
    dt = _check_positive("dt_s", dt_s)
    p = drop_collinear(as_points(path_ned_m))
    if len(p) < 2:
        return Trajectory.hold(t0_s, p[0], duration_s=dt)
    seg = np.diff(p, axis=0)
    length = np.linalg.norm(seg, axis=1)
    u = seg / length[:, None]
    n_corners = len(p) - 2
    d = np.zeros(n_corners)
    w = np.linalg.norm(u[1:] - u[:-1], axis=1)
    for k in range(n_corners):
        d[k] = min(0.5 * length[k], 0.5 * length[k + 1], 4.0 * tol / w[k])
        if checker is not None:
            for _ in range(_MAX_HALVINGS):
                if _blend_clear(checker, p[k + 1], u[k], u[k + 1], d[k]):
                    break
                d[k] *= 0.5
            else:
                d[k] = 0.0
    v_corner = np.minimum(vmax, np.sqrt(2.0 * d * amax / w))
    # Speeds at the straight parts' ends: rest, corner speeds, rest.
    v = np.concatenate([[0.0], v_corner, [0.0]])
    d_ext = np.concatenate([[0.0], d, [0.0]])
    straight = length - d_ext[:-1] - d_ext[1:]
    for k in range(len(straight)):  # forward: reachable from the previous speed
        v[k + 1] = min(v[k + 1], math.sqrt(v[k] ** 2 + 2 * amax * straight[k]))
    for k in reversed(range(len(straight))):  # backward: can still slow down in time
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2 * amax * straight[k]))
    pieces: list[_Piece] = []
    t = t0_s
    for k in range(len(straight)):
        start = p[k] + d_ext[k] * u[k]
        pieces += _trapezoid(t, start, u[k], float(straight[k]), float(v[k]), float(v[k + 1]),
                             vmax, amax)
        t = pieces[-1].t0_s + pieces[-1].duration_s if pieces else t
        if k < n_corners and d[k] > 0 and v[k + 1] > 0:
            dur = 2.0 * d[k] / v[k + 1]
            acc = v[k + 1] * (u[k + 1] - u[k]) / dur
            pieces.append(_Piece(t, dur, p[k + 1] - d[k] * u[k], v[k + 1] * u[k], acc))
            t += dur
    return _sample(pieces, dt, p[-1])


def _sample(pieces: list[_Piece], dt: float, end: np.ndarray) -> Trajectory:
    t_start = pieces[0].t0_s
    t_end = pieces[-1].t0_s + pieces[-1].duration_s
    bounds = np.array([pc.t0_s for pc in pieces] + [t_end])
    times = np.union1d(np.arange(t_start, t_end, dt), bounds)
    times = times[np.concatenate([[True], np.diff(times) > 1e-6])]
    times[-1] = t_end
    k = np.clip(np.searchsorted(bounds, times, side="right") - 1, 0, len(pieces) - 1)
    tau = (times - bounds[k])[:, None]
    p0 = np.array([pc.p0 for pc in pieces])[k]
    v0 = np.array([pc.v0 for pc in pieces])[k]
    a = np.array([pc.a for pc in pieces])[k]
    pos = p0 + v0 * tau + 0.5 * a * tau**2
    vel = v0 + a * tau
    acc = a.copy()
    pos[-1], vel[-1], acc[-1] = end, 0.0, 0.0  # rest at the goal (removes rounding)
    return Trajectory(times, pos, vel, acc)
