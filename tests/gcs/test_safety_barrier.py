"""The barrier filter (gcs/safety/barrier.py) against oracles written here from the math:
the barrier h and its time derivative (by finite differences along the double integrator, not
the module's closed form), an interior-point solve of the same QP (Clarabel), and closed loops
of double integrators integrated here, with and without measurement delay."""

import math

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from gcs.model.separation import SeparationSpec
from gcs.safety.barrier import (
    BarrierInputError,
    BarrierParamError,
    BarrierParams,
    FilterStatus,
    filter_accelerations,
)

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
PARAMS = BarrierParams()
A_MAX = PARAMS.a_max_m_s2


# ------------------------------------------------------------------ oracle math (independent)
def comp_h(dp, dv, vertical, depth_m, a_brake):
    """h of one component, from the definition: √(2A(d − D)) + ḋ (−√ inside, and ḋ ≤ 0 there)."""
    if vertical:
        d = abs(dp[2])
        rdot = math.copysign(1.0, dp[2]) * dv[2] if dp[2] != 0 else dv[2]
    else:
        d = math.hypot(dp[0], dp[1])
        rdot = (dp[0] * dv[0] + dp[1] * dv[1]) / d
    slack = d - depth_m
    if slack >= 0:
        return math.sqrt(2 * a_brake * slack) + rdot
    return -math.sqrt(2 * a_brake * -slack) + min(rdot, 0.0)


def pair_h(dp, dv, params=PARAMS):
    """(h, vertical?) of a pair: the larger component's h (ties horizontal); but where only one
    component is outside its band (distance > depth), that one."""
    hh = comp_h(dp, dv, False, SPEC.horizontal_m + params.margin_m, params.a_brake_m_s2)
    hv = comp_h(dp, dv, True, SPEC.vertical_m + params.margin_m, params.a_brake_m_s2)
    out_h = math.hypot(dp[0], dp[1]) > SPEC.horizontal_m + params.margin_m
    out_v = abs(dp[2]) > SPEC.vertical_m + params.margin_m
    if out_h != out_v:
        return (hv, True) if out_v else (hh, False)
    return (hv, True) if hv > hh else (hh, False)


def h_dot_fd(dp, dv, du, vertical, params=PARAMS, eps=1e-6):
    """dh/dt of the chosen component along ṗ = v, v̇ = u, central differences."""
    depth = (SPEC.vertical_m if vertical else SPEC.horizontal_m) + params.margin_m

    def at(t):
        return comp_h(dp + dv * t + 0.5 * du * t * t, dv + du * t, vertical, depth,
                      params.a_brake_m_s2)
    return (at(eps) - at(-eps)) / (2 * eps)


def normal_of(dp, vertical):
    if vertical:
        return np.array([0.0, 0.0, 1.0 if dp[2] >= 0 else -1.0])
    d = math.hypot(dp[0], dp[1])
    return np.array([dp[0] / d, dp[1] / d, 0.0])


def oracle_rows(pos, vel, params=PARAMS):
    """Every pair's row from the math: nᵀ(u_i − u_j) ≥ b = min(−γh − (ḣ − nᵀΔu), A)."""
    rows = []
    n = len(pos)
    for i in range(n):
        for j in range(i + 1, n):
            dp, dv = pos[i] - pos[j], vel[i] - vel[j]
            h, vertical = pair_h(dp, dv, params)
            nrm = normal_of(dp, vertical)
            depth = (SPEC.vertical_m if vertical else SPEC.horizontal_m) + params.margin_m
            slack = (abs(dp[2]) if vertical else math.hypot(dp[0], dp[1])) - depth
            if slack > 0:
                drift = h_dot_fd(dp, dv, np.zeros(3), vertical, params)  # ḣ with Δu = 0
                b = min(-params.gamma_1_s * h - drift, params.a_brake_m_s2)
            else:  # inside: full braking apart
                b = params.a_brake_m_s2
            rows.append((i, j, nrm, b, h, vertical, slack))
    return rows


