"""The MPC of eq.11 on OSQP: set up once, updated and warm started every step, never raising.

``MpcSolver.solve(problem)`` takes the current state, the reference over the horizon, the
planes (planes.py) and the APF bias (blend.py), and returns a :class:`LocalPlan` whose
trajectory is always finite and whose accelerations are always inside the input bounds:

* solved (or solved-inaccurate) → the optimal accelerations, projected exactly into the bounds
  and rolled out through the model (so positions/velocities are consistent to rounding);
* any other OSQP status, a NaN anywhere in the solution → braking fallback from the state;
* a non-finite or absurd state → braking fallback from the best state estimate available
  (the previous plan at this time, else the reference), with a status saying so.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
import osqp

from gcs.local_planning.model import NU, NX, POS, VEL, DoubleIntegrator, state
from gcs.local_planning.params import MpcParams
from gcs.local_planning.planes import PlaneSet
from gcs.local_planning.qp import (
    OCTAGON,
    Bounds,
    Layout,
    LinearCost,
    build_matrices,
    clip_acceleration,
)
from gcs.local_planning.reference import sample_many
from gcs.model.trajectory import Trajectory

# Inputs beyond these are treated as invalid (a sensor glitch, not a state to plan from).
SANE_SPEED_M_S = 100.0
SANE_POSITION_M = 1.0e5
# An iterate that hit max_iter is still used (status INACCURATE) if, rolled out through the
# model with its accelerations projected into the bounds, it violates no active plane by more.
MAX_ITER_PLANE_TOLERANCE_M = 0.02
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
# Fixed OSQP settings (tolerances and the iteration bound come from MpcParams).
OSQP_SETTINGS: dict[str, object] = {
    "warm_starting": True,
    "polishing": False,
    "verbose": False,
    "check_termination": 5,  # the default 25 makes every warm solve run ≥ 25 iterations
    "adaptive_rho_interval": 25,  # fixed interval: rho updates (refactorisations) predictable
}


class PlanStatus(Enum):
    OPTIMAL = "optimal"  # OSQP solved
    INACCURATE = "inaccurate"  # solved inaccurate, or max_iter with a verified rollout; used
    BRAKING_SOLVER_FAILED = "braking_solver_failed"  # OSQP failed / NaN: braking fallback
    BRAKING_INVALID_STATE = "braking_invalid_state"  # NaN / absurd state: braking from estimate

    @property
    def is_fallback(self) -> bool:
        return self in (PlanStatus.BRAKING_SOLVER_FAILED, PlanStatus.BRAKING_INVALID_STATE)


@dataclass(frozen=True)
class SolveStats:
    """What one MPC step did (times in seconds of wall clock)."""

    osqp_status: str
    iterations: int
    build_s: float  # vectors + matrix values (numpy)
    solve_s: float  # OSQP update + solve
    matrix_updated: bool  # plane normals changed → Ax update (refactorisation)
    active_planes: int  # active plane slots over the horizon
    max_slack_m: float  # largest soft-plane violation in the solution (0 = all planes hold)
    apf_s: float = 0.0  # potential field evaluation (filled in by blend.LocalPlanner)
    bias_fraction: float = 0.0  # β: share of the APF bias added to a_0 (0 when none or unsafe)


@dataclass(frozen=True)
class LocalPlan:
    """The MPC's output: status, predicted trajectory (t, p, v, a at the N+1 steps), stats."""

    status: PlanStatus
    trajectory: Trajectory
    stats: SolveStats

    @property
    def first_acc_ned_m_s2(self) -> np.ndarray:
        return self.trajectory.acc_ned_m_s2[0]


@dataclass(frozen=True)
class MpcProblem:
    """One step's data: everything the QP depends on (recordable, replayable by peers)."""

    t_s: float
    pos_ned_m: np.ndarray  # (3,)
    vel_ned_m_s: np.ndarray  # (3,)
    ref_pos_ned_m: np.ndarray  # (N+1, 3) at t + k·dt
    ref_vel_ned_m_s: np.ndarray  # (N+1, 3)
    planes: PlaneSet  # steps 1..N
    bias_ned_m_s2: np.ndarray  # (3,) APF bias (zeros when off)


