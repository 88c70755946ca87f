"""The MPC against Clarabel solving eq.11 written independently here (from docs/control.md).

Nothing of the MPC's QP is reused: the double integrator, the weights, the DARE terminal
weight, the bound rows (the octagon inscribed in the tilt circle, the z bounds, the velocity
rows), the soft planes (n·p_k + s_j ≥ b_kj, s_j ≥ 0, cost w1·s + w2·s² per slot) and the
decision layout are all built in this file from the math; only MpcParams' numbers, the
problem data and the PlaneSet container (the MPC's input type) are shared. Clarabel (an
interior-point solver, a [test] dependency) solves it to 1e-13; the MPC runs OSQP at
eps_abs = eps_rel = 1e-9 (TIGHT below).

Tolerance, cause and size: both solvers' termination. OSQP's relative dual tolerance scales
with ‖g‖∞ = 1e4 (the slack's cost entry), so at the MPC's test setting of 1e-7 its inputs were
up to 9.1e-4 m/s² from the optimum; at 1e-9, 9.5e-6. Clarabel at its default-ish 1e-10 left
bounds 2.6e-4 m/s² inside (an interior point, within its relative gap on a cost of 1e5); at
1e-13 it agrees with OSQP at 1e-11 to 7e-6. Measured with both at the settings used here, over
200 random problems of this file's kind (/tmp/mpc_meas.py in the report of issue 17): first
input 9.5e-6 m/s², any input 1.0e-5 m/s², predicted position 2.8e-7 m, slack 1.1e-9 m.
Asserted: 1e-4 m/s² and 3e-6 m, 10x the largest measured. A wrong constraint sign moves the
solution by centimetres and tenths of m/s² (see the deliberate-break checks in the report).
"""

from __future__ import annotations

import math

import clarabel
import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.local_planning.mpc import MpcProblem, MpcSolver, PlanStatus
from gcs.local_planning.params import MpcParams
from gcs.local_planning.planes import PlaneSet

TIGHT = MpcParams(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)
G_M_S2 = 9.80665  # standard gravity: the horizontal bound is g·tan(tilt_max)
ACC_TOL = 1e-4  # m/s²; measured <= 1.0e-5 (see the module docstring)
POS_TOL = 3e-6  # m; measured <= 2.8e-7
TOL_CLARABEL = 1e-13


