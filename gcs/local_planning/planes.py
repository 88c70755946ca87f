"""Moving obstacles and neighbours → separating half-planes per predicted step (the paper's Fig 4).

For predicted step k (time t + k·dt) a plane n_kᵀ p_k ≥ b_k separates the vehicle's predicted
position from the obstacle's predicted position:

* **Obstacles** (sphere, or vertical cylinder standing on its base) are predicted at constant
  velocity from their observed state. With c_k the closest point of the predicted solid to the
  vehicle's predicted position p̂_k, n_k = unit(p̂_k − c_k) and b_k = n_kᵀ c_k + d, where
  d = ``SeparationSpec.clearance_m(margin)`` (vehicle radius + margin). For a sphere this is
  n_kᵀ o_k + (r_obs + r_veh + margin): the plane tangent to the safety sphere, exactly Fig 4.
  Since n_k supports the convex solid at c_k, every point on the allowed side is at least d
  from the solid.
* **Neighbours** (reciprocal): each vehicle takes half the separation. With q̂_k the neighbour's
  prediction (its published trajectory, else constant velocity), the plane passes at half the
  separation beyond the midpoint: n_kᵀ p_k ≥ n_kᵀ (p̂_k + q̂_k)/2 + s/2. If both vehicles keep
  their half, n_kᵀ (p_k − q_k) ≥ s. The separation spec's cylinder (horizontal_m, or vertical_m
  when horizontally closer — downwash) becomes one plane: a *vertical* plane with horizontal
  normal and s = horizontal_m when the pair is side by side, a *horizontal* plane with normal ±z
  and s = vertical_m when stacked (``SeparationSpec.stacked`` picks the dominant term,
  ``dominant_m`` of the spec inflated by the neighbour margin gives s). Either plane alone
  implies ``SeparationSpec.ratio ≥ 1``.

Everything is vectorised over (candidates, steps); at most ``max_planes`` candidates (the
nearest by plane margin) get a plane, so the QP's sparsity stays fixed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.local_planning.reference import sample_stack
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import MovingObstacle

_EPS = 1e-9
NO_KEY = -1
NEIGHBOUR_KEY_BASE = 1 << 32  # slot keys: obstacle i → i, neighbour id → base + id
# A candidate that held a slot last step keeps it against newcomers less than this much
# closer (metres of plane margin): ties between equidistant neighbours must not flip the
# slot (and the matrix) every step.
INCUMBENT_BONUS_M = 0.05
NEIGHBOUR_SHORTLIST = 2  # neighbours considered for planes: this many × max_planes, nearest
FALLBACK_NORMAL = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class ObstacleObservation:
    """A moving obstacle as observed: sphere centre or cylinder base centre, NED."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    radius_m: float
    height_m: float | None = None  # None = sphere; else a cylinder from its base upwards

    @classmethod
    def of(cls, obstacle: MovingObstacle, t_s: float) -> ObstacleObservation:
        """Observe ``obstacle`` at sim time ``t_s`` (position and velocity)."""
        return cls(obstacle.position_at(t_s), obstacle.velocity_at(t_s), obstacle.radius_m,
                   obstacle.height_m)


@dataclass(frozen=True)
class NeighbourObservation:
    """Another vehicle: its state and, when it publishes one, its planned trajectory."""

    vehicle_id: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    trajectory: Trajectory | None = None


