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

import math
import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
import osqp

from gcs.local_planning.model import NU, NX, POS, VEL, DoubleIntegrator, state
from gcs.local_planning.osqp_core import OsqpCore
from gcs.local_planning.params import MpcParams
from gcs.local_planning.planes import PlaneSet
from gcs.local_planning.qp import (
    OCTAGON,
    Bounds,
    Layout,
    LinearCost,
    build_matrices,
    clip_acceleration,
    clip_vector,
    slack_scale,
)
from gcs.local_planning.reference import sample_many
from gcs.model.trajectory import Trajectory

# Inputs beyond these are treated as invalid (a sensor glitch, not a state to plan from).
SANE_SPEED_M_S = 100.0
SANE_POSITION_M = 1.0e5
# An iterate that hit max_iter is still used (status INACCURATE) if, rolled out through the
# model with its accelerations projected into the bounds, it violates no active plane by more
# than this beyond its own slack (the violation it admits to and pays for).
MAX_ITER_PLANE_TOLERANCE_M = 0.02
_SOLVED = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
_MAX_ITER = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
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


@dataclass(frozen=True)
class QpRecord:
    """The QP one step actually solved (for replaying through peer solvers)."""

    problem: MpcProblem
    x0: np.ndarray  # (6,)
    normals: np.ndarray  # (N, P, 3) in the matrix
    offsets: np.ndarray  # (N, P) used
    active: np.ndarray  # (N, P)
    lower: np.ndarray  # (n_row,) l
    upper: np.ndarray  # (n_row,) u
    first_acc: np.ndarray  # (3,) the QP's a*_0 (before the APF bias)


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
        self._solver = OsqpCore(self.mats.hessian, g, self.mats.constraints, lo, hi,
                                eps_abs=params.eps_abs, eps_rel=params.eps_rel,
                                max_iter=params.max_iter, **OSQP_SETTINGS)
        self.record = False  # keep a QpRecord of every solve in ``last_qp`` (benchmarks)
        self.last_qp: QpRecord | None = None
        self._last: Trajectory | None = None
        self._last_z: np.ndarray | None = None
        self._cold: np.ndarray | None = None
        self._times = params.dt_s * np.arange(self.layout.steps + 1)
        self._lever = params.dt_s**2 * (np.arange(1, self.layout.steps + 1) - 0.5)
        self._shift_index: dict[int, np.ndarray] = {}
        self._lever_slots = np.repeat(self._lever[:, None], self.layout.planes, axis=1)
        self._phi, self._gamma = rollout_matrices(self.model, self.layout.steps)

    @property
    def last_plan(self) -> Trajectory | None:
        """The previous output trajectory (for plane construction and fallbacks)."""
        return self._last

    def solve(self, problem: MpcProblem, *, extra_build_s: float = 0.0,
              apf_s: float = 0.0) -> LocalPlan:
        """One MPC step. Never raises for numeric input; the plan is finite and in bounds.

        ``extra_build_s`` / ``apf_s`` (seconds, measured by the caller: plane construction,
        potential field) are added to the returned stats' ``build_s`` / ``apf_s``."""
        t0 = time.perf_counter() - extra_build_s
        x0 = state(problem.pos_ned_m, problem.vel_ned_m_s)
        if not _sane_state(x0):
            return self._fallback(problem, PlanStatus.BRAKING_INVALID_STATE, t0, "not_run",
                                  apf_s=apf_s)
        lay = self.layout
        ref = np.hstack([problem.ref_pos_ned_m, problem.ref_vel_ned_m_s])
        bias = [b if math.isfinite(b) else 0.0
                for b in np.asarray(problem.bias_ned_m_s2, float).tolist()]
        planes = problem.planes
        active = planes.active & np.isfinite(planes.offsets) & np.all(
            np.isfinite(planes.normals), axis=-1)
        g = self._cost.update(ref)
        if self._last_z is None:
            self._cold = np.concatenate([ref.ravel(), np.zeros(lay.n_var - ref.size)])
        offsets, matrix_updated = self._place_normals(planes, active)
        lo, hi = self._bounds.update(x0, offsets, active)
        t1 = time.perf_counter()
        self._solver.update(g, lo, hi, self._ax if matrix_updated else None)
        self._warm_start(problem.t_s)
        status_val, iterations, status_text, z = self._solver.solve()
        t2 = time.perf_counter()
        finite = z is not None and math.isfinite(float(z.sum()))  # inf, NaN → not finite
        acc = (clip_acceleration(self.params, z[lay.u0:lay.s0].reshape(lay.steps, NU))
               if finite else None)
        ok = finite and (status_val in _SOLVED or (
            status_val == _MAX_ITER
            and (not active.any() or float(np.min(self._plane_margins(x0, acc, offsets)[active]))
                 >= -MAX_ITER_PLANE_TOLERANCE_M - max(0.0, float(np.max(
                     z[lay.s0:])) / slack_scale(self.params)))))
        if not ok:
            return self._fallback(problem, PlanStatus.BRAKING_SOLVER_FAILED, t0,
                                  status_text, iterations=iterations,
                                  x0=x0, solve_s=t2 - t1, apf_s=apf_s)
        self._last_z = z.copy()
        if self.record:
            self.last_qp = QpRecord(problem, x0, self._normals.copy(), offsets.copy(),
                                    active.copy(), lo.copy(), hi.copy(), acc[0].copy())
        xs = (self._phi @ x0 + self._gamma @ acc.ravel()).reshape(lay.steps + 1, NX)
        acc, bias_fraction = self._add_bias(xs, acc, bias, offsets, active)
        traj = self._trajectory(problem.t_s, x0, acc, xs)
        slack = z[lay.s0:] / slack_scale(self.params)
        status = (PlanStatus.OPTIMAL if status_val == _SOLVED[0]
                  else PlanStatus.INACCURATE)
        used = active.any(axis=0)
        stats = SolveStats(status_text, iterations, t1 - t0, t2 - t1,
                           matrix_updated, int(active.sum()),
                           max(0.0, float(slack[used].max())) if used.any() else 0.0,
                           apf_s=apf_s, bias_fraction=bias_fraction)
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

    def _add_bias(self, xs: np.ndarray, acc: np.ndarray, bias: list[float],
                  offsets: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, float]:
        """a_0 ← clip(a*_0 + β·b) for the largest β in (1, ½, 0) that violates no active
        plane more than the MPC's own solution does (see blend.py for the rationale).

        Changing a_0 by δ moves p_k (k ≥ 1) by δ·dt²·(k − ½), so the margins follow without a
        rollout: m_k(δ) = m_k + (n_k·δ)·dt²·(k − ½).

        ``xs`` (N+1, 6) is the rollout of ``acc``; when a_0 changes it is corrected in place
        to the rollout of the returned accelerations (p_k += δ·dt²·(k − ½), v_k += δ·dt)."""
        if not (bias[0] or bias[1] or bias[2]):
            return acc, 0.0
        first = acc[0].tolist()
        if not active.any():
            a0 = clip_vector(self.params, [a + b for a, b in zip(first, bias, strict=True)])
            return self._apply_first(xs, acc, a0), 1.0
        margin = (np.einsum("kpi,ki->kp", self._normals, xs[1:, POS]) - offsets)[active]
        normals = self._normals[active]
        lever = self._lever_slots[active]
        own = float(margin.min())
        for beta in (1.0, 0.5):
            a0 = clip_vector(self.params, [a + beta * b for a, b in zip(first, bias, strict=True)])
            delta = np.array([a0[0] - first[0], a0[1] - first[1], a0[2] - first[2]])
            if float((margin + (normals @ delta) * lever).min()) >= min(own, 0.0) - 1e-6:
                return self._apply_first(xs, acc, a0), beta
        return acc, 0.0

    def _apply_first(self, xs: np.ndarray, acc: np.ndarray, a0: list[float]) -> np.ndarray:
        """acc with a_0 = ``a0``; ``xs`` corrected in place to its rollout."""
        out = acc.copy()
        out[0] = a0
        delta = out[0] - acc[0]
        xs[1:, POS] += self._lever[:, None] * delta
        xs[1:, VEL] += self.params.dt_s * delta
        return out

    def _plane_margins(self, x0: np.ndarray, acc: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(N, P) n·p_k − b for the rollout of ``acc`` (matrix normals)."""
        pos = self.model.rollout(x0, acc)[1:, POS]
        return np.einsum("kpi,ki->kp", self._normals, pos) - offsets

    def _warm_start(self, t_s: float) -> None:
        """Shift the previous primal solution by the elapsed whole steps; with none, start
        from the reference (states) and zero inputs instead of OSQP's zero vector."""
        if self._last_z is None or self._last is None:
            if self._cold is not None:
                self._solver.warm_start(x=self._cold, y=np.zeros(self.layout.n_row))
            return
        shift = round((t_s - self._last.t_start_s) / self.params.dt_s)
        if shift <= 0:
            return
        shift = min(shift, self.layout.steps)
        index = self._shift_index.get(shift)
        if index is None:
            index = self._shift_index[shift] = shifted_index(self.layout, shift)
        self._solver.warm_start(x=self._last_z[index])

    def _trajectory(self, t_s: float, x0: np.ndarray, acc: np.ndarray,
                    xs: np.ndarray | None = None) -> Trajectory:
        """The plan: ``xs`` (the rollout of ``acc`` from x0, computed when not given)."""
        if xs is None:
            xs = self.model.rollout(x0, acc)
        acc_samples = np.concatenate([acc, acc[-1:]])  # a_k holds over [t_k, t_k+1)
        traj = Trajectory(t_s + self._times, xs[:, POS], xs[:, VEL], acc_samples)
        self._last = traj
        return traj

    def _fallback(self, problem: MpcProblem, status: PlanStatus, t0: float, osqp_status: str,
                  iterations: int = 0, x0: np.ndarray | None = None,
                  solve_s: float = 0.0, apf_s: float = 0.0) -> LocalPlan:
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
                           solve_s, False, 0, float("nan"), apf_s=apf_s)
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
    """Finite, and inside the sanity limits (a NaN fails every comparison)."""
    v = x.tolist()
    return (abs(v[0]) < SANE_POSITION_M and abs(v[1]) < SANE_POSITION_M
            and abs(v[2]) < SANE_POSITION_M and abs(v[3]) < SANE_SPEED_M_S
            and abs(v[4]) < SANE_SPEED_M_S and abs(v[5]) < SANE_SPEED_M_S)