def clarabel_solve(u_nom, rows, a_max):
    """min Σ‖u − u_nom‖² s.t. rows and |u|∞ ≤ a_max, by Clarabel (interior point)."""
    n = len(u_nom)
    m = 3 * n
    a_rows, b_vec = [], []
    for i, j, nrm, b, *_ in rows:
        r = np.zeros(m)
        r[3 * i:3 * i + 3] = -nrm
        r[3 * j:3 * j + 3] = nrm
        a_rows.append(r)
        b_vec.append(-b)
    a_mat = np.vstack([*a_rows, np.eye(m), -np.eye(m)])
    rhs = np.concatenate([b_vec, np.full(2 * m, a_max)])
    p_mat = sp.triu(sp.csc_matrix(2.0 * np.eye(m))).tocsc()
    settings_ = clarabel.DefaultSettings()
    settings_.verbose = False
    settings_.tol_gap_abs = settings_.tol_gap_rel = settings_.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(p_mat, -2.0 * u_nom.ravel(), sp.csc_matrix(a_mat), rhs,
                                    [clarabel.NonnegativeConeT(len(rhs))], settings_)
    sol = solver.solve()
    return str(sol.status), np.array(sol.x).reshape(n, 3)


def best_row_margin(n, rows, a_max):
    """max t s.t. every row holds with margin t, |u|∞ ≤ a_max (an LP, HiGHS): < 0 means the
    rows are infeasible in the box."""
    m = 3 * n
    a_ub, b_ub = [], []
    for i, j, nrm, b, *_ in rows:  # −nᵀ(u_i − u_j) + t ≤ −b
        r = np.zeros(m + 1)
        r[3 * i:3 * i + 3] = -nrm
        r[3 * j:3 * j + 3] = nrm
        r[m] = 1.0
        a_ub.append(r)
        b_ub.append(-b)
    c = np.zeros(m + 1)
    c[m] = -1.0
    bounds = [(-a_max, a_max)] * m + [(None, 10.0)]
    out = linprog(c, A_ub=np.array(a_ub), b_ub=np.array(b_ub), bounds=bounds, method="highs")
    assert out.status == 0
    return -out.fun


# ------------------------------------------------------------------ strategies
def fleets(n_min=2, n_max=6, spread=5.0, speed=3.0, acc_max=8.0):
    """Positions, velocities, nominal accelerations (by default beyond the 3 m/s² box too:
    an autopilot left alone may command that)."""
    coord = st.floats(-spread, spread, allow_nan=False)
    vel = st.floats(-speed, speed, allow_nan=False)
    acc = st.floats(-acc_max, acc_max, allow_nan=False)
    return st.integers(n_min, n_max).flatmap(lambda n: st.tuples(
        st.lists(st.tuples(coord, coord, coord), min_size=n, max_size=n),
        st.lists(st.tuples(vel, vel, vel), min_size=n, max_size=n),
        st.lists(st.tuples(acc, acc, acc), min_size=n, max_size=n)))


def arrays(f):
    pos, vel, acc = (np.array(x, float) for x in f)
    return pos, vel, acc


def distinct(pos):
    """No two vehicles (nearly) on one vertical line or one level: h is smooth there."""
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d = pos[i] - pos[j]
            if math.hypot(d[0], d[1]) < 1e-3:
                return False
    return True


