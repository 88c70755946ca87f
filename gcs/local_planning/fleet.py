"""Many vehicles' local planning at one tick, with the plane construction batched.

A worker plans all its vehicles at the same instant. ``LocalPlanner.step`` builds each
vehicle's planes with ~50 numpy calls on (M, N, 3) arrays; on small arrays numpy's per-call
overhead dominates, so :func:`plan_many` does the same construction *once for the fleet* on
(V, M, N, 3) arrays — reference sampling, predicted positions, obstacle and neighbour
candidate planes, shortlist, selection — and then runs each vehicle's APF + MPC
(``LocalPlanner.solve_planes``). The result is the same as calling ``step`` per vehicle
(tests/gcs/test_fleet.py checks it to solver tolerance), including each planner's state
(plane-slot incumbency, warm start, last plan).

:class:`FleetStep` exposes the two phases so a benchmark can time them: ``FleetStep.build``
(shared) and ``FleetStep.plan(i)`` (vehicle i's own part).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs.local_planning.apf import FieldTerms, evaluate_many
from gcs.local_planning.blend import LocalPlanner, finite_obstacle
from gcs.local_planning.mpc import LocalPlan
from gcs.local_planning.planes import (
    FALLBACK_NORMAL,
    INCUMBENT_BONUS_M,
    NEIGHBOUR_KEY_BASE,
    NEIGHBOUR_SHORTLIST,
    NO_KEY,
    NeighbourObservation,
    NeighbourTable,
    ObstacleObservation,
    PlaneSet,
    neighbour_planes,
    obstacle_planes,
    shortlist,
    slots_for,
)
from gcs.local_planning.reference import hermite
from gcs.model.trajectory import Trajectory


@dataclass(frozen=True)
class FleetPlanes:
    """Selected planes of V vehicles: the fields of :class:`PlaneSet` with a leading V axis."""

    normals: np.ndarray  # (V, N, P, 3)
    offsets: np.ndarray  # (V, N, P)
    active: np.ndarray  # (V, N, P)
    anchors: np.ndarray  # (V, N, P, 3)
    clearances: np.ndarray  # (V, N, P)
    reusable: np.ndarray  # (V, N, P)
    keys: np.ndarray  # (V, P)

    @classmethod
    def empty(cls, vehicles: int, steps: int, planes: int) -> FleetPlanes:
        shape = (vehicles, steps, planes)
        return cls(np.broadcast_to(FALLBACK_NORMAL, (*shape, 3)).copy(), np.zeros(shape),
                   np.zeros(shape, bool), np.zeros((*shape, 3)), np.zeros(shape),
                   np.zeros(shape, bool), np.full((vehicles, planes), NO_KEY, dtype=np.int64))

    def of(self, v: int) -> PlaneSet:
        return PlaneSet(self.normals[v], self.offsets[v], self.active[v], self.anchors[v],
                        self.clearances[v], self.reusable[v], self.keys[v])


def sample_references(references: Sequence[Trajectory], times: np.ndarray,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (V, T, 3) of each reference at ``times`` (T,): exactly
    ``reference.sample_many`` (hold outside the span), trajectories of equal length at once."""
    out_p = np.empty((len(references), len(times), 3))
    out_v = np.empty_like(out_p)
    by_length: dict[int, list[int]] = {}
    for i, ref in enumerate(references):
        by_length.setdefault(len(ref.t_s), []).append(i)
    for length, rows in by_length.items():
        t_s = np.array([references[i].t_s for i in rows])
        pos = np.array([references[i].pos_ned_m for i in rows])
        vel = np.array([references[i].vel_ned_m_s for i in rows])
        t = np.clip(times[None, :], t_s[:, :1], t_s[:, -1:])  # (R, T)
        if length == 1:
            out_p[rows] = pos
            out_v[rows] = vel
            continue
        k = np.clip((t_s[:, None, :] <= t[:, :, None]).sum(axis=2) - 1, 0, length - 2)
        r = np.arange(len(rows))[:, None]
        h = (t_s[r, k + 1] - t_s[r, k])[..., None]
        u = (t - t_s[r, k])[..., None] / h
        v0, v1 = vel[r, k], vel[r, k + 1]
        out_p[rows] = hermite(u, h, pos[r, k], pos[r, k + 1], v0, v1)
        out_v[rows] = (1 - u) * v0 + u * v1
    return out_p, out_v