class MpcSolver:
    """One vehicle's OSQP instance with fixed sparsity (set up in the constructor)."""

    def __init__(self, params: MpcParams) -> None:
        self.params = params
        self.layout = Layout(params.horizon_steps, params.max_planes_per_step)
        self.model = DoubleIntegrator(params.dt_s)
        self.mats = build_matrices(params, self.layout)
        self._ax = self.mats.constraints.data.copy()
        self._normals = PlaneSet.empty(self.layout.steps, self.layout.planes).normals
        self._bounds = Bounds(params, self.layout)
        self._cost = LinearCost(self.mats, self.layout, params.slack_linear_weight)
        self._cos_keep = float(np.cos(np.radians(params.normal_update_deg)))
        no_planes = np.zeros((self.layout.steps, self.layout.planes))
        lo, hi = self._bounds.update(np.zeros(NX), no_planes, no_planes.astype(bool))
        g = self._cost.update(np.zeros((self.layout.steps + 1, NX)))
        self._solver = osqp.OSQP()
        self._solver.setup(self.mats.hessian, g, self.mats.constraints, lo, hi,
                           eps_abs=params.eps_abs, eps_rel=params.eps_rel,
                           max_iter=params.max_iter, **OSQP_SETTINGS)
        self._last: Trajectory | None = None
        self._last_z: np.ndarray | None = None
        self._times = params.dt_s * np.arange(self.layout.steps + 1)

    @property
    def last_plan(self) -> Trajectory | None:
        """The previous output trajectory (for plane construction and fallbacks)."""
        return self._last

    def solve(self, problem: MpcProblem) -> LocalPlan:
        """One MPC step. Never raises for numeric input; the plan is finite and in bounds."""
        t0 = time.perf_counter()
        x0 = state(problem.pos_ned_m, problem.vel_ned_m_s)
        if not _sane_state(x0):
            return self._fallback(problem, PlanStatus.BRAKING_INVALID_STATE, t0, "not_run")
        lay = self.layout
        ref = np.hstack([problem.ref_pos_ned_m, problem.ref_vel_ned_m_s])
        bias = np.nan_to_num(np.asarray(problem.bias_ned_m_s2, float), nan=0.0, posinf=0.0,
                             neginf=0.0)
        planes = problem.planes
        active = planes.active & np.isfinite(planes.offsets) & np.all(
            np.isfinite(planes.normals), axis=-1)
        g = self._cost.update(ref)
        offsets, matrix_updated = self._place_normals(planes, active)
        lo, hi = self._bounds.update(x0, offsets, active)
        t1 = time.perf_counter()
        if matrix_updated:
            self._solver.update(q=g, l=lo, u=hi, Ax=self._ax)
        else:
            self._solver.update(q=g, l=lo, u=hi)
        self._warm_start(problem.t_s)
        result = self._solver.solve(raise_error=False)
        t2 = time.perf_counter()
        status_val = result.info.status_val
        z = result.x
        finite = z is not None and bool(np.all(np.isfinite(z)))
        acc = (clip_acceleration(self.params, z[lay.u0:lay.s0].reshape(lay.steps, NU))
               if finite else None)
        ok = finite and (status_val in _SOLVED or (
            status_val == osqp.SolverStatus.OSQP_MAX_ITER_REACHED
            and self._plane_margin(x0, acc, offsets, active) >= -MAX_ITER_PLANE_TOLERANCE_M))
        if not ok:
            return self._fallback(problem, PlanStatus.BRAKING_SOLVER_FAILED, t0,
                                  result.info.status, iterations=int(result.info.iter),
                                  x0=x0, solve_s=t2 - t1)
        self._last_z = z.copy()
        acc, bias_fraction = self._add_bias(x0, acc, bias, offsets, active)
        traj = self._trajectory(problem.t_s, x0, acc)
        slack = z[lay.s0:]
        status = (PlanStatus.OPTIMAL if status_val == osqp.SolverStatus.OSQP_SOLVED
                  else PlanStatus.INACCURATE)
        stats = SolveStats(result.info.status, int(result.info.iter), t1 - t0, t2 - t1,
                           matrix_updated, int(active.sum()),
                           float(max(0.0, np.max(np.where(active.any(axis=0), slack, 0.0)))),
                           bias_fraction=bias_fraction)
        return LocalPlan(status, traj, stats)

    def _place_normals(self, planes: PlaneSet, active: np.ndarray) -> tuple[np.ndarray, bool]:
        """Offsets to use, and whether the matrix's normals were replaced.

        If every active plane is reusable and within ``normal_update_deg`` of the normal already
        in the matrix, the old normals stay (offsets recomputed from the planes' anchors: the
        plane is just as valid) and the factorisation is kept. Otherwise all active normals
        are written into the matrix (OSQP then refactorises).
        """
        if not active.any():
            return planes.offsets, False
        cos = np.einsum("kpi,kpi->kp", planes.normals, self._normals)
        keep = planes.reusable & (cos >= self._cos_keep)
        if np.all(keep[active]):
            offsets = (np.einsum("kpi,kpi->kp", self._normals, planes.anchors)
                       + planes.clearances)
            return offsets, False
        self._normals = np.where(active[..., None], planes.normals, self._normals)
        self._ax[self.mats.normal_data_index] = self._normals
        return planes.offsets, True

    def _add_bias(self, x0: np.ndarray, acc: np.ndarray, bias: np.ndarray, offsets: np.ndarray,
                  active: np.ndarray) -> tuple[np.ndarray, float]:
        """a_0 ← clip(a*_0 + β·b) for the largest β in (1, ½, 0) that violates no active
        plane more than the MPC's own solution does (see blend.py for the rationale)."""
        if not np.any(bias):
            return acc, 0.0
        own = self._plane_margin(x0, acc, offsets, active)
        for beta in (1.0, 0.5):
            biased = acc.copy()
            biased[0] = clip_acceleration(self.params, acc[0] + beta * bias)
            if self._plane_margin(x0, biased, offsets, active) >= min(own, 0.0) - 1e-6:
                return biased, beta
        return acc, 0.0

    def _plane_margin(self, x0: np.ndarray, acc: np.ndarray, offsets: np.ndarray,
                      active: np.ndarray) -> float:
        """Smallest n·p_k − b over the active planes for the rollout of ``acc`` (inf if none)."""
        if not active.any():
            return float("inf")
        pos = self.model.rollout(x0, acc)[1:, POS]
        margin = np.einsum("kpi,ki->kp", self._normals, pos) - offsets
        return float(np.min(np.where(active, margin, np.inf)))

    def _warm_start(self, t_s: float) -> None:
        """Shift the previous primal solution by the elapsed whole steps."""
        if self._last_z is None or self._last is None:
            return
        lay = self.layout
        shift = round((t_s - self._last.t_start_s) / self.params.dt_s)
        if shift <= 0:
            return
        shift = min(shift, lay.steps)
        x = self._last_z[:lay.u0].reshape(lay.steps + 1, NX)
        u = self._last_z[lay.u0:lay.s0].reshape(lay.steps, NU)
        x = np.vstack([x[shift:], np.repeat(x[-1:], shift, axis=0)])
        u = np.vstack([u[shift:], np.repeat(u[-1:], shift, axis=0)])
        s = self._last_z[lay.s0:]
        self._solver.warm_start(x=np.concatenate([x.ravel(), u.ravel(), s]))

    def _trajectory(self, t_s: float, x0: np.ndarray, acc: np.ndarray) -> Trajectory:
        xs = self.model.rollout(x0, acc)
        acc_samples = np.vstack([acc, acc[-1:]])  # a_k holds over [t_k, t_k+1)
        traj = Trajectory(t_s + self._times, xs[:, POS], xs[:, VEL], acc_samples)
        self._last = traj
        return traj

    def _fallback(self, problem: MpcProblem, status: PlanStatus, t0: float, osqp_status: str,
                  iterations: int = 0, x0: np.ndarray | None = None,
                  solve_s: float = 0.0) -> LocalPlan:
        if x0 is None:
            x0 = self._estimate_state(problem)
        acc = braking_accelerations(self.params, x0[VEL])
        traj = self._trajectory(problem.t_s, x0, acc)
        self._last_z = None
        # Seed the next solve from the braking plan, not from a failed iterate.
        lay = self.layout
        xs = np.hstack([traj.pos_ned_m, traj.vel_ned_m_s])
        z = np.concatenate([xs.ravel(), acc.ravel(), np.zeros(lay.planes)])
        self._solver.warm_start(x=z, y=np.zeros(lay.n_row))
        stats = SolveStats(str(osqp_status), iterations, time.perf_counter() - t0 - solve_s,
                           solve_s, False, 0, float("nan"))
        return LocalPlan(status, traj, stats)

    def _estimate_state(self, problem: MpcProblem) -> np.ndarray:
        """Best finite state for a fallback: the previous plan at t, else the reference."""
        if self._last is not None:
            s = sample_many(self._last, np.array([problem.t_s]))
            x = state(s.pos_ned_m[0], s.vel_ned_m_s[0])
            if _sane_state(x):
                return x
        ref = state(problem.ref_pos_ned_m[0], problem.ref_vel_ned_m_s[0])
        if _sane_state(ref):
            return ref
        return np.zeros(NX)


