"""The observed state of one moving obstacle at one instant (local NED, metres, seconds).

A moving obstacle is a sphere or a vertical cylinder standing on ``pos_ned_m`` (its base
centre, as in :class:`gcs.model.world.MovingObstacle`). The obstacle simulator publishes these
states; planners read them instead of assuming the scripted path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.model.geometry import Cylinder, Shape, Sphere
from gcs.model.world import MovingObstacle


@dataclass(frozen=True)
class ObstacleState:
    """Sphere (``height_m`` None: ``pos_ned_m`` is the centre) or vertical cylinder
    (``pos_ned_m`` is the base centre, extending ``height_m`` upwards, i.e. to lower down)."""

    name: str
    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    radius_m: float
    height_m: float | None = None

    def __post_init__(self) -> None:
        for field_name in ("pos_ned_m", "vel_ned_m_s"):
            a = np.asarray(getattr(self, field_name), float)
            if a.shape != (3,):
                raise ValueError(f"obstacle {self.name!r}: {field_name} must have shape (3,), "
                                 f"got {a.shape}")
            object.__setattr__(self, field_name, a)
        if not self.radius_m > 0:
            raise ValueError(f"obstacle {self.name!r}: radius_m must be > 0, got {self.radius_m}")
        if self.height_m is not None and not self.height_m > 0:
            raise ValueError(f"obstacle {self.name!r}: height_m must be > 0 or None, "
                             f"got {self.height_m}")

    @property
    def is_cylinder(self) -> bool:
        return self.height_m is not None

    def shape(self) -> Shape:
        """The obstacle's solid at ``t_s``."""
        if self.height_m is None:
            return Sphere(self.pos_ned_m, self.radius_m)
        p = self.pos_ned_m
        return Cylinder(p[:2], self.radius_m, z_top_ned_m=p[2] - self.height_m, z_bottom_ned_m=p[2])

    @classmethod
    def of(cls, obstacle: MovingObstacle, t_s: float) -> ObstacleState:
        """The state of a scripted moving obstacle at sim time ``t_s`` (seconds)."""
        return cls(obstacle.name, float(t_s), obstacle.position_at(t_s),
                   obstacle.velocity_at(t_s), obstacle.radius_m, obstacle.height_m)