def predicted_positions(planners: Sequence[LocalPlanner], times: np.ndarray,
                        ref_pos: np.ndarray) -> np.ndarray:
    """(V, N, 3) as ``LocalPlanner._predicted_positions`` for every planner at once."""
    out = np.array(ref_pos, float)
    lasts = [(v, pl.solver.last_plan) for v, pl in enumerate(planners)]
    lasts = [(v, last) for v, last in lasts
             if last is not None and not last.expired(float(times[0]))]
    if not lasts:
        return out
    rows = [v for v, _ in lasts]
    pos = np.array([last.pos_ned_m for _, last in lasts])  # (L, N+1, 3)
    vel_end = np.array([last.vel_ned_m_s[-1] for _, last in lasts])
    t0 = np.array([last.t_start_s for _, last in lasts])
    dt = planners[0].mpc_params.dt_s
    f = (times[None, :] - t0[:, None]) / dt
    n = pos.shape[1] - 1
    i = np.minimum(f.astype(np.int64), n - 1)
    w = (f - i)[..., None]
    r = np.arange(len(rows))[:, None]
    interp = pos[r, i] * (1.0 - w) + pos[r, i + 1] * w
    late = (f > n)[..., None]
    ahead = pos[:, -1:, :] + vel_end[:, None, :] * ((f - n) * dt)[..., None]
    out[rows] = np.where(late, ahead, interp)
    return out


def _obstacle_arrays(lists: list[list[ObstacleObservation]], shared: int):
    """Padded (V, M) obstacle data and a pad mask (True = no obstacle in that entry); when
    every list is just the ``shared`` first entries, one (M,) set broadcast to all."""
    v, m = len(lists), max(len(x) for x in lists)
    if m == shared:
        obs = lists[0]
        pos = np.array([o.pos_ned_m for o in obs], float)
        vel = np.array([o.vel_ned_m_s for o in obs], float)
        radius = np.array([o.radius_m for o in obs], float)
        height = np.array([np.nan if o.height_m is None else o.height_m for o in obs], float)
        return (np.broadcast_to(pos, (v, m, 3)), np.broadcast_to(vel, (v, m, 3)),
                np.broadcast_to(radius, (v, m)), np.broadcast_to(height, (v, m)),
                np.zeros((v, m), bool))
    pos, vel = np.zeros((v, m, 3)), np.zeros((v, m, 3))
    radius, height = np.ones((v, m)), np.full((v, m), np.nan)
    pad = np.ones((v, m), bool)
    for i, obs in enumerate(lists):
        for j, o in enumerate(obs):
            pos[i, j], vel[i, j], radius[i, j] = o.pos_ned_m, o.vel_ned_m_s, o.radius_m
            height[i, j] = np.nan if o.height_m is None else o.height_m
            pad[i, j] = False
    return pos, vel, radius, height, pad