# ------------------------------------------------------------------ (a) property: safe + minimal
@settings(max_examples=300, deadline=None)
@given(fleets())
def test_filtered_accelerations_satisfy_every_barrier_and_a_changed_answer_is_in_the_box(f):
    pos, vel, u_nom = arrays(f)
    assume(distinct(pos))
    res = filter_accelerations(pos, vel, u_nom, SPEC, PARAMS)
    u = res.u_ned_m_s2
    if res.status is FilterStatus.CLEAR:
        assert np.array_equal(u, u_nom)
    else:  # the QP's vehicles get answers in the box
        assert np.all(np.abs(u[res.changed]) <= A_MAX + 1e-9)
    if res.status.braking:
        assert res.status is FilterStatus.INFEASIBLE
        return
    assert res.status in (FilterStatus.CLEAR, FilterStatus.FILTERED)
    # every pair, the dropped ones included, keeps its barrier condition (the oracle's rows)
    for i, j, nrm, b, h, vertical, _ in oracle_rows(pos, vel):
        du = u[i] - u[j]
        if b < PARAMS.a_brake_m_s2 - 1e-6:  # not capped: the barrier condition itself
            hdot = h_dot_fd(pos[i] - pos[j], vel[i] - vel[j], du, vertical)
            assert hdot + PARAMS.gamma_1_s * h >= -1e-4 * (1 + abs(hdot)), (i, j, h, hdot)
        else:  # h < 0: the pair brakes apart at A (or more)
            assert nrm @ du >= PARAMS.a_brake_m_s2 - 1e-5, (i, j, h)
    # minimal intervention: vehicles in no row keep their nominal acceleration
    assert np.array_equal(u[~res.involved], u_nom[~res.involved])


@settings(max_examples=200, deadline=None)
@given(fleets())
def test_nominal_that_satisfies_every_row_is_returned_unchanged(f):
    pos, vel, u_nom = arrays(f)
    assume(distinct(pos))
    first = filter_accelerations(pos, vel, u_nom, SPEC, PARAMS)
    assume(not first.status.braking)
    again = filter_accelerations(pos, vel, first.u_ned_m_s2, SPEC, PARAMS)
    assert again.status is FilterStatus.CLEAR
    assert np.array_equal(again.u_ned_m_s2, first.u_ned_m_s2)
    assert not again.changed.any()


def test_separating_pair_is_left_alone_and_closing_pair_is_braked():
    pos = np.array([[0.0, 0, -5], [2.0, 0, -5]])
    apart = np.array([[-3.0, 0, 0], [3.0, 0, 0]])
    res = filter_accelerations(pos, np.zeros((2, 3)), apart, SPEC, PARAMS)
    assert res.status is FilterStatus.CLEAR
    assert np.array_equal(res.u_ned_m_s2, apart)
    vel = np.array([[1.5, 0, 0], [-1.5, 0, 0]])  # closing at 3 m/s, 2 m apart: h < 0
    res = filter_accelerations(pos, vel, -apart, SPEC, PARAMS)
    assert res.status is FilterStatus.FILTERED
    assert res.active.all()
    du = res.u_ned_m_s2[0] - res.u_ned_m_s2[1]
    assert du[0] <= -PARAMS.a_brake_m_s2 + 1e-5  # vehicle 0 (west) pushed west, 1 east


# ------------------------------------------------------------------ (b) oracle: same QP, Clarabel
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(fleets(spread=3.0, acc_max=A_MAX))
def test_osqp_answer_equals_an_interior_point_solve_of_the_qp_written_from_the_math(f):
    pos, vel, u_nom = arrays(f)
    assume(distinct(pos))
    res = filter_accelerations(pos, vel, u_nom, SPEC, PARAMS)
    rows = oracle_rows(pos, vel)
    status, u_ref = clarabel_solve(u_nom, rows, A_MAX)
    if res.status is FilterStatus.INFEASIBLE:  # the module solves its rows 1e-5 m/s² tighter
        assert best_row_margin(len(pos), rows, A_MAX) < 1e-5 + 1e-9
        return
    assume(status == "Solved")
    # OSQP eps 1e-7 with polishing, rows tightened by 1e-5 m/s²: measured differences ≤ 3e-5
    assert np.max(np.abs(res.u_ned_m_s2 - u_ref)) < 1e-4
    # the module's rows match the math (those it built; the others are implied by the box)
    for k in range(len(res.pair_i)):
        i, j = res.pair_i[k], res.pair_j[k]
        row = next(r for r in rows if r[0] == i and r[1] == j)
        assert res.h_m_s[k] == pytest.approx(row[4], abs=1e-9)
        if row[6] > 1e-3:  # central differences (eps 1e-6) need the root well away from 0
            assert res.bound_m_s2[k] == pytest.approx(row[3], rel=1e-5, abs=1e-5)
        assert np.allclose(res.normal[k], row[2])


