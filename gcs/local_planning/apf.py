"""The artificial potential field of eq.12/13, in the paper's form and a normalised form.

eq.12  V_dir = P_self − P_oth/obs (repel),  V_dir = P_oth/obs − P_self (attract)
eq.13  U_rep = I·V_dir·(1/dis² − 1/ran²)  (zero for dis ≥ ran),   U_att = I·V_dir·dis²

In the paper V_dir is the raw difference vector (|V_dir| = dis), so |U_att| = I·dis³ and
|U_rep| = I·(1/dis − dis/ran²): :attr:`ApfForm.PAPER`. :attr:`ApfForm.NORMALISED` uses the unit
vector V_dir/dis, so |U_att| = I·dis² and |U_rep| = I·(1/dis² − 1/ran²). The "force" is used
as an acceleration (m/s²), as the paper feeds it to the position controller.

Repulsion is from the closest point of each obstacle within range (Fig 5: boxes, cylinders,
spheres via the shapes' ``closest_point``; moving obstacles via their shape now) and from
every other vehicle within range. Attraction is to the closest neighbour (flock cohesion,
measured beyond ``cohesion_min_m`` and faded out near the vehicle's own slot) and to the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.local_planning.params import ApfForm, ApfParams
from gcs.model.geometry import Cylinder, Shape, Sphere

MIN_DISTANCE_M = 0.05  # dis is floored here so 1/dis² stays finite


def repulsion(v_dir: np.ndarray, intensity: float, range_m: float, form: ApfForm) -> np.ndarray:
    """eq.13 U_rep for (M, 3) direction vectors V_dir (self − other; |V_dir| = dis)."""
    v = np.asarray(v_dir, float).reshape(-1, 3)
    dis = np.sqrt(np.einsum("mi,mi->m", v, v))
    dis_c = np.maximum(dis, MIN_DISTANCE_M)
    gain = intensity * (1.0 / dis_c**2 - 1.0 / range_m**2)
    gain = np.where(dis < range_m, gain, 0.0)
    if form is ApfForm.PAPER:
        # Raw V_dir, but a zero-length one cannot point anywhere: floor its length too.
        direction = np.where(dis[:, None] > 0, v * (dis_c / np.where(dis > 0, dis, 1.0))[:, None],
                             0.0)
    else:
        direction = np.where(dis[:, None] > 0, v / np.where(dis > 0, dis, 1.0)[:, None], 0.0)
    return direction * gain[:, None]


def attraction(v_dir: np.ndarray, intensity: float, form: ApfForm,
               dis_offset_m: float = 0.0) -> np.ndarray:
    """eq.13 U_att for (M, 3) V_dir (other − self); dis = |V_dir| − offset (≥ 0)."""
    v = np.asarray(v_dir, float).reshape(-1, 3)
    length = np.sqrt(np.einsum("mi,mi->m", v, v))
    dis = np.maximum(length - dis_offset_m, 0.0)
    unit = np.where(length[:, None] > 0, v / np.where(length > 0, length, 1.0)[:, None], 0.0)
    direction = unit * dis[:, None] if form is ApfForm.PAPER else unit
    return intensity * direction * (dis**2)[:, None]


def attraction_one(v_dir: list[float], intensity: float, form: ApfForm,
                   dis_offset_m: float = 0.0) -> np.ndarray:
    """:func:`attraction` for one V_dir given as three Python floats (no numpy temporaries)."""
    x, y, z = v_dir
    length = math.sqrt(x * x + y * y + z * z)
    if length <= 0.0:
        return np.zeros(3)
    dis = max(length - dis_offset_m, 0.0)
    gain = intensity * dis * dis / length  # unit = v / length
    if form is ApfForm.PAPER:
        gain *= dis
    return np.array([x * gain, y * gain, z * gain])


@dataclass(frozen=True)
class FieldTerms:
    """The field's parts at one position (m/s², NED) and their sum."""

    obstacle: np.ndarray
    vehicle: np.ndarray
    cohesion: np.ndarray
    goal: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.obstacle + self.vehicle + self.cohesion + self.goal


def shape_of(centre_ned_m: np.ndarray, radius_m: float, height_m: float | None) -> Shape:
    """The solid of an observed obstacle: sphere, or cylinder standing on ``centre`` (base)."""
    c = np.asarray(centre_ned_m, float)
    if height_m is None:
        return Sphere(c, radius_m)
    return Cylinder(c[:2], radius_m, z_top_ned_m=c[2] - height_m, z_bottom_ned_m=c[2])