class FleetStep:
    """One tick of many planners: shared vectorised build, then per-vehicle solves."""

    def __init__(self, planners: Sequence[LocalPlanner], t_s: float, pos_ned_m: np.ndarray,
                 vel_ned_m_s: np.ndarray, references: Sequence[Trajectory],
                 obstacles: Sequence[ObstacleObservation] = (),
                 neighbours: Sequence[NeighbourObservation] | NeighbourTable = (),
                 own_obstacles: Sequence[Sequence[ObstacleObservation]] | None = None) -> None:
        """Build every vehicle's planes for time ``t_s`` (s). ``pos``/``vel`` (V, 3) NED;
        ``obstacles`` seen by all, ``own_obstacles[v]`` by vehicle v only (appended, as
        ``step(..., obstacles=shared + own)``). Planners must share MPC params and spec."""
        t0 = time.perf_counter()
        self.planners = list(planners)
        first = self.planners[0]
        for pl in self.planners[1:]:
            if pl.mpc_params != first.mpc_params or pl.spec != first.spec:
                raise ValueError("plan_many needs planners with the same MpcParams and spec")
        p, count = first.mpc_params, len(self.planners)
        if len(references) != count or len(pos_ned_m) != count or len(vel_ned_m_s) != count:
            raise ValueError(f"plan_many: {count} planners but {len(references)} references, "
                             f"{len(pos_ned_m)} positions, {len(vel_ned_m_s)} velocities")
        self.t_s = t_s
        # Copies: the caller may update its state arrays while the vehicles are planned.
        self.pos = np.array(pos_ned_m, float).reshape(count, 3)
        self.vel = np.array(vel_ned_m_s, float).reshape(count, 3)
        times = t_s + p.dt_s * np.arange(p.horizon_steps + 1)
        self.ref_pos, self.ref_vel = sample_references(references, times)
        shared = [o for o in obstacles if finite_obstacle(o)]
        self._shared_obstacles = len(shared)
        self.obstacles = [shared + [o for o in (own_obstacles[v] if own_obstacles else ())
                                    if finite_obstacle(o)] for v in range(count)]
        table = (neighbours if isinstance(neighbours, NeighbourTable) else
                 NeighbourTable.build(list(neighbours), t_s, p.dt_s, p.horizon_steps))
        if table.predicted_ned_m.shape[1] != p.horizon_steps or abs(table.t_s - t_s) > 1e-9:
            raise ValueError(f"neighbour table for t={table.t_s} does not match t={t_s}")
        self.table = table
        self.own_ids = np.array([-1 if pl.vehicle_id is None else pl.vehicle_id
                                 for pl in self.planners], dtype=np.int64)
        p_pred = predicted_positions(self.planners, times[1:], self.ref_pos[:, 1:])
        self.planes = self._planes(p_pred)
        t1 = time.perf_counter()
        self.shared_s = t1 - t0  # wall seconds of the shared build
        self.fields = self._fields(shared, own_obstacles)
        self.fields_s = time.perf_counter() - t1

    def _fields(self, shared: list[ObstacleObservation],
                own_obstacles: Sequence[Sequence[ObstacleObservation]] | None,
                ) -> dict[int, FieldTerms]:
        """The potential field of every vehicle with a finite position, in one pass, when
        the fleet allows it (same ApfParams, no static shapes, only shared sphere
        obstacles); else {} and each vehicle evaluates its own."""
        params = self.planners[0].apf_params
        if (not params.enabled or any(pl.apf_params != params or pl.field.has_static
                                      for pl in self.planners)
                or (own_obstacles and any(own_obstacles))
                or any(o.height_m is not None for o in shared)):
            return {}
        pos = np.asarray(self.pos, float)
        rows = np.nonzero(np.isfinite(pos.sum(axis=1)))[0]
        if not len(rows):
            return {}
        not_self = self.table.ids[None, :] != self.own_ids[rows, None]
        terms = evaluate_many(params, pos[rows], self.ref_pos[rows, 0], shared,
                              self.table.pos_ned_m, not_self)
        return dict(zip(rows.tolist(), terms, strict=True))

    def _planes(self, p_veh: np.ndarray) -> FleetPlanes:
        """build_planes for every vehicle: candidates on (V, C, N) arrays, then selection."""
        first = self.planners[0]
        p, spec = first.mpc_params, first.spec
        count, steps = p_veh.shape[:2]
        t_rel = p.dt_s * np.arange(1, steps + 1)
        parts = []
        if max(len(x) for x in self.obstacles):
            pos, vel, radius, height, pad = _obstacle_arrays(self.obstacles, self._shared_obstacles)
            centre = pos[:, :, None, :] + vel[:, :, None, :] * t_rel[None, None, :, None]
            clearance = spec.clearance_m(p.obstacle_margin_m)
            n, b = obstacle_planes(p_veh[:, None], centre, radius, height, clearance)
            dist = (n * p_veh[:, None]).sum(axis=-1) - b + clearance
            dist[pad] = np.inf
            clear = np.broadcast_to((radius + clearance)[..., None], b.shape)
            keys = np.broadcast_to(np.arange(radius.shape[1], dtype=np.int64), radius.shape)
            parts.append((n, b, dist, centre, clear, ~np.isfinite(height), keys))
        table = self.table
        if len(table.ids):
            q_all = table.predicted_ned_m
            diff = p_veh[:, None] - q_all[None]
            dist = np.sqrt(np.einsum("...i,...i->...", diff, diff))  # (V, M, N)
            dist[table.ids[None, :] == self.own_ids[:, None]] = np.inf  # never oneself
            near = shortlist(dist.min(axis=2), p.max_planes_per_step * NEIGHBOUR_SHORTLIST)
            r = np.arange(count)[:, None]
            q, dist, ids = q_all[near], dist[r, near], table.ids[near]
            sign = np.where(ids > self.own_ids[:, None], 1.0, -1.0)  # planes.tie_signs
            n, b = neighbour_planes(p_veh[:, None], q, spec, p.neighbour_margin_m, sign)
            mid = 0.5 * (p_veh[:, None] + q)
            half = b - np.einsum("...i,...i->...", n, mid)
            parts.append((n, b, dist, mid, half, np.ones(ids.shape, bool),
                          NEIGHBOUR_KEY_BASE + ids))
        out = FleetPlanes.empty(count, steps, p.max_planes_per_step)
        if not parts:
            return out
        normals, offsets, dist, anchors, clear, reusable, keys = (
            np.concatenate(f, axis=1) for f in zip(*parts, strict=True))
        self._select(out, normals, offsets, dist, anchors, clear, reusable, keys, p_veh)
        return out

    def _select(self, out: FleetPlanes, normals, offsets, dist, anchors, clear, reusable, keys,
                p_veh) -> None:
        """planes.select_planes for every vehicle (scores vectorised, slots per vehicle)."""
        p = self.planners[0].mpc_params
        p_max = p.max_planes_per_step
        previous = np.array([np.full(p_max, NO_KEY, dtype=np.int64) if pl.plane_keys is None
                             else pl.plane_keys for pl in self.planners])
        margin = ((normals * p_veh[:, None]).sum(axis=-1) - offsets).min(axis=2)
        margin = margin - INCUMBENT_BONUS_M * (keys[:, :, None] == previous[:, None, :]).any(2)
        score = np.where(dist.min(axis=2) <= p.plane_range_m, margin, np.inf)
        chosen = np.argsort(score, axis=1, kind="stable")[:, :p_max]
        finite = np.isfinite(np.take_along_axis(score, chosen, axis=1)).tolist()
        chosen_keys = np.take_along_axis(keys, chosen, axis=1).tolist()
        prev, chosen = previous.tolist(), chosen.tolist()
        vi, si, ci = [], [], []
        for v in range(len(chosen)):  # ≤ P entries each: slot bookkeeping in Python
            picks = [c for c, ok in zip(chosen[v], finite[v], strict=True) if ok]
            if picks:
                ks = [k for k, ok in zip(chosen_keys[v], finite[v], strict=True) if ok]
                vi += [v] * len(picks)
                si += slots_for(ks, prev[v])
                ci += picks
        if not vi:
            return
        vi, si, ci = np.array(vi), np.array(si), np.array(ci)
        out.normals[vi, :, si] = normals[vi, ci]
        out.offsets[vi, :, si] = offsets[vi, ci]
        out.active[vi, :, si] = True
        out.anchors[vi, :, si] = anchors[vi, ci]
        out.clearances[vi, :, si] = clear[vi, ci]
        out.reusable[vi, :, si] = reusable[vi, ci][:, None]
        out.keys[vi, si] = keys[vi, ci]

    def plan(self, v: int) -> LocalPlan:
        """Vehicle v's APF + MPC (its share of the shared build counted in its build_s)."""
        planner = self.planners[v]
        others = self.table.pos_ned_m[self.table.ids != self.own_ids[v]]
        count = len(self.planners)
        return planner.solve_planes(self.t_s, self.pos[v], self.vel[v], self.ref_pos[v],
                                    self.ref_vel[v], self.planes.of(v), self.obstacles[v],
                                    others, self.shared_s / count, self.fields.get(v),
                                    self.fields_s / count)


def plan_many(planners: Sequence[LocalPlanner], t_s: float, pos_ned_m: np.ndarray,
              vel_ned_m_s: np.ndarray, references: Sequence[Trajectory],
              obstacles: Sequence[ObstacleObservation] = (),
              neighbours: Sequence[NeighbourObservation] | NeighbourTable = (),
              own_obstacles: Sequence[Sequence[ObstacleObservation]] | None = None,
              ) -> list[LocalPlan]:
    """``[planners[v].step(t_s, pos[v], vel[v], references[v], obstacles + own[v],
    neighbours) for v]`` with the plane construction batched (see the module docstring)."""
    fleet = FleetStep(planners, t_s, pos_ned_m, vel_ned_m_s, references, obstacles,
                      neighbours, own_obstacles)
    return [fleet.plan(v) for v in range(len(fleet.planners))]