@dataclass(frozen=True)
class PlaneSet:
    """Planes n·p_k ≥ b for steps k = 1..N: normals (N, P, 3), offsets (N, P), active (N, P).

    For spheres and neighbours the plane is ``n·p ≥ n·anchor + clearance`` for *any* unit n of
    its kind (any direction for a sphere; any horizontal, or ±z, for a neighbour), so the
    solver may keep a slightly older normal and recompute the offset from ``anchors`` and
    ``clearances`` (``reusable``); a cylinder's offset depends on n nonlinearly (not reusable).
    """

    normals: np.ndarray
    offsets: np.ndarray
    active: np.ndarray
    anchors: np.ndarray  # (N, P, 3)
    clearances: np.ndarray  # (N, P)
    reusable: np.ndarray  # (N, P) bool
    keys: np.ndarray  # (P,) which obstacle / neighbour holds each slot (NO_KEY = none)

    @classmethod
    def empty(cls, steps: int, max_planes: int) -> PlaneSet:
        normals = np.broadcast_to(FALLBACK_NORMAL, (steps, max_planes, 3)).copy()
        zeros = np.zeros((steps, max_planes))
        no = np.zeros((steps, max_planes), bool)
        return cls(normals, zeros, no, np.zeros((steps, max_planes, 3)), zeros.copy(), no.copy(),
                   np.full(max_planes, NO_KEY, dtype=np.int64))

    def margins(self, pos_ned_m: np.ndarray) -> np.ndarray:
        """(N, P) n·p_k − b for positions (N, 3); +inf on inactive slots. ≥ 0 = satisfied."""
        m = np.einsum("kpi,ki->kp", self.normals, pos_ned_m) - self.offsets
        return np.where(self.active, m, np.inf)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along the last axis and a mask of the degenerate (zero) ones."""
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    bad = n[..., 0] < _EPS
    return np.where(bad[..., None], 0.0, v / np.where(n < _EPS, 1.0, n)), bad


def sphere_planes(p_veh: np.ndarray, centre: np.ndarray, radius: np.ndarray,
                  clearance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Normals (M, N, 3) and offsets (M, N) for spheres: n = unit(p − c), b = n·c + r + d."""
    n_sph, bad = _unit(p_veh - centre)
    n_sph[bad] = FALLBACK_NORMAL
    offset = np.einsum("...i,...i->...", n_sph, centre) + (radius[..., None] + clearance_m)
    return n_sph, offset


