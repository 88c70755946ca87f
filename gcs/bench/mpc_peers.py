"""The peers of ``gcs bench mpc``: the same MPC QP in cvxpy, rebuilt every step (as the seed
implementation did) and with Parameters (DPP, compiled once). cvxpy is the ``bench`` extra: it
is imported when a peer is built, so :mod:`gcs.bench.mpc` imports without it."""

from __future__ import annotations

import time

import numpy as np

from gcs.errors import UserError
from gcs.local_planning.model import DoubleIntegrator, stage_weights, terminal_weight
from gcs.local_planning.mpc import MpcProblem, MpcSolver, QpRecord
from gcs.local_planning.params import MpcParams
from gcs.local_planning.planes import PlaneSet
from gcs.local_planning.qp import BOUND_ROWS, N_BOUND_ROWS, OCTAGON, Layout


def _constant_data(params: MpcParams):
    model = DoubleIntegrator(params.dt_s)
    q, r = stage_weights(params.q_pos, params.q_vel, params.r_acc)
    return model.a_mat, model.b_mat, q, r, terminal_weight(model, q, r,
                                                            params.terminal_q_multiple)


def _row_bounds(params: MpcParams, rec: QpRecord):
    """Velocity (N, 5) and acceleration (N, 5) row bounds the OSQP path used."""
    lay = Layout(params.horizon_steps, params.max_planes_per_step)
    shape = (lay.steps, N_BOUND_ROWS)
    return (rec.lower[lay.row_vel:lay.row_acc].reshape(shape),
            rec.upper[lay.row_vel:lay.row_acc].reshape(shape),
            rec.lower[lay.row_acc:lay.row_plane].reshape(shape),
            rec.upper[lay.row_acc:lay.row_plane].reshape(shape))


def _solver_options(params: MpcParams, solver_name: str) -> dict:
    if solver_name == "OSQP":
        return {"eps_abs": params.eps_abs, "eps_rel": params.eps_rel,
                "max_iter": params.max_iter, "polishing": False}
    return {}


def _cvxpy():
    """cvxpy, the peer (the ``bench`` extra): imported when a peer runs, so the module (and its
    summaries, which the tests check) imports without it."""
    try:
        import cvxpy
    except ImportError as exc:
        raise UserError("gcs bench mpc needs cvxpy for its peers: pip install -e '.[bench]'") \
            from exc
    return cvxpy


def cvxpy_rebuilt(params: MpcParams, rec: QpRecord, solver_name: str) -> np.ndarray:
    """The same QP written the straightforward way (a loop over steps), built from scratch."""
    cp = _cvxpy()
    a_mat, b_mat, q, r, q_n = _constant_data(params)
    n, n_pl = params.horizon_steps, params.max_planes_per_step
    ref = np.hstack([rec.problem.ref_pos_ned_m, rec.problem.ref_vel_ned_m_s])
    v_lo, v_hi, a_lo, a_hi = _row_bounds(params, rec)
    x = cp.Variable((n + 1, 6))
    a = cp.Variable((n, 3))
    s = cp.Variable(n_pl)
    cost = 0
    cons = [x[0] == rec.x0, s >= 0]
    for k in range(n):
        cost += cp.quad_form(x[k] - ref[k], q) + cp.quad_form(a[k], r)
        cons += [x[k + 1] == a_mat @ x[k] + b_mat @ a[k],
                 BOUND_ROWS @ x[k + 1, 3:] >= v_lo[k], BOUND_ROWS @ x[k + 1, 3:] <= v_hi[k],
                 BOUND_ROWS @ a[k] >= a_lo[k], BOUND_ROWS @ a[k] <= a_hi[k]]
        for j in range(n_pl):
            if rec.active[k, j]:
                cons.append(rec.normals[k, j] @ x[k + 1, :3] + s[j] >= rec.offsets[k, j])
    cost += (cp.quad_form(x[n] - ref[n], q_n) + params.slack_linear_weight * cp.sum(s)
             + params.slack_quadratic_weight * cp.sum_squares(s))
    problem = cp.Problem(cp.Minimize(cost), cons)
    problem.solve(solver=solver_name, **_solver_options(params, solver_name))
    return np.asarray(a.value[0])