def eq11_clarabel(params: MpcParams, x0: np.ndarray, ref: np.ndarray, normals: np.ndarray,
                  offsets: np.ndarray, active: np.ndarray) -> dict[str, np.ndarray]:
    """Solve eq.11 as docs/control.md states it. ref (N+1, 6); planes (N, P, ·) for steps 1..N.

    Variables: x_0..x_N (6 each), a_0..a_{N-1} (3 each), s_1..s_P (metres of violation).
    """
    n, dt = params.horizon_steps, params.dt_s
    p_slots = normals.shape[1]
    a_mat = np.block([[np.eye(3), dt * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    b_mat = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
    q = np.diag([params.q_pos] * 3 + [params.q_vel] * 3)
    r = params.r_acc * np.eye(3)
    if params.terminal_q_multiple > 0:
        q_n = params.terminal_q_multiple * q
    else:
        q_n = scipy.linalg.solve_discrete_are(a_mat, b_mat, q, r)
    nx, nu = 6 * (n + 1), 3 * n
    nv = nx + nu + p_slots

    def xi(k: int) -> slice:
        return slice(6 * k, 6 * k + 6)

    def ui(k: int) -> slice:
        return slice(nx + 3 * k, nx + 3 * k + 3)

    # Cost ½ zᵀ P z + cᵀ z  ==  Σ (x−r)ᵀQ(x−r) + aᵀRa + terminal + Σ w1 s + w2 s² (+ const).
    big_p = np.zeros((nv, nv))
    c = np.zeros(nv)
    for k in range(n + 1):
        wk = q_n if k == n else q
        big_p[xi(k), xi(k)] = 2 * wk
        c[xi(k)] = -2 * wk @ ref[k]
    for k in range(n):
        big_p[ui(k), ui(k)] = 2 * r
    for j in range(p_slots):
        big_p[nx + nu + j, nx + nu + j] = 2 * params.slack_quadratic_weight
        c[nx + nu + j] = params.slack_linear_weight
    # Equalities: x_0 = x̂, x_{k+1} = A x_k + B a_k.
    eq_rows, eq_rhs = [], []
    row = np.zeros((6, nv))
    row[:, xi(0)] = np.eye(6)
    eq_rows.append(row)
    eq_rhs.append(x0)
    for k in range(n):
        row = np.zeros((6, nv))
        row[:, xi(k + 1)] = np.eye(6)
        row[:, xi(k)] = -a_mat
        row[:, ui(k)] = -b_mat
        eq_rows.append(row)
        eq_rhs.append(np.zeros(6))
    # Inequalities G z <= h.
    g_rows, h = [], []

    def le(coef: dict[int, float], bound: float) -> None:
        row = np.zeros(nv)
        for i, v in coef.items():
            row[i] += v
        g_rows.append(row)
        h.append(bound)

    s2 = 1.0 / math.sqrt(2.0)
    oct_a = G_M_S2 * math.tan(params.tilt_max_rad) * math.cos(math.pi / 8)
    oct_v = params.vel_xy_max_m_s * math.cos(math.pi / 8)
    octagon = [{0: 1.0}, {1: 1.0}, {0: s2, 1: s2}, {0: s2, 1: -s2}]
    for k in range(n):
        a0 = nx + 3 * k
        v0 = 6 * (k + 1) + 3
        for face in octagon:
            for sign in (1.0, -1.0):
                le({a0 + i: sign * w for i, w in face.items()}, oct_a)
                le({v0 + i: sign * w for i, w in face.items()}, oct_v)
        le({a0 + 2: 1.0}, params.acc_down_max_m_s2)  # NED: +z is down
        le({a0 + 2: -1.0}, params.acc_up_max_m_s2)
        le({v0 + 2: 1.0}, params.vel_down_max_m_s)
        le({v0 + 2: -1.0}, params.vel_up_max_m_s)
    for k in range(n):
        for j in range(p_slots):
            if active[k, j]:  # -(n·p_{k+1} + s_j) <= -b
                coef = {6 * (k + 1) + i: -float(normals[k, j, i]) for i in range(3)}
                coef[nx + nu + j] = -1.0
                le(coef, -float(offsets[k, j]))
    for j in range(p_slots):
        le({nx + nu + j: -1.0}, 0.0)
    a_all = sp.csc_matrix(np.vstack(eq_rows + g_rows))
    b_all = np.concatenate([*eq_rhs, np.array(h)])
    cones = [clarabel.ZeroConeT(6 * (n + 1)), clarabel.NonnegativeConeT(len(h))]
    settings_ = clarabel.DefaultSettings()
    settings_.verbose = False
    settings_.tol_gap_abs = settings_.tol_gap_rel = TOL_CLARABEL
    settings_.tol_feas = TOL_CLARABEL
    settings_.tol_ktratio = TOL_CLARABEL
    settings_.max_iter = 500
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(big_p)), c, a_all, b_all, cones,
                                    settings_)
    sol = solver.solve()
    assert str(sol.status) == "Solved", sol.status
    z = np.array(sol.x)
    return {"x": z[:nx].reshape(n + 1, 6), "a": z[nx:nx + nu].reshape(n, 3),
            "s": z[nx + nu:]}


def _planes(n: int, p_max: int) -> PlaneSet:
    return PlaneSet.empty(n, p_max)


def compare(params: MpcParams, pos, vel, ref_pos, ref_vel, planes: PlaneSet | None = None,
            ) -> tuple[dict, object]:
    """Solve with the MPC and with the oracle; assert they agree; return both."""
    n, p_max = params.horizon_steps, params.max_planes_per_step
    planes = planes or _planes(n, p_max)
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    plan = MpcSolver(params).solve(MpcProblem(0.0, pos, vel, ref_pos, ref_vel, planes,
                                              np.zeros(3)))
    assert plan.status is PlanStatus.OPTIMAL, plan.status
    ref = np.hstack([ref_pos, ref_vel])
    want = eq11_clarabel(params, np.r_[pos, vel], ref, planes.normals, planes.offsets,
                         planes.active)
    tr = plan.trajectory
    np.testing.assert_allclose(plan.first_acc_ned_m_s2, want["a"][0], rtol=0, atol=ACC_TOL)
    np.testing.assert_allclose(tr.acc_ned_m_s2[:-1], want["a"], rtol=0, atol=ACC_TOL)
    np.testing.assert_allclose(tr.pos_ned_m, want["x"][:, :3], rtol=0, atol=POS_TOL)
    np.testing.assert_allclose(tr.vel_ned_m_s, want["x"][:, 3:], rtol=0, atol=ACC_TOL)
    used = planes.active.any(axis=0)
    want_slack = max(0.0, float(want["s"][used].max())) if used.any() else 0.0
    assert plan.stats.max_slack_m == pytest.approx(want_slack, abs=POS_TOL)
    return want, plan


def _line(params: MpcParams, start, vel) -> tuple[np.ndarray, np.ndarray]:
    t = params.dt_s * np.arange(params.horizon_steps + 1)
    start, vel = np.asarray(start, float), np.asarray(vel, float)
    return start + t[:, None] * vel, np.tile(vel, (len(t), 1))


@pytest.mark.parametrize("terminal", [0.0, 5.0])
def test_unconstrained_tracking_matches(terminal):
    params = MpcParams(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000,
                       terminal_q_multiple=terminal)
    ref_pos, ref_vel = _line(params, [0.0, 0.0, -2.0], [0.5, 0.2, -0.1])
    want, _ = compare(params, [-0.3, 0.2, -1.9], [0.1, -0.1, 0.05], ref_pos, ref_vel)
    assert np.linalg.norm(want["a"][0]) > 0.3  # a non-trivial first input


def test_input_and_velocity_bounds_active_diagonal():
    """A reference far to the north-west and above: the a_xy octagon (both diagonal faces in
    turn), the climb bound and the velocity octagon are all active."""
    params = TIGHT
    n = params.horizon_steps
    far = np.tile([30.0, -30.0, -12.0], (n + 1, 1))
    want, _ = compare(params, [0, 0, -2], [0.5, 0.3, 0.0], far, np.zeros((n + 1, 3)))
    a_lim = G_M_S2 * math.tan(params.tilt_max_rad) * math.cos(math.pi / 8)
    diag = np.abs(want["a"][:, 0] - want["a"][:, 1]) / math.sqrt(2.0)
    assert diag.max() == pytest.approx(a_lim, abs=1e-6)  # on the (a_n - a_e) face
    assert want["a"][:, 2].min() == pytest.approx(-params.acc_up_max_m_s2, abs=1e-6)
    v = want["x"][1:, 3:]
    assert (np.abs(v[:, 0] - v[:, 1]) / math.sqrt(2.0)).max() == pytest.approx(
        params.vel_xy_max_m_s * math.cos(math.pi / 8), abs=1e-6)


def test_descent_bounds_active():
    params = TIGHT
    n = params.horizon_steps
    low = np.tile([0.0, 0.0, 8.0], (n + 1, 1))  # 10 m below (NED +z)
    want, _ = compare(params, [0, 0, -2], [0, 0, 0], low, np.zeros((n + 1, 3)))
    assert want["a"][:, 2].max() == pytest.approx(params.acc_down_max_m_s2, abs=1e-6)
    assert want["x"][1:, 5].max() == pytest.approx(params.vel_down_max_m_s, abs=1e-6)


def _obstacle_planes(params: MpcParams, p_hat: np.ndarray, centre0, vel, radius: float,
                     slot: int, planes: PlaneSet) -> None:
    """A sphere moving at constant velocity: n_k = unit(p̂_k − o_k), b_k = n_k·o_k + r + d,
    written here from Fig 4 (d = vehicle radius 0.25 + obstacle margin)."""
    t = params.dt_s * np.arange(1, params.horizon_steps + 1)
    o = np.asarray(centre0, float) + t[:, None] * np.asarray(vel, float)
    d = p_hat[1:] - o
    nrm = d / np.linalg.norm(d, axis=1, keepdims=True)
    planes.normals[:, slot] = nrm
    planes.offsets[:, slot] = np.einsum("ki,ki->k", nrm, o) + radius + 0.25 \
        + params.obstacle_margin_m
    planes.active[:, slot] = True


def test_moving_obstacle_planes_active():
    """An obstacle crossing the reference ahead: its planes bind, the slack stays 0."""
    params = TIGHT
    n, p_max = params.horizon_steps, params.max_planes_per_step
    ref_pos, ref_vel = _line(params, [0.0, 0.0, -2.0], [1.5, 0.0, 0.0])
    planes = _planes(n, p_max)
    _obstacle_planes(params, ref_pos, [2.0, 1.5, -2.0], [0.0, -1.0, 0.0], 0.5, 0, planes)
    _obstacle_planes(params, ref_pos, [0.5, -2.5, -2.3], [0.3, 1.2, 0.0], 0.4, 2, planes)
    want, _ = compare(params, [0, 0, -2], [1.5, 0, 0], ref_pos, ref_vel, planes)
    margins = np.einsum("kpi,ki->kp", planes.normals, want["x"][1:, :3]) - planes.offsets
    assert margins[planes.active].min() == pytest.approx(0.0, abs=1e-6)  # a plane binds
    assert want["s"].max() < 1e-6


def test_violated_plane_gives_the_same_slack():
    """Starting 1 m on the wrong side of a wall: both solutions pay the same slack."""
    params = TIGHT
    n, p_max = params.horizon_steps, params.max_planes_per_step
    ref = np.tile([0.0, 0.0, -2.0], (n + 1, 1))
    planes = _planes(n, p_max)
    planes.normals[:, 1] = [0.6, 0.8, 0.0]
    planes.offsets[:, 1] = 1.0  # we start at n·p = 0
    planes.active[:, 1] = True
    planes.normals[5:, 3] = [0.0, 0.0, -1.0]  # and a ceiling-ish plane from step 6 on
    planes.offsets[5:, 3] = 1.8
    planes.active[5:, 3] = True
    _want, plan = compare(params, [0, 0, -2], [0, 0, 0], ref, np.zeros((n + 1, 3)), planes)
    assert plan.stats.max_slack_m > 0.1


vec3 = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)