def _sane_state(x: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(x)) and np.all(np.abs(x[POS]) < SANE_POSITION_M)
                and np.all(np.abs(x[VEL]) < SANE_SPEED_M_S))


def braking_accelerations(params: MpcParams, vel_ned_m_s: np.ndarray) -> np.ndarray:
    """(N, 3) accelerations braking to zero velocity as hard as the bounds allow.

    Horizontal: along −v̂ at the octagon's inscribed radius; vertical: at its own bound. The
    speed falls linearly to zero and stays there, so a_k = (v_{k+1} − v_k)/dt exactly.
    """
    dt = params.dt_s
    t_k = dt * np.arange(params.horizon_steps + 1)[:, None]
    v = np.asarray(vel_ned_m_s, float)
    speed_xy = float(np.hypot(v[0], v[1]))
    a_xy = params.acc_xy_max_m_s2 * OCTAGON
    dir_xy = v[:2] / speed_xy if speed_xy > 0 else np.zeros(2)
    s_xy = np.maximum(speed_xy - a_xy * t_k, 0.0)
    a_z = params.acc_down_max_m_s2 if v[2] < 0 else params.acc_up_max_m_s2
    s_z = np.maximum(abs(v[2]) - a_z * t_k, 0.0)
    vel = np.hstack([s_xy * dir_xy, s_z * np.sign(v[2])])
    return clip_acceleration(params, np.diff(vel, axis=0) / dt)