class PotentialField:
    """eq.12/13 for one vehicle; static shapes are indexed by their boxes once."""

    def __init__(self, params: ApfParams, static_shapes: tuple[Shape, ...] = ()) -> None:
        self.params = params
        self._static = tuple(static_shapes)
        boxes = [s.aabb() for s in self._static]
        self._lo = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self._hi = np.array([b[1] for b in boxes]).reshape(-1, 3)

    @property
    def has_static(self) -> bool:
        """Whether static shapes were given (fleet batching then evaluates per vehicle)."""
        return bool(self._static)

    def _near_static(self, pos: np.ndarray) -> list[Shape]:
        """Shapes whose bounding box is within range (a lower bound on the true distance)."""
        if not self._static:
            return []
        gap = np.maximum(np.maximum(self._lo - pos, pos - self._hi), 0.0)
        near = np.nonzero(np.linalg.norm(gap, axis=1) < self.params.obstacle_range_m)[0]
        return [self._static[i] for i in near]

    def obstacle_term(self, pos: np.ndarray, shapes: list[Shape]) -> np.ndarray:
        """Repulsion from the closest point of each shape (sign-corrected inside a solid)."""
        p = self.params
        if not shapes:
            return np.zeros(3)
        closest = np.vstack([s.closest_point(pos[None, :]) for s in shapes])
        inside = np.array([s.signed_distance(pos[None, :])[0] < 0 for s in shapes])
        v_dir = np.where(inside[:, None], closest - pos, pos - closest)
        return repulsion(v_dir, p.obstacle_intensity, p.obstacle_range_m, p.form).sum(axis=0)

    def moving_term(self, pos: np.ndarray, moving: list) -> np.ndarray:
        """Repulsion from observed moving obstacles (``ObstacleObservation``): spheres
        vectorised (closest point c + r·unit(p − c)), cylinders through their shape."""
        p = self.params
        spheres = [o for o in moving if o.height_m is None]
        out = np.zeros(3)
        if spheres:
            c = np.array([o.pos_ned_m for o in spheres], float)
            r = np.array([o.radius_m for o in spheres], float)
            d = pos - c
            length = np.sqrt(np.einsum("mi,mi->m", d, d))
            if not np.any(np.abs(length - r) < p.obstacle_range_m):
                spheres = []
        if spheres:
            unit = np.where(length[:, None] > 0, d / np.where(length > 0, length, 1.0)[:, None],
                            np.array([1.0, 0.0, 0.0]))
            # V_dir = p − closest outside, closest − p inside: both unit·|dist to surface|.
            v_dir = unit * np.abs(length - r)[:, None]
            out += repulsion(v_dir, p.obstacle_intensity, p.obstacle_range_m, p.form).sum(axis=0)
        cyl = [o for o in moving if o.height_m is not None]
        if cyl:
            # Horizontally ≥ range from the surface ⇒ ≥ range in 3D: exactly zero repulsion.
            axis = np.array([o.pos_ned_m[:2] for o in cyl], float)
            gap = np.hypot(*(pos[:2] - axis).T) - np.array([o.radius_m for o in cyl], float)
            cyl = [o for o, g in zip(cyl, gap.tolist(), strict=True) if g < p.obstacle_range_m]
        cylinders = [shape_of(o.pos_ned_m, o.radius_m, o.height_m) for o in cyl]
        return out + self.obstacle_term(pos, cylinders)

    def evaluate(self, pos_ned_m: np.ndarray, goal_ned_m: np.ndarray, moving: list,
                 neighbour_pos_ned_m: np.ndarray) -> FieldTerms:
        """The field at ``pos_ned_m`` (3,) with the goal / slot ``goal_ned_m`` (3,), the
        moving obstacles as observed now (``ObstacleObservation``, or shapes), and neighbour
        positions (M, 3)."""
        p = self.params
        pos = np.asarray(pos_ned_m, float)
        zero = np.zeros(3)
        if not p.enabled:
            return FieldTerms(zero, zero, zero, zero)
        shapes = [m for m in moving if hasattr(m, "closest_point")]
        observed = [m for m in moving if not hasattr(m, "closest_point")]
        obstacle = (self.obstacle_term(pos, self._near_static(pos) + shapes)
                    + self.moving_term(pos, observed))
        nb = np.asarray(neighbour_pos_ned_m, float).reshape(-1, 3)
        vehicle = cohesion = zero
        to_goal = (np.asarray(goal_ned_m, float) - pos).tolist()
        offset_from_slot = math.sqrt(sum(c * c for c in to_goal))
        if len(nb):
            away = pos - nb
            dist = np.sqrt(np.einsum("mi,mi->m", away, away))
            close = dist < p.vehicle_range_m
            if close.any():
                vehicle = repulsion(away[close], p.vehicle_intensity, p.vehicle_range_m,
                                    p.form).sum(axis=0)
            fade = min(max((offset_from_slot - p.cohesion_fade_start_m)
                           / (p.cohesion_fade_full_m - p.cohesion_fade_start_m), 0.0), 1.0)
            if fade > 0.0:
                nearest = int(np.argmin(dist))
                cohesion = fade * attraction_one((-away[nearest]).tolist(),
                                                 p.cohesion_intensity, p.form,
                                                 dis_offset_m=p.cohesion_min_m)
        goal = attraction_one(to_goal, p.goal_intensity, p.form) if offset_from_slot else zero
        return FieldTerms(obstacle, vehicle, cohesion, goal)


