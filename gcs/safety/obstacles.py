"""Barrier rows that keep each vehicle off the static obstacles (docs/safety.md, "Obstacles").

The pair filter alone is blind to the world: an override that steers a vehicle round its
neighbour can steer it into a tree (measured: tud27 beside two busy loops, one vehicle 0.04 m
from a trunk during a 42 s intervention, 2026-12-25). So the same QP also holds, for each
vehicle i and each static obstacle near it, the barrier of its distance to the surface:

    d = signed distance to the obstacle, n = (p − q)/‖p − q‖ (q its closest point),
    D_eff = clearance + e_p,   h = √(2A(d − D_eff)) + nᵀv − e_v,

with A = ``a_brake_m_s2`` (the vehicle's own authority, shared with its pairs) and the delay
bounds e_p, e_v of the vehicle alone. The row is nᵀu_i ≥ b = min(−γh − A·ḋ/√(2A(d − D_eff)), A)
(b = A inside D_eff: brake away at A). The drift term of a flat surface is used: for a convex
obstacle (cylinder, box, sphere: every static shape here) the normal turns with the vehicle's
tangential speed and adds ‖v_t‖²/ρ ≥ 0 to ḣ, so leaving it out only asks for more.

Pure: numpy and model types (any :class:`~gcs.model.geometry.Shape`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs.model.geometry import Cylinder, Shape
from gcs.safety.row import distance_row


@dataclass(frozen=True)
class ObstacleRows:
    """M rows nᵀu_vehicle ≥ bound, one per (vehicle, obstacle) pair the box cannot satisfy."""

    vehicle: np.ndarray  # (M,) index of the vehicle (in the filter's N)
    normal: np.ndarray  # (M, 3)
    bound_m_s2: np.ndarray  # (M,)
    h_m_s: np.ndarray  # (M,)
    distance_m: np.ndarray  # (M,) signed distance of the (predicted) vehicle to the surface

    @staticmethod
    def none() -> ObstacleRows:
        z = np.zeros(0)
        return ObstacleRows(np.zeros(0, int), np.zeros((0, 3)), z, z, z)

    def __len__(self) -> int:
        return len(self.vehicle)

    def margin(self, u_ned_m_s2: np.ndarray) -> np.ndarray:
        """(M,) nᵀu − bound; ≥ 0 satisfies."""
        return np.einsum("kc,kc->k", self.normal, u_ned_m_s2[self.vehicle]) - self.bound_m_s2


def obstacle_rows(pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, e_p_m: np.ndarray,
                  e_v_m_s: np.ndarray, obstacles: Sequence[Shape], clearance_m: float,
                  a_brake_m_s2: float, gamma_1_s: float, reach_m_s2: float) -> ObstacleRows:
    """Rows for N vehicles (predicted states, delay bounds (N,)) against ``obstacles``; rows
    any acceleration within ``reach`` per axis satisfies (b ≤ −reach·‖n‖₁) are left out."""
    if not obstacles or len(pos_ned_m) == 0:
        return ObstacleRows.none()
    cylinders = [o for o in obstacles if isinstance(o, Cylinder)]
    others = [o for o in obstacles if not isinstance(o, Cylinder)]
    geometry = [_shape_geometry(o, pos_ned_m) for o in others]
    if cylinders:
        geometry.append(_cylinders_geometry(cylinders, pos_ned_m))
    out = []
    for vehicle, d, q in geometry:
        p, v = pos_ned_m[vehicle], vel_ned_m_s[vehicle]
        e_p, e_v = e_p_m[vehicle], e_v_m_s[vehicle]
        away = p - q
        norm = np.linalg.norm(away, axis=1)
        # Inside the solid (d < 0) the closest surface point is the way out: n points from the
        # vehicle to it. On the surface itself any outward direction is unknown: skip the
        # degenerate rows (norm 0), the recovery of a vehicle already touching is the others'.
        ok = norm > 1e-9
        n = np.zeros_like(away)
        n[ok] = away[ok] / norm[ok, None] * np.where(d[ok] < 0, -1.0, 1.0)[:, None]
        rdot = np.einsum("kc,kc->k", n, v)
        h, bound = distance_row(d - (clearance_m + e_p), rdot, e_v, a_brake_m_s2, gamma_1_s)
        keep = ok & (bound > -reach_m_s2 * np.sum(np.abs(n), axis=1))
        out.append((vehicle[keep], n[keep], bound[keep], h[keep], d[keep]))
    vehicle = np.concatenate([o[0] for o in out]).astype(int)
    if len(vehicle) == 0:
        return ObstacleRows.none()
    return ObstacleRows(vehicle, np.concatenate([o[1] for o in out]),
                        np.concatenate([o[2] for o in out]),
                        np.concatenate([o[3] for o in out]),
                        np.concatenate([o[4] for o in out]))


def _shape_geometry(shape: Shape, pos_ned_m: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vehicle index, signed distance, closest point) of every vehicle to one shape."""
    return (np.arange(len(pos_ned_m)), shape.signed_distance(pos_ned_m),
            shape.closest_point(pos_ned_m))


def _cylinders_geometry(cylinders: Sequence[Cylinder], pos_ned_m: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same for many vertical cylinders at once, one (vehicle, cylinder) entry each (a
    forest of 60 trunks costs one numpy pass, not 120 calls per step). Points inside a
    cylinder, rare, take the shape's own methods."""
    centre = np.array([c.centre_ne_m for c in cylinders])  # (K, 2)
    radius = np.array([c.radius_m for c in cylinders])
    top = np.array([c.z_top_ned_m for c in cylinders])
    bottom = np.array([c.z_bottom_ned_m for c in cylinders])
    n, k = len(pos_ned_m), len(cylinders)
    d_ne = pos_ned_m[:, None, :2] - centre[None]  # (N, K, 2)
    r = np.hypot(d_ne[..., 0], d_ne[..., 1])
    unit = d_ne / np.where(r > 1e-12, r, 1.0)[..., None]
    unit[r <= 1e-12] = (1.0, 0.0)
    z = pos_ned_m[:, None, 2]
    q = np.concatenate([centre[None] + unit * np.minimum(r, radius)[..., None],
                        np.clip(z, top, bottom)[..., None]], axis=2)  # (N, K, 3)
    d = np.linalg.norm(pos_ned_m[:, None, :] - q, axis=2)
    inside = (r < radius) & (z > top) & (z < bottom)
    for i, j in zip(*np.nonzero(inside), strict=True):
        point = pos_ned_m[i:i + 1]
        d[i, j] = cylinders[j].signed_distance(point)[0]
        q[i, j] = cylinders[j].closest_point(point)[0]
    vehicle = np.repeat(np.arange(n), k)
    return vehicle, d.reshape(-1), q.reshape(-1, 3)
