"""The planning world: bounds, ground, ceiling, static and moving obstacles (local NED, metres).

Heights in scenario files are metres above ground; the loader converts them once to NED
down coordinates (down = −height). The ground is the plane z_ned = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from gcs.model.geometry import Box, Cylinder, Shape, Sphere, as_points


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned flight volume. ``min_ned_m[2]`` is the ceiling (most negative down)."""

    min_ned_m: np.ndarray
    max_ned_m: np.ndarray

    def __post_init__(self) -> None:
        lo = np.asarray(self.min_ned_m, float).reshape(3)
        hi = np.asarray(self.max_ned_m, float).reshape(3)
        if not np.all(hi > lo):
            raise ValueError(f"bounds max {hi.tolist()} must exceed min {lo.tolist()}")
        object.__setattr__(self, "min_ned_m", lo)
        object.__setattr__(self, "max_ned_m", hi)

    def contains(self, points_ned_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """(M,) bool: points inside the bounds shrunk by ``margin_m``."""
        p = as_points(points_ned_m)
        return np.all((p >= self.min_ned_m + margin_m) & (p <= self.max_ned_m - margin_m), axis=1)

    def distance_inside(self, points_ned_m: np.ndarray) -> np.ndarray:
        """(M,) distance to the nearest bound face; negative outside."""
        p = as_points(points_ned_m)
        return np.minimum(p - self.min_ned_m, self.max_ned_m - p).min(axis=1)


class PathMode(Enum):
    """What a moving obstacle does at the end of its waypoint list."""

    LOOP = "loop"  # back to the first waypoint
    PINGPONG = "pingpong"  # reverse along the list
    STOP = "stop"  # stay at the last waypoint


@dataclass(frozen=True)
class MovingObstacle:
    """A sphere (``height_m`` None) or vertical cylinder moving along waypoints at constant speed.

    For a cylinder, the waypoints give its base centre (z on the ground, usually 0) and it
    extends ``height_m`` upwards (towards negative down).
    """

    name: str
    radius_m: float
    waypoints_ned_m: np.ndarray  # (W, 3)
    speed_m_s: float
    mode: PathMode = PathMode.PINGPONG
    height_m: float | None = None
    start_time_s: float = 0.0
    _cum: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints_ned_m, float)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) < 1:
            raise ValueError(f"moving obstacle {self.name!r}: waypoints must be (W, 3)")
        if not (self.radius_m > 0 and self.speed_m_s >= 0):
            raise ValueError(f"moving obstacle {self.name!r}: radius > 0 and speed ≥ 0 needed")
        if self.mode is PathMode.LOOP and len(w) > 1:
            w = np.vstack([w, w[:1]])
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        object.__setattr__(self, "waypoints_ned_m", w)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def path_length_m(self) -> float:
        return float(self._cum[-1])

    def _arc(self, t_s: np.ndarray) -> np.ndarray:
        s = np.maximum(np.asarray(t_s, float) - self.start_time_s, 0.0) * self.speed_m_s
        total = self.path_length_m
        if total == 0:
            return np.zeros_like(s)
        if self.mode is PathMode.STOP:
            return np.minimum(s, total)
        if self.mode is PathMode.LOOP:
            return np.mod(s, total)
        period = np.mod(s, 2 * total)
        return np.where(period <= total, period, 2 * total - period)

    def position_at(self, t_s: float | np.ndarray) -> np.ndarray:
        """Sphere centre or cylinder base centre at sim time ``t_s`` (seconds): (..., 3)."""
        s = self._arc(np.asarray(t_s, float))
        w = self.waypoints_ned_m
        return np.stack([np.interp(s, self._cum, w[:, k]) for k in range(3)], axis=-1)

    def velocity_at(self, t_s: float, dt_s: float = 1e-3) -> np.ndarray:
        """Velocity (m/s, NED) by central difference of :meth:`position_at`."""
        return (self.position_at(t_s + dt_s) - self.position_at(t_s - dt_s)) / (2 * dt_s)

    def shape_at(self, t_s: float) -> Shape:
        """The obstacle's solid at time ``t_s``."""
        p = self.position_at(t_s)
        if self.height_m is None:
            return Sphere(p, self.radius_m)
        return Cylinder(p[:2], self.radius_m, z_top_ned_m=p[2] - self.height_m, z_bottom_ned_m=p[2])


@dataclass(frozen=True)
class World:
    """Bounds, static obstacles and moving obstacles. The ground is z_ned = 0."""

    bounds: Bounds
    obstacles: tuple[Shape, ...] = ()
    moving: tuple[MovingObstacle, ...] = ()

    def static_distance(self, points_ned_m: np.ndarray) -> np.ndarray:
        """(M,) signed distance to the nearest static obstacle (inf when there are none)."""
        p = as_points(points_ned_m)
        if not self.obstacles:
            return np.full(len(p), np.inf)
        return np.min([o.signed_distance(p) for o in self.obstacles], axis=0)

    def clearance(self, points_ned_m: np.ndarray) -> np.ndarray:
        """(M,) distance to the nearest static obstacle or bound face (negative = colliding)."""
        inside = self.bounds.distance_inside(points_ned_m)
        return np.minimum(self.static_distance(points_ned_m), inside)


__all__ = ["Bounds", "Box", "Cylinder", "MovingObstacle", "PathMode", "Sphere", "World"]
