"""Independent check of a multi-vehicle plan: sample every trajectory densely, measure.

Reports the minimum pairwise separation in the separation spec's metric
(:meth:`SeparationSpec.offset_ratio`, ≥ 1 means separated), the minimum clearance of
any vehicle centre from the static obstacles (exact primitives) and from the moving obstacles at
their position at the sample time, and every offending pair / vehicle with its worst time.
Between samples the metric can change at most by ``lipschitz · dt/2``
(:meth:`SeparationSpec.ratio_rate_bound` of the sampled speeds), reported as
``min_ratio_lower_bound``. Per vehicle it also reports the maxima of the flown curve (speed,
acceleration, jerk; :func:`motion_limits`) and, given vmax / amax, which vehicles exceed them.
It uses only :mod:`gcs.model`, not the planner.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import World


@dataclass(frozen=True)
class PairConflict:
    """Vehicles ``i`` < ``j`` closer than the spec; worst ``ratio`` at ``t_s``."""

    i: int
    j: int
    t_s: float
    ratio: float


@dataclass(frozen=True)
class ClearanceViolation:
    """Vehicle ``vehicle`` within ``clearance_m`` of obstacle ``obstacle`` at ``t_s``."""

    vehicle: int
    obstacle: str
    t_s: float
    clearance_m: float


@dataclass(frozen=True)
class MotionLimits:
    """Per vehicle, maxima of the curve it flies: the Hermite position curve of its
    :class:`Trajectory` (what ``positions_at`` and ``sample`` return), piece by piece.

    ``max_acc_m_s2`` is exact (the curve's acceleration is linear in each piece, so extreme at
    its ends); ``max_speed_m_s`` is an upper bound: the maximum over 65 points per piece plus
    ``|acc|·piece/128`` (what speed can gain between two points); ``max_jerk_m_s3`` is the
    largest (constant) jerk inside a piece and ``max_acc_jump_m_s2`` the largest jump of the
    acceleration at a sample between pieces (an impulse of jerk). ``max_acc_feedforward_m_s2``
    is the largest acceleration sample sent as feed-forward. ``vmax_m_s`` / ``amax_m_s2`` are the
    limits checked (None: not checked)."""

    max_speed_m_s: tuple[float, ...]
    max_acc_m_s2: tuple[float, ...]
    max_acc_feedforward_m_s2: tuple[float, ...]
    max_jerk_m_s3: tuple[float, ...]
    max_acc_jump_m_s2: tuple[float, ...]
    vmax_m_s: float | None = None
    amax_m_s2: float | None = None
    rel_tolerance: float = 1e-9

    @property
    def violations(self) -> tuple[int, ...]:
        """Vehicles whose speed exceeds vmax or whose acceleration (curve or feed-forward)
        exceeds amax."""
        tol = 1.0 + self.rel_tolerance
        bad = set()
        for v in range(len(self.max_speed_m_s)):
            if self.vmax_m_s is not None and self.max_speed_m_s[v] > self.vmax_m_s * tol:
                bad.add(v)
            if self.amax_m_s2 is not None and max(
                    self.max_acc_m_s2[v], self.max_acc_feedforward_m_s2[v]) > self.amax_m_s2 * tol:
                bad.add(v)
        return tuple(sorted(bad))

    def summary(self) -> dict:
        return {
            "vmax_m_s": self.vmax_m_s, "amax_m_s2": self.amax_m_s2,
            "limit_violation_vehicles": list(self.violations),
            "max_speed_m_s": max(self.max_speed_m_s),
            "max_acc_m_s2": max(self.max_acc_m_s2),
            "max_acc_feedforward_m_s2": max(self.max_acc_feedforward_m_s2),
            "max_jerk_m_s3": max(self.max_jerk_m_s3),
            "max_acc_jump_m_s2": max(self.max_acc_jump_m_s2),
            "per_vehicle": {
                "max_speed_m_s": list(self.max_speed_m_s),
                "max_acc_m_s2": list(self.max_acc_m_s2),
                "max_jerk_m_s3": list(self.max_jerk_m_s3),
                "max_acc_jump_m_s2": list(self.max_acc_jump_m_s2)},
        }


_SPEED_POINTS = 65


def _curve_maxima(t: Trajectory) -> tuple[float, float, float, float, float]:
    """(speed, acceleration, feed-forward acceleration, jerk, acceleration jump) maxima."""
    ff = float(np.linalg.norm(t.acc_ned_m_s2, axis=1).max())
    if len(t.t_s) < 2:
        return 0.0, 0.0, ff, 0.0, 0.0
    h = np.diff(t.t_s)[:, None]
    p0, p1 = t.pos_ned_m[:-1], t.pos_ned_m[1:]
    m0, m1 = h * t.vel_ned_m_s[:-1], h * t.vel_ned_m_s[1:]
    # p(u) = p0 + m0·u + a2·u² + a3·u³ on each piece (u ∈ [0, 1], t = t_k + u·h).
    a2 = 3 * (p1 - p0) - 2 * m0 - m1
    a3 = 2 * (p0 - p1) + m0 + m1
    acc0 = 2 * a2 / h**2
    acc1 = (2 * a2 + 6 * a3) / h**2
    acc = max(float(np.linalg.norm(acc0, axis=1).max()), float(np.linalg.norm(acc1, axis=1).max()))
    jerk = float(np.linalg.norm(6 * a3 / h**3, axis=1).max())
    jump = float(np.linalg.norm(acc0[1:] - acc1[:-1], axis=1).max()) if len(h) > 1 else 0.0
    u = np.linspace(0.0, 1.0, _SPEED_POINTS)[None, :, None]
    vel = (m0[:, None] + 2 * a2[:, None] * u + 3 * a3[:, None] * u**2) / h[:, None]
    # Between two of the points speed can rise by at most |acc|·(spacing/2): an upper bound.
    acc_piece = np.maximum(np.linalg.norm(acc0, axis=1), np.linalg.norm(acc1, axis=1))
    slack = acc_piece * h[:, 0] / (2 * (_SPEED_POINTS - 1))
    speed = float((np.linalg.norm(vel, axis=2).max(axis=1) + slack).max())
    return speed, acc, ff, jerk, jump


def motion_limits(trajs: Sequence[Trajectory], vmax_m_s: float | None = None,
                  amax_m_s2: float | None = None) -> MotionLimits:
    """Speed / acceleration / jerk maxima of every trajectory (see :class:`MotionLimits`)."""
    cols = list(zip(*(_curve_maxima(t) for t in trajs), strict=True))
    return MotionLimits(*(tuple(c) for c in cols), vmax_m_s=vmax_m_s, amax_m_s2=amax_m_s2)


@dataclass(frozen=True)
class Verification:
    min_ratio: float
    min_ratio_pair: tuple[int, int]
    min_ratio_t_s: float
    min_ratio_lower_bound: float
    min_static_clearance_m: float
    min_moving_clearance_m: float
    required_clearance_m: float
    conflicts: tuple[PairConflict, ...]
    clearance_violations: tuple[ClearanceViolation, ...]
    out_of_bounds: tuple[int, ...]
    sample_dt_s: float
    n_samples: int
    tolerance: float = 1e-9
    limits: MotionLimits | None = None

    @property
    def min_clearance_m(self) -> float:
        return min(self.min_static_clearance_m, self.min_moving_clearance_m)

    @property
    def ok(self) -> bool:
        return (not self.conflicts and not self.clearance_violations
                and not self.out_of_bounds and self.min_ratio >= 1.0 - self.tolerance
                and (self.limits is None or not self.limits.violations))

    def summary(self) -> dict:
        """JSON-ready summary (units in the key names)."""
        return {
            "ok": self.ok,
            "conflicts": len(self.conflicts),
            "min_separation_ratio": self.min_ratio,
            "min_separation_ratio_lower_bound": self.min_ratio_lower_bound,
            "min_separation_pair": list(self.min_ratio_pair),
            "min_separation_t_s": self.min_ratio_t_s,
            "min_static_clearance_m": self.min_static_clearance_m,
            "min_moving_clearance_m": self.min_moving_clearance_m,
            "required_clearance_m": self.required_clearance_m,
            "clearance_violations": len(self.clearance_violations),
            "out_of_bounds_vehicles": list(self.out_of_bounds),
            "sample_dt_s": self.sample_dt_s,
            "samples": self.n_samples,
            "offending_pairs": [
                {"i": c.i, "j": c.j, "t_s": c.t_s, "ratio": c.ratio} for c in self.conflicts[:50]],
            "offending_clearances": [
                {"vehicle": c.vehicle, "obstacle": c.obstacle, "t_s": c.t_s,
                 "clearance_m": c.clearance_m} for c in self.clearance_violations[:50]],
            "motion": None if self.limits is None else self.limits.summary(),
        }


def _pairwise(pos: np.ndarray, spec: SeparationSpec, chunk: int):
    """Per pair, the minimum ratio over all (n, s, 3) samples and its first sample index,
    ``chunk`` samples at a time (the result does not depend on ``chunk``)."""
    n, s, _ = pos.shape
    best = np.full((n, n), np.inf)
    at = np.zeros((n, n), np.int64)
    for lo in range(0, s, chunk):
        p = pos[:, lo:lo + chunk]  # (n, c, 3)
        d = p[:, None] - p[None, :]  # (n, n, c, 3)
        r = spec.offset_ratio(d)
        arg = r.argmin(axis=2)
        val = np.take_along_axis(r, arg[..., None], axis=2)[..., 0]
        better = val < best
        best[better] = val[better]
        at[better] = arg[better] + lo
    best[np.arange(n), np.arange(n)] = np.inf
    return best, at


def verify(trajs: Sequence[Trajectory], spec: SeparationSpec, world: World, *,
           sample_dt_s: float = 0.02, required_clearance_m: float | None = None,
           ground_tolerance_m: float = 1e-6, tolerance: float = 1e-9,
           vmax_m_s: float | None = None, amax_m_s2: float | None = None) -> Verification:
    """Sample ``trajs`` every ``sample_dt_s`` over their joint span (each clamped to its own
    span, i.e. holding its end point) and measure separation, clearance and motion maxima.

    ``required_clearance_m`` defaults to the vehicle radius. Vehicles may touch the ground
    (z = 0, spawn and landing) but not leave the bounds by more than ``ground_tolerance_m``.
    A pair conflicts when its ratio is below ``1 − tolerance`` (floating-point rounding of
    exactly-spaced vehicles, e.g. stacked exactly ``vertical_m`` apart, is not a conflict).
    With ``vmax_m_s`` / ``amax_m_s2`` (m/s, m/s²), a vehicle exceeding them makes ``ok`` false.
    """
    if not trajs:
        raise ValueError("no trajectories to verify")
    need = spec.vehicle_radius_m if required_clearance_m is None else required_clearance_m
    t0 = min(t.t_start_s for t in trajs)
    t1 = max(t.t_end_s for t in trajs)
    times = np.append(np.arange(t0, t1, sample_dt_s), t1)
    pos = np.stack([t.positions_at(times) for t in trajs])  # (n, s, 3)
    n, s, _ = pos.shape
    chunk = max(1, int(4_000_000 // max(n * n, 1)))
    best, at = _pairwise(pos, spec, chunk)
    flat = int(np.argmin(best))
    i, j = divmod(flat, n)
    min_ratio = float(best[i, j])  # +inf for one vehicle: the diagonal is +inf
    conflicts = []
    ii, jj = np.nonzero(np.triu(best < 1.0 - tolerance, 1))
    for a, b in zip(ii.tolist(), jj.tolist(), strict=True):
        conflicts.append(PairConflict(a, b, float(times[at[a, b]]), float(best[a, b])))
    conflicts.sort(key=lambda c: c.ratio)
    # Lipschitz bound of the metric between samples.
    if s > 1:
        vel = np.diff(pos, axis=1) / np.diff(times)[None, :, None]
        vh = float(np.hypot(vel[..., 0], vel[..., 1]).max())
        vz = float(np.abs(vel[..., 2]).max())
        lip = spec.ratio_rate_bound(vh, vz)
    else:
        lip = 0.0
    lower = min_ratio - lip * sample_dt_s / 2
    # Clearance from static obstacles (exact primitives).
    viol: list[ClearanceViolation] = []
    pts = pos.reshape(-1, 3)
    static = world.static_distance(pts).reshape(n, s)  # +inf without obstacles
    min_static = float(static.min())
    for v in np.flatnonzero(static.min(axis=1) < need).tolist():
        k = int(static[v].argmin())
        viol.append(ClearanceViolation(v, "static", float(times[k]), float(static[v, k])))
    # Moving obstacles at their own position at each sample time.
    min_moving = math.inf
    for ob in world.moving:
        worst = np.full(n, np.inf)
        worst_t = np.zeros(n)
        for k in range(s):
            d = ob.shape_at(float(times[k])).signed_distance(pos[:, k])
            better = d < worst
            worst[better] = d[better]
            worst_t[better] = times[k]
        min_moving = min(min_moving, float(worst.min()))
        for v in np.flatnonzero(worst < need).tolist():
            viol.append(ClearanceViolation(v, ob.name, float(worst_t[v]), float(worst[v])))
    inside = world.bounds.contains(pts, margin_m=-ground_tolerance_m).reshape(n, s)
    oob = tuple(np.flatnonzero(~inside.all(axis=1)).tolist())
    return Verification(
        min_ratio=min_ratio, min_ratio_pair=(min(i, j), max(i, j)) if n > 1 else (-1, -1),
        min_ratio_t_s=float(times[at[i, j]]) if n > 1 else math.nan,
        min_ratio_lower_bound=lower, min_static_clearance_m=min_static,
        min_moving_clearance_m=min_moving, required_clearance_m=need,
        conflicts=tuple(conflicts), clearance_violations=tuple(viol), out_of_bounds=oob,
        sample_dt_s=sample_dt_s, n_samples=s, tolerance=tolerance,
        limits=motion_limits(trajs, vmax_m_s, amax_m_s2))
