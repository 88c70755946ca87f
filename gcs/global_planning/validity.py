"""Exact point and conservative segment validity against the world's static primitives.

A point is *valid* when it lies inside the world bounds and at least ``clearance_m`` from
every static obstacle (signed distances from :mod:`gcs.model.geometry`). Moving obstacles are
the local planner's business and are ignored here. Everything is local NED, metres.

The *margin* ``m(p) = min(static_distance(p) − clearance_m, bounds.distance_inside(p))`` is a
minimum of 1-Lipschitz functions, hence 1-Lipschitz, and ``p`` is valid iff ``m(p) ≥ 0``.
Segment checks use that: on a piece of length ``ℓ`` with end margins ``m0, m1`` the margin
never drops below ``(m0 + m1 − ℓ) / 2``. Pieces whose bound is negative are bisected until
proven clear, disproven (a sample with ``m < 0``), or shorter than ``tol_m`` (then rejected).
So ``segment_valid`` never accepts a segment that touches the clearance zone, and accepts
every segment whose true minimum margin is at least ``tol_m / 2``.
"""

from __future__ import annotations

import time

import numpy as np

from gcs.global_planning.problem import PlannerStatus, PlanningProblem, PlanResult, PlanStats
from gcs.model.geometry import Box, Cylinder, Sphere, as_points
from gcs.model.world import World

_CHUNK = 32  # points per spatial chunk in big batches
_MAX_PIECES = 200_000  # bound on pieces alive at one bisection level (then: reject, conservative)


