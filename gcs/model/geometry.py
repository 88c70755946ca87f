"""Obstacle primitives and exact distance queries, in local NED (metres).

Heights: NED z is *down*, so a cylinder standing on the ground (z = 0) with height h spans
z in [-h, 0]. Every shape answers ``signed_distance(points)`` (negative inside) and
``closest_point(points)`` on arrays of shape (M, 3), vectorised.

Segment queries use the fact that a signed distance field is 1-Lipschitz: if the distance at
samples spaced ``s`` apart is at least ``clearance + s/2``, no point in between is closer than
``clearance``. ``segment_min_distance`` is exact for spheres and to ``tol`` for the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

FloatArray = np.ndarray


def as_points(points: FloatArray) -> FloatArray:
    """Return ``points`` as a float (M, 3) array (a single (3,) point becomes (1, 3))."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"points must have shape (M, 3), got {arr.shape}")
    return arr


class Shape(Protocol):
    """A static solid in NED."""

    def signed_distance(self, points: FloatArray) -> FloatArray: ...

    def closest_point(self, points: FloatArray) -> FloatArray: ...

    def aabb(self) -> tuple[FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class Box:
    """Axis-aligned box from ``min_ned_m`` to ``max_ned_m`` (both (3,), metres)."""

    min_ned_m: FloatArray
    max_ned_m: FloatArray

    def __post_init__(self) -> None:
        lo = np.asarray(self.min_ned_m, dtype=float).reshape(3)
        hi = np.asarray(self.max_ned_m, dtype=float).reshape(3)
        if not np.all(hi > lo):
            raise ValueError(f"box max {hi.tolist()} must exceed min {lo.tolist()} on every axis")
        object.__setattr__(self, "min_ned_m", lo)
        object.__setattr__(self, "max_ned_m", hi)

    def signed_distance(self, points: FloatArray) -> FloatArray:
        p = as_points(points)
        centre = 0.5 * (self.min_ned_m + self.max_ned_m)
        half = 0.5 * (self.max_ned_m - self.min_ned_m)
        q = np.abs(p - centre) - half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(q.max(axis=1), 0.0)
        return outside + inside

    def closest_point(self, points: FloatArray) -> FloatArray:
        p = as_points(points)
        clamped = np.clip(p, self.min_ned_m, self.max_ned_m)
        inside = np.all((p > self.min_ned_m) & (p < self.max_ned_m), axis=1)
        if np.any(inside):
            # Project interior points onto the nearest face.
            pi = p[inside]
            d_lo = pi - self.min_ned_m
            d_hi = self.max_ned_m - pi
            d = np.concatenate([d_lo, d_hi], axis=1)
            face = d.argmin(axis=1)
            out = pi.copy()
            rows = np.arange(len(pi))
            axis = face % 3
            out[rows, axis] = np.where(face < 3, self.min_ned_m[axis], self.max_ned_m[axis])
            clamped[inside] = out
        return clamped

    def aabb(self) -> tuple[FloatArray, FloatArray]:
        return self.min_ned_m.copy(), self.max_ned_m.copy()


@dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder: axis through ``centre_ne_m`` (north, east), radius ``radius_m``,
    spanning NED down from ``z_top_ned_m`` to ``z_bottom_ned_m`` (top < bottom, since down is +)."""

    centre_ne_m: FloatArray
    radius_m: float
    z_top_ned_m: float
    z_bottom_ned_m: float = 0.0

    def __post_init__(self) -> None:
        c = np.asarray(self.centre_ne_m, dtype=float).reshape(2)
        object.__setattr__(self, "centre_ne_m", c)
        if not self.radius_m > 0:
            raise ValueError(f"cylinder radius_m must be > 0, got {self.radius_m}")
        if not self.z_top_ned_m < self.z_bottom_ned_m:
            raise ValueError(
                f"cylinder z_top_ned_m {self.z_top_ned_m} must be above (less than) "
                f"z_bottom_ned_m {self.z_bottom_ned_m}"
            )

    def signed_distance(self, points: FloatArray) -> FloatArray:
        p = as_points(points)
        radial = np.linalg.norm(p[:, :2] - self.centre_ne_m, axis=1) - self.radius_m
        half_h = 0.5 * (self.z_bottom_ned_m - self.z_top_ned_m)
        mid = 0.5 * (self.z_bottom_ned_m + self.z_top_ned_m)
        axial = np.abs(p[:, 2] - mid) - half_h
        q = np.stack([radial, axial], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def closest_point(self, points: FloatArray) -> FloatArray:
        p = as_points(points)
        d_ne = p[:, :2] - self.centre_ne_m
        r = np.linalg.norm(d_ne, axis=1)
        safe = np.where(r > 1e-12, r, 1.0)
        unit = np.where(r[:, None] > 1e-12, d_ne / safe[:, None], np.array([1.0, 0.0]))
        z = np.clip(p[:, 2], self.z_top_ned_m, self.z_bottom_ned_m)
        ne_in = self.centre_ne_m + unit * np.minimum(r, self.radius_m)[:, None]
        out = np.column_stack([ne_in, z])
        z_in = (p[:, 2] > self.z_top_ned_m) & (p[:, 2] < self.z_bottom_ned_m)
        inside = (r < self.radius_m) & z_in
        if np.any(inside):
            pi = p[inside]
            to_side = self.radius_m - r[inside]
            to_top = pi[:, 2] - self.z_top_ned_m
            to_bottom = self.z_bottom_ned_m - pi[:, 2]
            side = self.centre_ne_m + unit[inside] * self.radius_m
            res = np.column_stack([side, pi[:, 2]])
            top = (to_top < to_side) & (to_top <= to_bottom)
            bottom = (to_bottom < to_side) & (to_bottom < to_top)
            res[top] = np.column_stack([pi[top, :2], np.full(top.sum(), self.z_top_ned_m)])
            res[bottom] = np.column_stack(
                [pi[bottom, :2], np.full(bottom.sum(), self.z_bottom_ned_m)]
            )
            out[inside] = res
        return out

    def aabb(self) -> tuple[FloatArray, FloatArray]:
        r = self.radius_m
        lo = np.array([self.centre_ne_m[0] - r, self.centre_ne_m[1] - r, self.z_top_ned_m])
        hi = np.array([self.centre_ne_m[0] + r, self.centre_ne_m[1] + r, self.z_bottom_ned_m])
        return lo, hi


@dataclass(frozen=True)
class Sphere:
    """Sphere at ``centre_ned_m`` with ``radius_m``."""

    centre_ned_m: FloatArray
    radius_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre_ned_m", np.asarray(self.centre_ned_m, float).reshape(3))
        if not self.radius_m > 0:
            raise ValueError(f"sphere radius_m must be > 0, got {self.radius_m}")

    def signed_distance(self, points: FloatArray) -> FloatArray:
        p = as_points(points)
        return np.linalg.norm(p - self.centre_ned_m, axis=1) - self.radius_m

    def closest_point(self, points: FloatArray) -> FloatArray:
        p = as_points(points)
        d = p - self.centre_ned_m
        n = np.linalg.norm(d, axis=1)
        unit = np.where(n[:, None] > 1e-12, d / np.where(n > 1e-12, n, 1.0)[:, None], [1, 0, 0])
        return self.centre_ned_m + unit * self.radius_m

    def aabb(self) -> tuple[FloatArray, FloatArray]:
        return self.centre_ned_m - self.radius_m, self.centre_ned_m + self.radius_m


def segment_min_distance(shape: Shape, a_ned_m: FloatArray, b_ned_m: FloatArray,
                         tol_m: float = 1e-3) -> float:
    """Minimum signed distance (metres) from ``shape`` to the segment a→b.

    Exact for a sphere. For other shapes the segment is sampled with spacing ≤ 2·tol_m and
    the result is the Lipschitz lower bound ``min(samples) − spacing/2``: never above the true
    minimum and at most ``tol_m`` below it, so clearance checks built on it are conservative.
    """
    a = np.asarray(a_ned_m, float).reshape(3)
    b = np.asarray(b_ned_m, float).reshape(3)
    if isinstance(shape, Sphere):
        ab = b - a
        denom = float(ab @ ab)
        t = 0.0 if denom == 0 else float(np.clip((shape.centre_ned_m - a) @ ab / denom, 0, 1))
        return float(np.linalg.norm(a + t * ab - shape.centre_ned_m) - shape.radius_m)
    length = float(np.linalg.norm(b - a))
    n = max(2, int(np.ceil(length / (2.0 * tol_m))) + 1)
    ts = np.linspace(0.0, 1.0, n)
    d = shape.signed_distance(a + ts[:, None] * (b - a))
    spacing = length / (n - 1)
    return float(d.min() - 0.5 * spacing)