class CvxpyDpp:
    """The same QP with cvxpy Parameters (DPP): compiled once, parameters set per step."""

    def __init__(self, params: MpcParams) -> None:
        cp = _cvxpy()
        t0 = time.perf_counter()
        self.params = params
        a_mat, b_mat, q, _r, q_n = _constant_data(params)  # R = r_acc·I, used as a scalar
        n, n_pl = params.horizon_steps, params.max_planes_per_step
        self.x0 = cp.Parameter(6)
        self.ref = cp.Parameter((n + 1, 6))
        self.v_lo, self.v_hi = cp.Parameter((n, N_BOUND_ROWS)), cp.Parameter((n, N_BOUND_ROWS))
        self.normals = cp.Parameter((n * n_pl, 3))
        self.offsets = cp.Parameter(n * n_pl)
        x = cp.Variable((n + 1, 6))
        self.a = a = cp.Variable((n, 3))
        s = cp.Variable(n_pl)
        pick_step = np.zeros((n * n_pl, n + 1))
        pick_step[np.arange(n * n_pl), 1 + np.arange(n * n_pl) // n_pl] = 1.0
        pick_slack = np.zeros((n * n_pl, n_pl))
        pick_slack[np.arange(n * n_pl), np.arange(n * n_pl) % n_pl] = 1.0
        plane_lhs = cp.sum(cp.multiply(self.normals, pick_step @ x[:, :3]), axis=1)
        sq = np.sqrt(np.diag(q))
        cost = (cp.sum_squares(cp.multiply(np.tile(sq, (n, 1)), x[:n] - self.ref[:n]))
                + params.r_acc * cp.sum_squares(a) + cp.quad_form(x[n] - self.ref[n], q_n)
                + params.slack_linear_weight * cp.sum(s)
                + params.slack_quadratic_weight * cp.sum_squares(s))
        a_xy = params.acc_xy_max_m_s2 * OCTAGON
        acc_hi = np.tile([a_xy, a_xy, params.acc_down_max_m_s2, a_xy, a_xy], (n, 1))
        acc_lo = -acc_hi
        acc_lo[:, 2] = -params.acc_up_max_m_s2
        cons = [x[0] == self.x0, s >= 0,
                x[1:] == x[:-1] @ a_mat.T + a @ b_mat.T,
                x[1:, 3:] @ BOUND_ROWS.T >= self.v_lo, x[1:, 3:] @ BOUND_ROWS.T <= self.v_hi,
                a @ BOUND_ROWS.T >= acc_lo, a @ BOUND_ROWS.T <= acc_hi,
                plane_lhs + pick_slack @ s >= self.offsets]
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        self._set(self._dummy())
        self.problem.solve(solver="OSQP", **_solver_options(params, "OSQP"))
        self.compile_s = time.perf_counter() - t0

    def _dummy(self) -> QpRecord:
        n, n_pl = self.params.horizon_steps, self.params.max_planes_per_step
        solver = MpcSolver(self.params)
        solver.record = True
        solver.solve(MpcProblem(0.0, np.zeros(3), np.zeros(3), np.zeros((n + 1, 3)),
                                np.zeros((n + 1, 3)), PlaneSet.empty(n, n_pl), np.zeros(3)))
        return solver.last_qp

    def _set(self, rec: QpRecord) -> None:
        v_lo, v_hi, _, _ = _row_bounds(self.params, rec)
        self.x0.value = rec.x0
        self.ref.value = np.hstack([rec.problem.ref_pos_ned_m, rec.problem.ref_vel_ned_m_s])
        self.v_lo.value, self.v_hi.value = v_lo, v_hi
        self.normals.value = rec.normals.reshape(-1, 3)
        self.offsets.value = np.where(rec.active, rec.offsets, -1e6).ravel()

    def solve(self, rec: QpRecord) -> np.ndarray:
        self._set(rec)
        # warm_start=False: cvxpy's OSQP warm path updates A in place and fails ("new number of
        # elements out of bounds") when a parameter value makes an entry zero; the canonical
        # form is still reused, which is what DPP saves.
        self.problem.solve(solver="OSQP", warm_start=False,
                           **_solver_options(self.params, "OSQP"))
        return np.asarray(self.a.value[0])