# ------------------------------------------------------------------ (c, d) closed loops
def run_closed_loop(pos, vel, params, delay_steps=0, seconds=4.0, period_s=0.05, sub=10):
    """Double integrators integrated exactly (ZOH) here; every vehicle's nominal command is
    a_max towards the origin on every axis (the box corner: all converge on one point). The
    filter sees the state ``delay_steps`` periods old, carried under the last command.
    Returns the smallest ratio of any pair at any of ``sub`` instants per period."""
    goal = np.array([0.0, 0.0, -5.0])
    history = [(pos.copy(), vel.copy())] * (delay_steps + 1)
    u_last = np.zeros_like(pos)
    worst = math.inf
    dt = period_s / sub
    for _ in range(int(seconds / period_s)):
        u_nom = A_MAX * np.sign(goal - pos)
        p_meas, v_meas = history[0]
        res = filter_accelerations(p_meas, v_meas, u_nom, SPEC, params,
                                   age_s=delay_steps * period_s, u_carry_ned_m_s2=u_last)
        u = res.u_ned_m_s2
        for _ in range(sub):
            pos = pos + vel * dt + 0.5 * u * dt * dt
            vel = vel + u * dt
            worst = min(worst, SPEC.pairwise_min_ratio(pos)[0])
        u_last = u
        history = [*history[1:], (pos.copy(), vel.copy())]
    return worst


def safe_start(pos, vel, params, age_s=0.0):
    """The oracle's h ≥ 0 for every pair, with the delay bound's margin when delayed."""
    e = params.accel_error_m_s2
    return all(row[4] >= 4 * e * age_s + 0.05 for row in oracle_rows(pos, vel, params))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(fleets(n_min=3, n_max=6, spread=6.0, speed=2.0))
def test_closed_loop_converging_at_a_max_never_breaks_the_spec(f):
    pos, vel, _ = arrays(f)
    pos[:, 2] -= 5.0
    assume(distinct(pos) and safe_start(pos, vel, PARAMS))
    assert run_closed_loop(pos, vel, PARAMS) >= 1.0


DELAYED = BarrierParams(accel_error_m_s2=2 * math.sqrt(3) * A_MAX)  # any change of command


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(fleets(n_min=3, n_max=5, spread=6.0, speed=2.0))
def test_closed_loop_with_delayed_measurements_never_breaks_the_spec(f):
    pos, vel, _ = arrays(f)
    pos[:, 2] -= 5.0
    assume(distinct(pos) and safe_start(pos, vel, DELAYED, age_s=0.1))
    assert run_closed_loop(pos, vel, DELAYED, delay_steps=2) >= 1.0


def test_head_on_pair_stops_outside_the_spec_with_and_without_delay():
    pos = np.array([[6.0, 0, -5], [-6.0, 0.1, -5]])
    vel = np.array([[-2.5, 0, 0], [2.5, 0, 0]])
    assert run_closed_loop(pos.copy(), vel.copy(), PARAMS, seconds=6) >= 1.0
    assert run_closed_loop(pos.copy(), vel.copy(), DELAYED, delay_steps=4, seconds=6) >= 1.0


# ------------------------------------------------------------------ bad input
def test_bad_parameters_and_inputs_are_refused_with_the_field_named():
    with pytest.raises(BarrierParamError, match="gamma_1_s"):
        BarrierParams(gamma_1_s=0.0)
    with pytest.raises(BarrierParamError, match="a_brake_m_s2"):
        BarrierParams(a_brake_m_s2=7.0, a_max_m_s2=3.0)
    with pytest.raises(BarrierInputError, match="vel_ned_m_s"):
        filter_accelerations(np.zeros((2, 3)), np.full((2, 3), np.nan), np.zeros((2, 3)),
                             SPEC, PARAMS)
    with pytest.raises(BarrierInputError, match="shape"):
        filter_accelerations(np.zeros((2, 2)), np.zeros((2, 3)), np.zeros((2, 3)), SPEC, PARAMS)