class ValidityChecker:
    """Validity queries for one world and one clearance (metres)."""

    def __init__(self, world: World, clearance_m: float, tol_m: float = 1e-3) -> None:
        if not (np.isfinite(clearance_m) and clearance_m >= 0):
            raise ValueError(f"clearance_m must be a finite number ≥ 0, got {clearance_m!r}")
        if not (np.isfinite(tol_m) and tol_m > 0):
            raise ValueError(f"tol_m must be a finite number > 0, got {tol_m!r}")
        self.world = world
        self.clearance_m = float(clearance_m)
        self.tol_m = float(tol_m)
        self._shapes = tuple(world.obstacles)
        if self._shapes:
            boxes = [s.aabb() for s in self._shapes]
            self._lo = np.array([b[0] for b in boxes], float)
            self._hi = np.array([b[1] for b in boxes], float)
        else:
            self._lo = self._hi = np.empty((0, 3))
        self._packed = _PackedShapes(self._shapes)
        self.point_evaluations = 0  # how many points were evaluated (for stats)

    # ------------------------------------------------------------------ points

    def clearance(self, points_ned_m: np.ndarray) -> np.ndarray:
        """(M,) signed distance (m) to the nearest static primitive (inf without obstacles)."""
        p = as_points(points_ned_m)
        return self._distance(p, cap=np.inf)

    def margin(self, points_ned_m: np.ndarray, cap_m: float = np.inf) -> np.ndarray:
        """(M,) ``min(clearance − clearance_m, distance inside bounds, cap_m)`` in metres.

        Valid iff ≥ 0. Primitives whose box is farther than ``cap_m + clearance_m`` from every
        query point are skipped, which cannot change the capped value.
        """
        p = as_points(points_ned_m)
        self.point_evaluations += len(p)
        d = self._distance(p, cap=cap_m + self.clearance_m) - self.clearance_m
        inside = self.world.bounds.distance_inside(p)
        return np.minimum(np.minimum(d, inside), cap_m)

    def is_valid(self, points_ned_m: np.ndarray) -> np.ndarray:
        """(M,) bool: inside bounds and at least ``clearance_m`` from every primitive."""
        return self.margin(points_ned_m, cap_m=1.0) >= 0.0

    def _distance(self, p: np.ndarray, cap: float) -> np.ndarray:
        out = np.full(len(p), np.inf)
        if not self._shapes or len(p) == 0:
            return out
        if np.isfinite(cap) and len(p) >= 2 * _CHUNK and len(self._shapes) >= 4:
            return self._distance_tiled(p, cap, out)
        if np.isfinite(cap):
            # Distance from the query batch's box to each primitive's box: a lower bound.
            qlo, qhi = p.min(axis=0), p.max(axis=0)
            gap = np.maximum(np.maximum(self._lo - qhi, qlo - self._hi), 0.0)
            near = np.flatnonzero(np.linalg.norm(gap, axis=1) < cap)
        else:
            near = np.arange(len(self._shapes))
        if len(near):
            self._packed.min_distance(p, near, out)
        return out

    def _distance_tiled(self, p: np.ndarray, cap: float, out: np.ndarray) -> np.ndarray:
        """Like ``_distance`` for a big batch: points are sorted into spatially compact chunks
        of ``_CHUNK`` and each chunk meets only the primitives whose box is within ``cap``."""
        tile = np.floor((p - p.min(axis=0)) / max(cap, 1e-3)).astype(np.int64)
        order = np.lexsort((tile[:, 2], tile[:, 1], tile[:, 0]))
        ps = p[order]
        starts = np.arange(0, len(ps), _CHUNK)
        c_lo = np.minimum.reduceat(ps, starts, axis=0)
        c_hi = np.maximum.reduceat(ps, starts, axis=0)
        gap = np.maximum(np.maximum(self._lo[None] - c_hi[:, None], c_lo[:, None] - self._hi[None]),
                         0.0)
        chunk, prim = np.nonzero(np.linalg.norm(gap, axis=2) < cap)
        sorted_out = np.full(len(ps), np.inf)
        if len(chunk):
            pts = np.minimum(starts[chunk][:, None] + np.arange(_CHUNK)[None], len(ps) - 1)
            d = self._packed.pair_distance(ps[pts], prim)
            np.minimum.at(sorted_out, pts.ravel(), d.ravel())
        out[order] = sorted_out
        return out

    def nearest_obstacle(self, point_ned_m: np.ndarray) -> tuple[int, float]:
        """Index into ``world.obstacles`` of the closest primitive and its signed distance (m);
        (-1, inf) without obstacles."""
        p = as_points(point_ned_m)[:1]
        if not self._shapes:
            return -1, float("inf")
        d = np.array([s.signed_distance(p)[0] for s in self._shapes])
        k = int(np.argmin(d))
        return k, float(d[k])

    def explain(self, point_ned_m: np.ndarray) -> str:
        """Why a point is invalid (or 'valid'), naming the bound axis or the obstacle."""
        p = as_points(point_ned_m)[0]
        b = self.world.bounds
        axes = ("north", "east", "down")
        for ax in range(3):
            if p[ax] < b.min_ned_m[ax]:
                return (f"{p.tolist()} is outside the bounds: {axes[ax]} {p[ax]:.3f} m < "
                        f"min {b.min_ned_m[ax]:.3f} m")
            if p[ax] > b.max_ned_m[ax]:
                return (f"{p.tolist()} is outside the bounds: {axes[ax]} {p[ax]:.3f} m > "
                        f"max {b.max_ned_m[ax]:.3f} m")
        k, d = self.nearest_obstacle(p)
        if k >= 0 and d < self.clearance_m:
            where = "inside" if d < 0 else f"{d:.3f} m from"
            return (f"{p.tolist()} is {where} obstacle #{k} ({type(self._shapes[k]).__name__}"
                    f"{', depth %.3f m' % -d if d < 0 else ''}); clearance "
                    f"{self.clearance_m:.3f} m is required")
        return "valid"

    # ---------------------------------------------------------------- segments

    def segment_valid(self, a_ned_m: np.ndarray, b_ned_m: np.ndarray) -> bool:
        """True iff the segment a→b is proven clear (see the module docstring)."""
        return bool(self.segments_valid(as_points(a_ned_m), as_points(b_ned_m))[0])

    def path_valid(self, path_ned_m: np.ndarray) -> bool:
        """True iff every segment of the (K, 3) polyline is proven clear."""
        p = as_points(path_ned_m)
        if len(p) == 1:
            return bool(self.is_valid(p)[0])
        return bool(np.all(self.segments_valid(p[:-1], p[1:])))

    def segments_valid(self, a_ned_m: np.ndarray, b_ned_m: np.ndarray) -> np.ndarray:
        """(N,) bool for N segments a[i]→b[i], checked together level by level."""
        a, b = as_points(a_ned_m), as_points(b_ned_m)
        if a.shape != b.shape:
            raise ValueError(f"segment ends differ in shape: {a.shape} vs {b.shape}")
        n = len(a)
        ok = np.ones(n, bool)
        if n == 0:
            return ok
        length = np.linalg.norm(b - a, axis=1)
        # Margins are capped at the longest piece still being examined: a proof on a piece
        # of length ℓ never needs end margins above ℓ, and capping keeps them lower bounds.
        cap = float(length.max()) + 1e-6
        m_a = self.margin(a, cap)
        m_b = self.margin(b, cap)
        ok &= (m_a >= 0) & (m_b >= 0)
        # Active pieces: segment id, t0, t1, margins at both ends.
        seg = np.flatnonzero(ok)
        t0, t1 = np.zeros(len(seg)), np.ones(len(seg))
        m0, m1 = m_a[seg], m_b[seg]
        while len(seg):
            ell = (t1 - t0) * length[seg]
            proven = (m0 + m1 - ell) >= 0.0
            open_ = ~proven & ok[seg]
            too_short = open_ & (ell < self.tol_m)
            ok[seg[too_short]] = False
            split = open_ & ~too_short
            seg, t0, t1, m0, m1 = seg[split], t0[split], t1[split], m0[split], m1[split]
            if len(seg) == 0:
                break
            if len(seg) > _MAX_PIECES:
                ok[np.unique(seg)] = False
                break
            tm = 0.5 * (t0 + t1)
            pm = a[seg] + tm[:, None] * (b[seg] - a[seg])
            cap = float(((t1 - t0) * length[seg]).max()) + 1e-6
            mm = self.margin(pm, cap)
            hit = mm < 0.0
            ok[seg[hit]] = False
            keep = ~hit & ok[seg]
            seg, t0, t1, m0, m1, tm, mm = (x[keep] for x in (seg, t0, t1, m0, m1, tm, mm))
            seg = np.concatenate([seg, seg])
            t0, t1 = np.concatenate([t0, tm]), np.concatenate([tm, t1])
            m0, m1 = np.concatenate([m0, mm]), np.concatenate([mm, m1])
        return ok

    def segment_min_margin(self, a_ned_m: np.ndarray, b_ned_m: np.ndarray,
                           spacing_m: float = 1e-3) -> float:
        """A lower bound (within ``spacing_m / 2``) on the margin along a→b, by dense sampling.

        Slow and simple: meant for verification in tests and benchmarks.
        """
        a, b = as_points(a_ned_m)[0], as_points(b_ned_m)[0]
        length = float(np.linalg.norm(b - a))
        n = max(2, int(np.ceil(length / spacing_m)) + 1)
        ts = np.linspace(0.0, 1.0, n)
        m = self.margin(a + ts[:, None] * (b - a))
        return float(m.min() - 0.5 * length / (n - 1))


