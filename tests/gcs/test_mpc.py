"""MPC (eq.11) on OSQP: LQR oracle, constraints on the prediction, fixed sparsity, fallbacks.

The oracles here build their own double integrator (exact ZOH, written below) and bounds
(g·tan(tilt) and the inscribed octagon's cos(π/8)); nothing of the MPC's model or QP is reused.
The Clarabel comparison of the whole QP solution is in test_mpc_oracle.py.

Budget: ~3 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from gcs.local_planning.mpc import MpcProblem, MpcSolver, PlanStatus, braking_accelerations
from gcs.local_planning.params import LocalPlanningParamError, MpcParams
from gcs.local_planning.planes import PlaneSet

TIGHT = MpcParams(eps_abs=1e-7, eps_rel=1e-7, max_iter=20000)
OCTAGON = math.cos(math.pi / 8)  # apothem / circumradius of the regular octagon


def _double_integrator(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """x = [p, v], a held over dt: p' = p + dt v + dt²/2 a, v' = v + dt a (exact ZOH)."""
    a = np.block([[np.eye(3), dt * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    b = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
    return a, b


def _rollout(dt: float, x0: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """States x_0..x_N by stepping the double integrator one input at a time."""
    a, b = _double_integrator(dt)
    xs = [np.asarray(x0, float)]
    for u in acc:
        xs.append(a @ xs[-1] + b @ u)
    return np.array(xs)


def _riccati_first_input(a, b, q, r, q_n, refs, x0):
    """Finite-horizon tracking LQR by backward Riccati recursion (independent of the QP).

    Cost Σ_{k<N} (x_k − r_k)ᵀQ(x_k − r_k) + u_kᵀRu_k + (x_N − r_N)ᵀQ_N(x_N − r_N);
    value V_k(x) = xᵀP_k x + 2p_kᵀx + const; u_k = −K_k x − k_k.
    """
    n = len(refs) - 1
    p_mat = q_n.copy()
    p_vec = -q_n @ refs[n]
    gains = []
    for k in range(n - 1, -1, -1):
        s = r + b.T @ p_mat @ b
        k_fb = np.linalg.solve(s, b.T @ p_mat @ a)
        k_ff = np.linalg.solve(s, b.T @ p_vec)
        gains.append((k_fb, k_ff))
        p_vec = -q @ refs[k] + a.T @ p_vec - a.T @ p_mat @ b @ k_ff
        p_mat = q + a.T @ p_mat @ a - a.T @ p_mat @ b @ k_fb
    k_fb, k_ff = gains[-1]
    return -k_fb @ x0 - k_ff


def _problem(params, pos, vel, ref_pos, ref_vel, planes=None, bias=None, t_s=0.0):
    n = params.horizon_steps
    return MpcProblem(t_s, np.asarray(pos, float), np.asarray(vel, float), ref_pos, ref_vel,
                      planes or PlaneSet.empty(n, params.max_planes_per_step),
                      np.zeros(3) if bias is None else np.asarray(bias, float))


@pytest.mark.parametrize("terminal", [0.0, 5.0])
def test_unconstrained_first_input_equals_finite_horizon_lqr(terminal):
    params = MpcParams(eps_abs=1e-8, eps_rel=1e-8, max_iter=50000,
                       terminal_q_multiple=terminal)
    n, dt = params.horizon_steps, params.dt_s
    a_mat, b_mat = _double_integrator(dt)
    t = dt * np.arange(n + 1)
    ref_pos = np.column_stack([0.5 * t, 0.2 * np.sin(t), -2.0 - 0.1 * t])
    ref_vel = np.column_stack([0.5 + 0 * t, 0.2 * np.cos(t), -0.1 + 0 * t])
    x0 = np.array([-0.3, 0.2, -1.9, 0.1, -0.1, 0.05])
    plan = MpcSolver(params).solve(_problem(params, x0[:3], x0[3:], ref_pos, ref_vel))
    assert plan.status is PlanStatus.OPTIMAL
    q = np.diag([params.q_pos] * 3 + [params.q_vel] * 3)
    r = params.r_acc * np.eye(3)
    q_n = scipy.linalg.solve_discrete_are(a_mat, b_mat, q, r) if terminal == 0.0 else terminal * q
    expected = _riccati_first_input(a_mat, b_mat, q, r, q_n,
                                    np.hstack([ref_pos, ref_vel]), x0)
    # No bound may be active for this to be the LQR solution.
    assert np.all(np.abs(plan.trajectory.acc_ned_m_s2) < 0.9 * params.acc_up_max_m_s2 * OCTAGON)
    np.testing.assert_allclose(plan.first_acc_ned_m_s2, expected, atol=1e-4)
    assert np.linalg.norm(expected) > 0.3  # a non-trivial input


def test_prediction_respects_dynamics_and_bounds_when_saturated():
    params = TIGHT
    n = params.horizon_steps
    far = np.tile([30.0, 30.0, -10.0], (n + 1, 1))
    plan = MpcSolver(params).solve(_problem(params, [0, 0, -2], [0, 0, 0], far,
                                            np.zeros((n + 1, 3))))
    tr = plan.trajectory
    acc, vel = tr.acc_ned_m_s2, tr.vel_ned_m_s
    a_xy = np.hypot(acc[:, 0], acc[:, 1])
    assert a_xy.max() <= params.acc_xy_max_m_s2 + 1e-9
    assert a_xy.max() > 0.9 * params.acc_xy_max_m_s2 * OCTAGON  # saturated: bound is the limit
    assert acc[:, 2].min() >= -params.acc_up_max_m_s2 - 1e-9
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= params.vel_xy_max_m_s + 1e-6
    assert vel[:, 2].min() >= -params.vel_up_max_m_s - 1e-6
    # Trajectory is the exact rollout of its accelerations.
    xs = _rollout(params.dt_s, np.r_[tr.pos_ned_m[0], vel[0]], acc[:-1])
    np.testing.assert_allclose(xs[:, :3], tr.pos_ned_m, atol=1e-9)
    np.testing.assert_allclose(tr.t_s, params.dt_s * np.arange(n + 1))


def test_planes_hold_on_predicted_trajectory():
    params = TIGHT
    n, p_max = params.horizon_steps, params.max_planes_per_step
    t = params.dt_s * np.arange(n + 1)
    ref_pos = np.column_stack([1.0 * t, 0 * t, -2 + 0 * t])
    ref_vel = np.tile([1.0, 0, 0], (n + 1, 1))
    planes = PlaneSet.empty(n, p_max)
    # A wall x ≤ 0.8 (n = −x, n·p ≥ −0.8) and a floor-ish plane z ≤ −2.3 at late steps.
    planes.normals[:, 0] = [-1.0, 0, 0]
    planes.offsets[:, 0] = -0.8
    planes.active[:, 0] = True
    planes.normals[10:, 1] = [0, 0, -1.0]
    planes.offsets[10:, 1] = 2.3
    planes.active[10:, 1] = True
    plan = MpcSolver(params).solve(_problem(params, [0, 0, -2], [1, 0, 0], ref_pos, ref_vel,
                                            planes))
    margins = planes.margins(plan.trajectory.pos_ned_m[1:])
    assert margins.min() >= -1e-4
    assert plan.trajectory.pos_ned_m[:, 0].max() <= 0.8 + 1e-4
    assert plan.trajectory.pos_ned_m[11:, 2].max() <= -2.3 + 1e-4  # plane row 10 = step 11
    assert plan.stats.max_slack_m < 1e-4
    assert plan.stats.matrix_updated
    # Reference wants x = 2 at the end: the wall is active.
    assert plan.trajectory.pos_ned_m[-1, 0] > 0.7


def test_plane_violated_at_start_is_soft_not_infeasible():
    params = MpcParams()
    n, p_max = params.horizon_steps, params.max_planes_per_step
    planes = PlaneSet.empty(n, p_max)
    planes.normals[:, 0] = [1.0, 0, 0]
    planes.offsets[:, 0] = 5.0  # we are at x = 0: hard version would be infeasible
    planes.active[:, 0] = True
    ref = np.tile([0.0, 0, -2], (n + 1, 1))
    plan = MpcSolver(params).solve(_problem(params, [0, 0, -2], [0, 0, 0], ref,
                                            np.zeros((n + 1, 3)), planes))
    assert not plan.status.is_fallback
    assert plan.stats.max_slack_m > 0.5
    assert plan.first_acc_ned_m_s2[0] > 0.5 * params.acc_xy_max_m_s2 * OCTAGON  # pushes out


def test_fixed_sparsity_and_normal_positions():
    params = MpcParams()
    solver = MpcSolver(params)
    mats, lay = solver.mats, solver.layout
    idx = mats.normal_data_index.ravel()
    assert len(np.unique(idx)) == idx.size == lay.steps * lay.planes * 3
    # Each normal entry sits in a plane row, in a position column.
    csc = mats.constraints
    cols_of_data = np.repeat(np.arange(csc.shape[1]), np.diff(csc.indptr))
    rows_of_data = csc.indices
    assert np.all((rows_of_data[idx] >= lay.row_plane) & (rows_of_data[idx] < lay.row_slack))
    assert np.all(cols_of_data[idx] < lay.u0)
    nnz = mats.constraints.nnz
    n = params.horizon_steps
    t = params.dt_s * np.arange(n + 1)
    for k in range(3):
        planes = PlaneSet.empty(n, params.max_planes_per_step)
        planes.normals[:, 0] = [math.cos(k), math.sin(k), 0.0]
        planes.offsets[:, 0] = -5.0
        planes.active[:, 0] = True
        solver.solve(_problem(params, [0, 0, -2], [0, 0, 0], np.column_stack([t, t, -2 + 0 * t]),
                              np.zeros((n + 1, 3)), planes, t_s=0.05 * k))
    assert solver.mats.constraints.nnz == nnz


@pytest.mark.parametrize("bad", [
    ("nan position", [math.nan, 0, -2], [0, 0, 0]),
    ("nan velocity", [0, 0, -2], [0, math.nan, 0]),
    ("inf position", [math.inf, 0, -2], [0, 0, 0]),
    ("absurd speed", [0, 0, -2], [1e4, 0, 0]),
])
def test_invalid_state_gives_finite_braking_plan_with_status(bad):
    _, pos, vel = bad
    params = MpcParams()
    n = params.horizon_steps
    solver = MpcSolver(params)
    ref = np.tile([1.0, 0, -2], (n + 1, 1))
    good = solver.solve(_problem(params, [0, 0, -2], [1, 0, 0], ref, np.zeros((n + 1, 3))))
    plan = solver.solve(_problem(params, pos, vel, ref, np.zeros((n + 1, 3)), t_s=0.05))
    assert plan.status is PlanStatus.BRAKING_INVALID_STATE
    tr = plan.trajectory
    assert np.all(np.isfinite(tr.pos_ned_m))
    assert np.all(np.isfinite(tr.acc_ned_m_s2))
    # Brakes from the previous plan's state at this time (moving at ~1 m/s north).
    assert tr.pos_ned_m[0] == pytest.approx(good.trajectory.sample(0.05).pos_ned_m, abs=1e-9)
    assert np.linalg.norm(tr.vel_ned_m_s[-1]) == pytest.approx(0.0, abs=1e-9)
    # The solver recovers on the next valid state.
    again = solver.solve(_problem(params, [0, 0, -2], [1, 0, 0], ref, np.zeros((n + 1, 3)),
                                  t_s=0.1))
    assert again.status is PlanStatus.OPTIMAL


def test_nan_state_without_history_brakes_at_reference():
    params = MpcParams()
    n = params.horizon_steps
    ref = np.tile([3.0, 4.0, -2], (n + 1, 1))
    plan = MpcSolver(params).solve(_problem(params, [math.nan] * 3, [0, 0, 0], ref,
                                            np.zeros((n + 1, 3))))
    assert plan.status is PlanStatus.BRAKING_INVALID_STATE
    np.testing.assert_allclose(plan.trajectory.pos_ned_m, ref)


def test_huge_velocity_and_nan_planes_stay_finite_and_in_bounds():
    params = MpcParams()
    n, p_max = params.horizon_steps, params.max_planes_per_step
    planes = PlaneSet.empty(n, p_max)
    planes.active[:, :2] = True
    planes.normals[:, 0] = [0.0, 1.0, 0.0]
    planes.offsets[:, 0] = 0.5
    planes.normals[:, 1] = math.nan  # garbage plane: ignored, not propagated
    planes.offsets[:, 1] = math.nan
    ref = np.tile([0.0, 0, -2], (n + 1, 1))
    plan = MpcSolver(params).solve(_problem(params, [0, 0, -2], [60.0, -40.0, 20.0], ref,
                                            np.zeros((n + 1, 3)), planes))
    tr = plan.trajectory
    assert np.all(np.isfinite(tr.pos_ned_m))
    assert np.hypot(*tr.acc_ned_m_s2[:, :2].T).max() <= params.acc_xy_max_m_s2 + 1e-9
    # Decelerating hard from 72 m/s (feasible thanks to the widened velocity bounds).
    assert np.linalg.norm(tr.vel_ned_m_s[-1]) < np.linalg.norm(tr.vel_ned_m_s[0]) - 10


def test_braking_accelerations_stop_within_bounds():
    params = MpcParams()
    acc = braking_accelerations(params, np.array([3.0, -4.0, -1.0]))
    vel = np.array([3.0, -4.0, -1.0]) + params.dt_s * np.cumsum(acc, axis=0)
    assert np.linalg.norm(vel[-1]) == pytest.approx(0.0, abs=1e-12)
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= params.acc_xy_max_m_s2 * OCTAGON + 1e-12
    # Direction opposite to the velocity, full deceleration at first.
    assert np.hypot(*acc[0, :2]) == pytest.approx(params.acc_xy_max_m_s2 * OCTAGON)
    assert acc[0, 0] * -4.0 - acc[0, 1] * 3.0 == pytest.approx(0.0, abs=1e-9)  # parallel to v


def test_bad_params_raise_naming_the_field():
    with pytest.raises(LocalPlanningParamError, match="dt_s"):
        MpcParams(dt_s=0.0)
    with pytest.raises(LocalPlanningParamError, match="horizon_steps"):
        MpcParams(horizon_steps=0)
    with pytest.raises(LocalPlanningParamError, match="tilt_max_rad"):
        MpcParams(tilt_max_rad=2.0)