@settings(max_examples=30, deadline=None)
@given(pos_off=vec3, vel=vec3, ref_vel=vec3, ob_off=vec3, ob_vel=vec3,
       radius=st.floats(0.2, 0.8), with_obstacle=st.booleans())
def test_random_problems_match(pos_off, vel, ref_vel, ob_off, ob_vel, radius, with_obstacle):
    params = TIGHT
    n, p_max = params.horizon_steps, params.max_planes_per_step
    ref_pos, ref_v = _line(params, [0.0, 0.0, -3.0], 2.0 * np.array(ref_vel))
    planes = _planes(n, p_max)
    if with_obstacle:  # ahead of the reference's mid-point, moving towards it
        mid = ref_pos[n // 2]
        centre = mid + 2.0 * np.array(ob_off)
        centre_0 = centre - params.dt_s * (n // 2) * np.array(ob_vel)
        if np.linalg.norm(ref_pos[1:] - (centre_0 + params.dt_s * np.arange(1, n + 1)[:, None]
                                         * np.array(ob_vel)), axis=1).min() > 1e-3:
            _obstacle_planes(params, ref_pos, centre_0, ob_vel, radius, 1, planes)
    compare(params, ref_pos[0] + np.array(pos_off), 1.5 * np.array(vel), ref_pos, ref_v,
            planes)