def obstacle_planes(p_veh: np.ndarray, centre: np.ndarray, radius: np.ndarray,
                    height: np.ndarray, clearance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Planes keeping p_veh ``clearance_m`` outside spheres / vertical cylinders.

    ``p_veh`` (N, 3) predicted vehicle positions; ``centre`` (M, N, 3) predicted sphere centres
    or cylinder base centres; ``radius`` (M,); ``height`` (M,), NaN for a sphere. Returns
    normals (M, N, 3) and offsets (M, N) with n·p ≥ b on the allowed side. Batches over
    vehicles work the same with a leading axis: p_veh (V, 1, N, 3), centre (V, M, N, 3),
    radius and height (V, M).
    """
    is_cyl = np.isfinite(height)[..., None]
    if not is_cyl.any():
        return sphere_planes(p_veh, centre, radius, clearance_m)
    p = np.broadcast_to(p_veh, centre.shape)  # (V, M, N, 3) batches: centre pre-broadcast
    r = radius[..., None, None]
    # Sphere: outward normal from the centre (also right when p is inside); at the centre,
    # FALLBACK_NORMAL, as in sphere_planes (so cp_sph stays on the surface).
    n_sph, at_centre = _unit(p - centre)
    n_sph[at_centre] = FALLBACK_NORMAL
    cp_sph = centre + r * n_sph
    # Cylinder: closest point by clamping radially and in height.
    d_ne = p[..., :2] - centre[..., :2]
    u_ne, on_axis = _unit(d_ne)
    u_ne[on_axis] = FALLBACK_NORMAL[:2]  # on the axis: any radial direction is nearest
    rr = np.linalg.norm(d_ne, axis=-1)
    z_bot = centre[..., 2]
    z_top = z_bot - np.where(np.isfinite(height), height, 0.0)[..., None]
    cp_cyl = np.concatenate([
        centre[..., :2] + u_ne * np.minimum(rr, radius[..., None])[..., None],
        np.clip(p[..., 2], z_top, z_bot)[..., None]], axis=-1)
    n_out, inside = _unit(p - cp_cyl)
    # Inside the cylinder: the nearest face's outward normal.
    to_side = radius[..., None] - rr
    to_top = p[..., 2] - z_top
    to_bot = z_bot - p[..., 2]
    side_n = np.concatenate([u_ne, np.zeros_like(rr)[..., None]], axis=-1)
    face = np.argmin(np.stack([to_side, to_top, to_bot], axis=-1), axis=-1)
    up = np.array([0.0, 0.0, -1.0])
    n_in = np.where((face == 0)[..., None], side_n, np.where((face == 1)[..., None], up, -up))
    n_cyl = np.where(inside[..., None], n_in, n_out)
    cp_in = np.where((face == 0)[..., None], centre + np.concatenate(
        [u_ne * radius[..., None, None], (p[..., 2] - centre[..., 2])[..., None]], axis=-1),
        np.where((face == 1)[..., None], np.concatenate([p[..., :2], z_top[..., None]], -1),
                 np.concatenate([p[..., :2], z_bot[..., None]], -1)))
    cp_cyl = np.where(inside[..., None], cp_in, cp_cyl)
    normal = np.where(is_cyl[..., None], n_cyl, n_sph)
    closest = np.where(is_cyl[..., None], cp_cyl, cp_sph)
    # Every normal is a unit vector here: n_sph and u_ne have their fallbacks, a cylinder's
    # n_out is only used outside it (p ≠ its closest point) and n_in is a face normal.
    offset = np.einsum("...i,...i->...", normal, closest) + clearance_m
    return normal, offset


def neighbour_planes(p_veh: np.ndarray, q_nb: np.ndarray, spec: SeparationSpec,
                     margin_m: float, tie_sign: np.ndarray | None = None,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Reciprocal half-separation planes against neighbours predicted at ``q_nb`` (M, N, 3).

    ``tie_sign`` (M,) ±1 orients the normal when the two predictions coincide; the two
    vehicles of a pair must pass opposite signs (``tie_signs`` derives them from the ids).
    """
    p = np.broadcast_to(p_veh, q_nb.shape)
    sign = np.ones(q_nb.shape[0]) if tie_sign is None else np.asarray(tie_sign, float)
    d = p - q_nb
    d_n, d_e, d_d = d[..., 0], d[..., 1], d[..., 2]
    d_h = np.hypot(d_n, d_e)
    stacked = spec.stacked(d_h, d_d)
    flat_bad = d_h < _EPS  # horizontally coincident: ±FALLBACK_NORMAL (north) by tie sign
    safe = np.where(flat_bad, 1.0, d_h)
    # Stacked: (0, 0, ±1); else the horizontal unit vector of d.
    normal = np.empty_like(d)
    normal[..., 0] = np.where(stacked, 0.0, np.where(flat_bad, sign[..., None], d_n / safe))
    normal[..., 1] = np.where(stacked | flat_bad, 0.0, d_e / safe)
    normal[..., 2] = np.where(stacked, np.where(d_d >= 0, 1.0, -1.0), 0.0)
    sep = spec.inflated(margin_m).dominant_m(stacked)
    mid = 0.5 * (p + q_nb)
    offset = np.einsum("...i,...i->...", normal, mid) + 0.5 * sep
    return normal, offset


def tie_signs(own_id: int | None, neighbour_ids: np.ndarray) -> np.ndarray:
    """+1 towards neighbours with a larger id, −1 towards smaller ones (antisymmetric)."""
    me = -1 if own_id is None else own_id
    return np.where(np.asarray(neighbour_ids) > me, 1.0, -1.0)


def predict_obstacles(obstacles: list[ObstacleObservation], t_rel_s: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant-velocity prediction: centres (M, N, 3), radii (M,), heights (M,) NaN=sphere."""
    pos = np.array([o.pos_ned_m for o in obstacles], float).reshape(-1, 3)
    vel = np.array([o.vel_ned_m_s for o in obstacles], float).reshape(-1, 3)
    radius = np.array([o.radius_m for o in obstacles], float)
    height = np.array([np.nan if o.height_m is None else o.height_m for o in obstacles], float)
    return pos[:, None, :] + vel[:, None, :] * t_rel_s[None, :, None], radius, height


@dataclass(frozen=True)
class NeighbourTable:
    """All neighbours predicted once for the shared step times t + k·dt, k = 1..N.

    A worker planning many vehicles at the same tick builds this once and hands it to every
    vehicle's planner (each skips its own id), instead of re-sampling every neighbour's
    trajectory per vehicle.
    """

    t_s: float
    ids: np.ndarray  # (M,)
    pos_ned_m: np.ndarray  # (M, 3) now
    vel_ned_m_s: np.ndarray  # (M, 3) now
    predicted_ned_m: np.ndarray  # (M, N, 3)

    @classmethod
    def build(cls, neighbours: list[NeighbourObservation], t_s: float, dt_s: float,
              steps: int) -> NeighbourTable:
        """Predict from published trajectories when present, else at constant velocity."""
        good = [nb for nb in neighbours
                if np.all(np.isfinite(nb.pos_ned_m)) and np.all(np.isfinite(nb.vel_ned_m_s))]
        times = t_s + dt_s * np.arange(1, steps + 1)
        ids = np.array([nb.vehicle_id for nb in good], dtype=np.int64)
        pos = np.array([nb.pos_ned_m for nb in good], float).reshape(-1, 3)
        vel = np.array([nb.vel_ned_m_s for nb in good], float).reshape(-1, 3)
        return cls(t_s, ids, pos, vel, predict_neighbours(good, times, t_s))

    def without(self, vehicle_id: int | None) -> NeighbourTable:
        if vehicle_id is None or not np.any(self.ids == vehicle_id):
            return self
        keep = self.ids != vehicle_id
        return NeighbourTable(self.t_s, self.ids[keep], self.pos_ned_m[keep],
                              self.vel_ned_m_s[keep], self.predicted_ned_m[keep])


def predict_neighbours(neighbours: list[NeighbourObservation], t_abs_s: np.ndarray,
                       t_now_s: float) -> np.ndarray:
    """(M, N, 3): each neighbour's published trajectory if it has one, else constant velocity.

    Trajectories with the same number of samples are sampled together in one numpy pass.
    """
    out = np.empty((len(neighbours), len(t_abs_s), 3))
    rel = (t_abs_s - t_now_s)[:, None]
    by_length: dict[int, list[int]] = {}
    for i, nb in enumerate(neighbours):  # loop over neighbours, never over steps
        if nb.trajectory is not None and not nb.trajectory.expired(t_now_s):
            by_length.setdefault(len(nb.trajectory.t_s), []).append(i)
        else:
            out[i] = np.asarray(nb.pos_ned_m, float) + np.asarray(nb.vel_ned_m_s, float) * rel
    for rows in by_length.values():
        trajs = [neighbours[i].trajectory for i in rows]
        out[rows] = sample_stack(np.array([t.t_s for t in trajs]),
                                 np.array([t.pos_ned_m for t in trajs]),
                                 np.array([t.vel_ned_m_s for t in trajs]), t_abs_s)
    return out


@dataclass(frozen=True)
class Candidates:
    """Planes for M candidates over N steps, before selection (see :class:`PlaneSet`)."""

    normals: np.ndarray  # (M, N, 3)
    offsets: np.ndarray  # (M, N)
    distance: np.ndarray  # (M, N) vehicle → candidate, for the range test
    anchors: np.ndarray  # (M, N, 3)
    clearances: np.ndarray  # (M, N)
    reusable: np.ndarray  # (M,) bool
    keys: np.ndarray  # (M,) int64


def shortlist(min_dist: np.ndarray, keep: int) -> np.ndarray:
    """Indices of the ``keep`` smallest entries along the last axis, in their original
    order; ties go to the lower index (deterministic, so a batch over vehicles that masks
    each vehicle's own entry with +inf picks exactly what the per-vehicle call picks)."""
    return np.sort(np.argsort(min_dist, axis=-1, kind="stable")[..., :keep], axis=-1)


def assign_slots(chosen_keys: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Slot of each chosen key: its previous slot if it had one, else the first free one."""
    return np.array(slots_for(chosen_keys.tolist(), previous.tolist()), dtype=np.int64)


def slots_for(keys: list[int], prev: list[int]) -> list[int]:
    """:func:`assign_slots` on plain lists (≤ P, a few, entries)."""
    slots = [prev.index(k) if k in prev else -1 for k in keys]
    free = [j for j in range(len(prev)) if j not in slots]
    return [j if j >= 0 else free.pop(0) for j in slots]


def select_planes(cand: Candidates, p_veh: np.ndarray, max_planes: int, range_m: float,
                  previous_keys: np.ndarray | None = None) -> PlaneSet:
    """Keep the ``max_planes`` in-range candidates with the smallest worst-step margin.

    Candidates that held a slot last time (``previous_keys``) keep the same slot, and win
    near-ties (``INCUMBENT_BONUS_M``), so the matrix's normals stay put while nothing changes.
    """
    steps = p_veh.shape[0]
    plane_set = PlaneSet.empty(steps, max_planes)
    if cand.normals.shape[0] == 0:
        return plane_set
    previous = (np.full(max_planes, NO_KEY, dtype=np.int64) if previous_keys is None
                else np.asarray(previous_keys))
    margin = (np.einsum("mki,ki->mk", cand.normals, p_veh) - cand.offsets).min(axis=1)
    margin = margin - INCUMBENT_BONUS_M * (cand.keys[:, None] == previous[None, :]).any(axis=1)
    score = np.where(cand.distance.min(axis=1) <= range_m, margin, np.inf)
    chosen = np.argsort(score, kind="stable")[:max_planes]
    chosen = chosen[np.isfinite(score[chosen])]
    slots = assign_slots(cand.keys[chosen], previous)
    plane_set.normals[:, slots] = np.swapaxes(cand.normals[chosen], 0, 1)
    plane_set.offsets[:, slots] = cand.offsets[chosen].T
    plane_set.active[:, slots] = True
    plane_set.anchors[:, slots] = np.swapaxes(cand.anchors[chosen], 0, 1)
    plane_set.clearances[:, slots] = cand.clearances[chosen].T
    plane_set.reusable[:, slots] = cand.reusable[chosen]
    plane_set.keys[slots] = cand.keys[chosen]
    return plane_set


def build_planes(p_veh: np.ndarray, t_now_s: float, dt_s: float,
                 obstacles: list[ObstacleObservation],
                 neighbours: list[NeighbourObservation] | NeighbourTable,
                 spec: SeparationSpec, obstacle_margin_m: float, neighbour_margin_m: float,
                 max_planes: int, range_m: float, own_id: int | None = None,
                 previous_keys: np.ndarray | None = None) -> PlaneSet:
    """All planes for predicted steps k = 1..N, given predicted vehicle positions (N, 3).

    ``neighbours`` may be a prebuilt :class:`NeighbourTable` for the same t and steps.
    """
    steps = p_veh.shape[0]
    table = (neighbours if isinstance(neighbours, NeighbourTable)
             else NeighbourTable.build(list(neighbours), t_now_s, dt_s, steps))
    if table.predicted_ned_m.shape[1] != steps or abs(table.t_s - t_now_s) > 1e-9:
        raise ValueError(f"neighbour table for t={table.t_s}, {table.predicted_ned_m.shape[1]} "
                         f"steps does not match t={t_now_s}, {steps} steps")
    table = table.without(own_id)
    t_rel = dt_s * np.arange(1, steps + 1)
    parts: list[Candidates] = []
    if obstacles:
        centre, radius, height = predict_obstacles(obstacles, t_rel)
        clearance = spec.clearance_m(obstacle_margin_m)
        n, b = obstacle_planes(p_veh, centre, radius, height, clearance)
        # Range from the solid's surface: n·(p − closest point) = plane margin + clearance.
        dist = np.einsum("mki,ki->mk", n, p_veh) - b + clearance
        clear = np.broadcast_to((radius + clearance)[:, None], b.shape)
        parts.append(Candidates(n, b, dist, centre, clear, ~np.isfinite(height),
                                np.arange(len(obstacles), dtype=np.int64)))
    if len(table.ids):
        q = table.predicted_ned_m
        diff = p_veh - q
        dist = np.sqrt(np.einsum("mki,mki->mk", diff, diff))
        # Only the NEIGHBOUR_SHORTLIST × max_planes closest (over the horizon) can win a slot
        # in practice; building planes for all M neighbours is the costly part.
        keep = max_planes * NEIGHBOUR_SHORTLIST
        ids = table.ids
        if len(ids) > keep:
            near = shortlist(dist.min(axis=1), keep)
            q, dist, ids = q[near], dist[near], ids[near]
        n, b = neighbour_planes(p_veh, q, spec, neighbour_margin_m, tie_signs(own_id, ids))
        mid = 0.5 * (p_veh + q)
        half = b - np.einsum("...i,...i->...", n, mid)
        parts.append(Candidates(n, b, dist, mid, half, np.ones(len(ids), bool),
                                NEIGHBOUR_KEY_BASE + ids))
    if not parts:
        return PlaneSet.empty(steps, max_planes)
    if len(parts) == 1:
        return select_planes(parts[0], p_veh, max_planes, range_m, previous_keys)
    joined = Candidates(*(np.concatenate([getattr(c, f) for c in parts]) for f in (
        "normals", "offsets", "distance", "anchors", "clearances", "reusable", "keys")))
    return select_planes(joined, p_veh, max_planes, range_m, previous_keys)
