"""One vehicle's local planner: planes (Fig 4) + APF (eq.12/13) + MPC (eq.11), combined.

The exact combination. The field's acceleration a_apf at the vehicle's current position is
clipped to a fraction of the MPC's input bounds,

    b = clip(a_apf):  ‖b_xy‖ ≤ f_xy · g·tan(tilt)·cos(π/8),  −f_z·a_up ≤ b_z ≤ f_z·a_down,

the MPC solves eq.11 *without* it (a*_0 … a*_{N−1}), and the bias is added to the first input,

    a_0 = Π_U(a*_0 + β·b),   β = the largest of (1, ½, 0) for which the rolled-out trajectory
                              violates no active plane more than the MPC's own solution does,

where Π_U scales back into the input bounds (octagon for xy, interval for z). The sent
trajectory is the model's rollout of (a_0, a*_1, …): in bounds, and planes kept. Why not give
the bias to the optimiser (e.g. as the centre of the input penalty ‖a_k − b‖²_R)? Because the
MPC then foresees that following b drives it off its reference for the whole horizon and
cancels almost all of it; added to a_0 only, the field acts like a force against the MPC's
feedback, which settles at an offset ≈ b / K_p (K_p ≈ the LQR position gain, ~4–5 s⁻² with the
defaults) — the field shifts the vehicle, the MPC keeps it near its path. With the field off
(or b = 0) the output is exactly eq.11's.
"""

from __future__ import annotations

import math
import time

import numpy as np

from gcs.local_planning.apf import FieldTerms, PotentialField
from gcs.local_planning.mpc import LocalPlan, MpcProblem, MpcSolver
from gcs.local_planning.params import ApfParams, MpcParams
from gcs.local_planning.planes import (
    NeighbourObservation,
    NeighbourTable,
    ObstacleObservation,
    PlaneSet,
    build_planes,
)
from gcs.local_planning.qp import OCTAGON
from gcs.local_planning.reference import sample_many
from gcs.model.geometry import Shape
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory


def clip_bias(mpc: MpcParams, apf: ApfParams, acc_ned_m_s2: np.ndarray) -> np.ndarray:
    """The APF acceleration clipped to its share of the MPC's input bounds (NaN → 0)."""
    x, y, z = (v if math.isfinite(v) else 0.0
               for v in np.asarray(acc_ned_m_s2, float).reshape(3).tolist())
    limit_xy = apf.max_bias_fraction_xy * mpc.acc_xy_max_m_s2 * OCTAGON
    norm_xy = math.hypot(x, y)
    if norm_xy > limit_xy:
        x, y = x * (limit_xy / norm_xy), y * (limit_xy / norm_xy)
    z = min(max(z, -apf.max_bias_fraction_z * mpc.acc_up_max_m_s2),
            apf.max_bias_fraction_z * mpc.acc_down_max_m_s2)
    return np.array([x, y, z])


def finite_obstacle(o: ObstacleObservation) -> bool:
    """All of the observation's numbers finite (a NaN or ±inf anywhere makes the sum so)."""
    total = float(np.sum(o.pos_ned_m)) + float(np.sum(o.vel_ned_m_s)) + float(o.radius_m)
    return math.isfinite(total) and (o.height_m is None or math.isfinite(o.height_m))