def rollout_matrices(model: DoubleIntegrator, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Φ ((N+1)·6, 6), Γ ((N+1)·6, N·3) with vec(x_0..x_N) = Φ x_0 + Γ vec(a_0..a_{N−1}):
    ``model.rollout`` as one matrix product (columns are rollouts of unit vectors)."""
    phi = np.column_stack([model.rollout(e, np.zeros((steps, NU))).ravel() for e in np.eye(NX)])
    gamma = np.column_stack([model.rollout(np.zeros(NX), e.reshape(steps, NU)).ravel()
                             for e in np.eye(steps * NU)])
    return phi, gamma


def shifted_index(layout: Layout, shift: int) -> np.ndarray:
    """Indices into z giving z shifted by ``shift`` steps: x and a advance, the last
    sample repeats; slacks stay (the warm start of the next step)."""
    x_steps = np.minimum(np.arange(layout.steps + 1) + shift, layout.steps)
    u_steps = np.minimum(np.arange(layout.steps) + shift, layout.steps - 1)
    x_idx = layout.x_index(x_steps[:, None], np.arange(NX)[None, :]).ravel()
    u_idx = layout.u_index(u_steps[:, None], np.arange(NU)[None, :]).ravel()
    return np.concatenate([x_idx, u_idx, np.arange(layout.s0, layout.n_var)])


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