def evaluate_many(params: ApfParams, pos_ned_m: np.ndarray, goal_ned_m: np.ndarray,
                  spheres: list, neighbour_pos_ned_m: np.ndarray,
                  not_self: np.ndarray) -> list[FieldTerms]:
    """:meth:`PotentialField.evaluate` for V vehicles at once, for fields without static
    shapes whose moving obstacles are all spheres (``ObstacleObservation`` with no height).

    ``pos_ned_m``, ``goal_ned_m`` (V, 3) finite; ``neighbour_pos_ned_m`` (M, 3);
    ``not_self`` (V, M) False where neighbour m is vehicle v itself (excluded). The same
    terms as the per-vehicle call up to summation order (~1e-16 relative)."""
    p = params
    count = len(pos_ned_m)
    zero = np.zeros((count, 3))
    obstacle = zero
    if spheres:
        c = np.array([o.pos_ned_m for o in spheres], float)
        r = np.array([o.radius_m for o in spheres], float)
        d = pos_ned_m[:, None, :] - c[None]
        length = np.sqrt(np.einsum("vmi,vmi->vm", d, d))
        unit = np.where(length[..., None] > 0,
                        d / np.where(length > 0, length, 1.0)[..., None],
                        np.array([1.0, 0.0, 0.0]))
        v_dir = unit * np.abs(length - r)[..., None]
        obstacle = repulsion(v_dir, p.obstacle_intensity, p.obstacle_range_m, p.form
                             ).reshape(count, -1, 3).sum(axis=1)
    vehicle = cohesion = zero
    to_goal = goal_ned_m - pos_ned_m
    offset = np.sqrt(np.einsum("vi,vi->v", to_goal, to_goal))
    nb = np.asarray(neighbour_pos_ned_m, float).reshape(-1, 3)
    has_nb = not_self.any(axis=1)
    if len(nb) and has_nb.any():
        away = pos_ned_m[:, None, :] - nb[None]
        dist = np.where(not_self, np.sqrt(np.einsum("vmi,vmi->vm", away, away)), np.inf)
        close = dist < p.vehicle_range_m
        rep = repulsion(np.where(close[..., None], away, 0.0), p.vehicle_intensity,
                        p.vehicle_range_m, p.form).reshape(count, -1, 3)
        vehicle = np.where(close[..., None], rep, 0.0).sum(axis=1)
        fade = np.clip((offset - p.cohesion_fade_start_m)
                       / (p.cohesion_fade_full_m - p.cohesion_fade_start_m), 0.0, 1.0)
        fade = np.where(has_nb, fade, 0.0)
        if (fade > 0).any():
            nearest = np.argmin(dist, axis=1)
            to_nearest = -away[np.arange(count), nearest]
            cohesion = fade[:, None] * attraction(to_nearest, p.cohesion_intensity, p.form,
                                                  dis_offset_m=p.cohesion_min_m)
    goal = attraction(to_goal, p.goal_intensity, p.form)
    return [FieldTerms(obstacle[v], vehicle[v], cohesion[v], goal[v]) for v in range(count)]