class LocalPlanner:
    """MPC + APF for one vehicle. ``step`` never raises on numeric input (see mpc.py).

    ``spec`` is required: the neighbour planes keep exactly this separation (no default)."""

    def __init__(self, spec: SeparationSpec, mpc: MpcParams | None = None,
                 apf: ApfParams | None = None, static_obstacles: tuple[Shape, ...] = (),
                 vehicle_id: int | None = None) -> None:
        if not isinstance(spec, SeparationSpec):
            raise TypeError(f"LocalPlanner needs a SeparationSpec, got {type(spec).__name__}")
        self.mpc_params = mpc or MpcParams()
        self.apf_params = apf or ApfParams()
        self.spec = spec
        self.vehicle_id = vehicle_id
        self.solver = MpcSolver(self.mpc_params)
        self.field = PotentialField(self.apf_params, static_obstacles)
        n = self.mpc_params.horizon_steps
        self._t_rel = self.mpc_params.dt_s * np.arange(n + 1)
        self.last_field: FieldTerms | None = None
        self.last_problem: MpcProblem | None = None  # the QP data of the last step (replayable)
        self._plane_keys: np.ndarray | None = None  # who held each plane slot last step

    def step(self, t_s: float, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
             reference: Trajectory, obstacles: list[ObstacleObservation] = (),
             neighbours: list[NeighbourObservation] | NeighbourTable = ()) -> LocalPlan:
        """Plan from the state at ``t_s`` (seconds) tracking ``reference``.

        Obstacles and neighbours with non-finite data are ignored (they cannot be placed).
        ``neighbours`` may be a :class:`NeighbourTable` built once per tick for time ``t_s``
        (this vehicle's own entry is skipped by ``vehicle_id``).
        """
        t0 = time.perf_counter()
        p = self.mpc_params
        times = t_s + self._t_rel
        ref = sample_many(reference, times)
        obs = [o for o in obstacles if finite_obstacle(o)]
        table = (neighbours if isinstance(neighbours, NeighbourTable) else
                 NeighbourTable.build(list(neighbours), t_s, p.dt_s, p.horizon_steps))
        table = table.without(self.vehicle_id)
        p_pred = self._predicted_positions(times[1:], ref.pos_ned_m[1:])
        planes = build_planes(p_pred, t_s, p.dt_s, obs, table, self.spec, p.obstacle_margin_m,
                              p.neighbour_margin_m, p.max_planes_per_step, p.plane_range_m,
                              self.vehicle_id, self._plane_keys)
        return self.solve_planes(t_s, pos_ned_m, vel_ned_m_s, ref.pos_ned_m, ref.vel_ned_m_s,
                                 planes, obs, table.pos_ned_m, time.perf_counter() - t0)

    def solve_planes(self, t_s: float, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                     ref_pos_ned_m: np.ndarray, ref_vel_ned_m_s: np.ndarray, planes: PlaneSet,
                     obstacles: list[ObstacleObservation], neighbour_pos_ned_m: np.ndarray,
                     build_s: float = 0.0, field: FieldTerms | None = None,
                     field_s: float = 0.0) -> LocalPlan:
        """The rest of :meth:`step` once the planes are built (also fleet.plan_many's per-
        vehicle part): APF bias, then the MPC. ``ref_*`` (N+1, 3) at t + k·dt; obstacles
        finite; neighbour positions (M, 3) without this vehicle; ``build_s`` (seconds) the
        caller's share of building, reported in the stats; ``field``: the potential field
        at this position if the caller evaluated it already (``field_s`` seconds, its share)."""
        self._plane_keys = planes.keys
        t1 = time.perf_counter()
        bias = np.zeros(3)
        pos = np.array(pos_ned_m, float)  # copies: the caller may update its state in place
        vel = np.array(vel_ned_m_s, float)
        if self.apf_params.enabled and math.isfinite(float(np.sum(pos))):
            self.last_field = field if field is not None else self.field.evaluate(
                pos, ref_pos_ned_m[0], obstacles, neighbour_pos_ned_m)
            bias = clip_bias(self.mpc_params, self.apf_params, self.last_field.total)
        t2 = time.perf_counter()
        self.last_problem = MpcProblem(t_s, pos, vel, ref_pos_ned_m, ref_vel_ned_m_s, planes,
                                       bias)
        return self.solver.solve(self.last_problem, extra_build_s=build_s,
                                 apf_s=t2 - t1 + field_s)

    @property
    def plane_keys(self) -> np.ndarray | None:
        """Who held each plane slot last step (for the next step's incumbency)."""
        return self._plane_keys

    def _predicted_positions(self, times: np.ndarray, ref_pos: np.ndarray) -> np.ndarray:
        """Where the vehicle will be at steps 1..N: the previous plan, else the reference.

        The previous plan sits on its own uniform grid t_0 + k·dt, so this interpolates
        linearly between its samples (exact at whole-step shifts; the planes only need a
        linearisation point) and continues at the last velocity past its end.
        """
        last = self.solver.last_plan
        if last is None or last.expired(float(times[0])):
            return ref_pos
        dt = self.mpc_params.dt_s
        f = (times - last.t_start_s) / dt
        n = len(last.t_s) - 1
        i = np.minimum(f.astype(np.int64), n - 1)
        w = (f - i)[:, None]
        pos = last.pos_ned_m
        out = pos[i] * (1.0 - w) + pos[i + 1] * w
        late = f > n
        if late.any():
            out[late] = pos[-1] + last.vel_ned_m_s[-1] * ((f[late] - n) * dt)[:, None]
        return out