class _PackedShapes:
    """All primitives of each kind in arrays, so one numpy expression evaluates the signed
    distance of M points to P primitives (the same formulas as :mod:`gcs.model.geometry`)."""

    _BLOCK = 1_000_000  # points × primitives per evaluation block (bounds memory)

    def __init__(self, shapes: tuple) -> None:
        kind = np.array([{Box: 0, Cylinder: 1, Sphere: 2}.get(type(s), 3) for s in shapes],
                        np.int64)
        self.kind = kind
        self.shapes = shapes
        n = len(shapes)
        self.a = np.zeros((n, 3))  # box centre | cylinder (n, e, z mid) | sphere centre
        self.b = np.zeros((n, 3))  # box half size | cylinder (radius, half height, -) | radius
        for i, s in enumerate(shapes):
            if kind[i] == 0:
                self.a[i] = 0.5 * (s.min_ned_m + s.max_ned_m)
                self.b[i] = 0.5 * (s.max_ned_m - s.min_ned_m)
            elif kind[i] == 1:
                self.a[i] = [*s.centre_ne_m, 0.5 * (s.z_bottom_ned_m + s.z_top_ned_m)]
                self.b[i] = [s.radius_m, 0.5 * (s.z_bottom_ned_m - s.z_top_ned_m), 0.0]
            elif kind[i] == 2:
                self.a[i] = s.centre_ned_m
                self.b[i, 0] = s.radius_m

    def min_distance(self, p: np.ndarray, which: np.ndarray, out: np.ndarray) -> None:
        """``out = min(out, signed distance to each primitive in which)`` for (M, 3) p."""
        for k, fn in ((0, self._box), (1, self._cylinder), (2, self._sphere)):
            sel = which[self.kind[which] == k]
            if len(sel) == 0:
                continue
            step = max(1, self._BLOCK // len(sel))
            for lo in range(0, len(p), step):
                block = p[lo:lo + step, None, :]
                d = fn(block, self.a[sel][None], self.b[sel][None]).min(axis=1)
                np.minimum(out[lo:lo + step], d, out=out[lo:lo + step])
        for i in which[self.kind[which] == 3]:  # a shape kind without a packed formula
            np.minimum(out, self.shapes[i].signed_distance(p), out=out)

    def pair_distance(self, pts: np.ndarray, prim: np.ndarray) -> np.ndarray:
        """(R, C) signed distances of point rows ``pts`` (R, C, 3) to primitives ``prim`` (R,)."""
        out = np.empty(pts.shape[:2])
        for k, fn in ((0, self._box), (1, self._cylinder), (2, self._sphere)):
            rows = np.flatnonzero(self.kind[prim] == k)
            if len(rows):
                sel = prim[rows]
                out[rows] = fn(pts[rows], self.a[sel][:, None], self.b[sel][:, None])
        for r in np.flatnonzero(self.kind[prim] == 3):
            out[r] = self.shapes[prim[r]].signed_distance(pts[r])
        return out

    @staticmethod
    def _box(p, centre, half):
        q = np.abs(p - centre) - half
        outside = np.sqrt((np.maximum(q, 0.0) ** 2).sum(axis=2))
        return outside + np.minimum(q.max(axis=2), 0.0)

    @staticmethod
    def _cylinder(p, a, b):
        radial = np.sqrt(((p[..., :2] - a[..., :2]) ** 2).sum(axis=2)) - b[..., 0]
        axial = np.abs(p[..., 2] - a[..., 2]) - b[..., 1]
        outside = np.sqrt(np.maximum(radial, 0.0) ** 2 + np.maximum(axial, 0.0) ** 2)
        return outside + np.minimum(np.maximum(radial, axial), 0.0)

    @staticmethod
    def _sphere(p, a, b):
        return np.sqrt(((p - a) ** 2).sum(axis=2)) - b[..., 0]


def check_endpoints(problem: PlanningProblem, checker: ValidityChecker,
                    started_s: float) -> PlanResult | None:
    """INVALID_START / INVALID_GOAL result with the reason, or None when both are valid."""
    ends = np.stack([problem.start_ned_m, problem.goal_ned_m])
    valid = checker.is_valid(ends)
    for which, status, k in (("start", PlannerStatus.INVALID_START, 0),
                             ("goal", PlannerStatus.INVALID_GOAL, 1)):
        if not valid[k]:
            stats = PlanStats(time_s=time.perf_counter() - started_s)
            return PlanResult.failure(status, f"{which} {checker.explain(ends[k])}", stats)
    return None


__all__ = ["ValidityChecker", "check_endpoints"]
