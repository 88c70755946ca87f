"""The safety filter: one small QP that changes each vehicle's acceleration as little as needed
so that every nearby pair keeps a safety barrier ≥ 0 (docs/safety.md).

Model: each vehicle is a double integrator, p̈_i = u_i, |u_i|∞ ≤ a_max (local NED). For a pair
(i, j), Δp = p_i − p_j, Δv = v_i − v_j, and one *component* of the separation spec's cylinder:

- horizontal (side by side): d = ‖Δp_ne‖, n = Δp_ne/d, D = horizontal_m;
- vertical (stacked): d = |Δp_d|, n = sign(Δp_d)·e_d, D = vertical_m.

The barrier (Wang, Ames, Egerstedt, arXiv 1609.00651) on that component, with the pair's
relative braking deceleration A = ``a_brake_m_s2`` and D_eff = D + margin + delay bound:

    h = √(2A(d − D_eff)) + ḋ − c,      ḋ = nᵀΔv,  c = the delay margin (below)

h ≥ 0 says: braking at A along n stops the pair before d = D_eff. Its derivative along the
dynamics is ḣ = A ḋ/√(2A(d − D_eff)) + (‖Δv_⊥‖²)/d + nᵀ(u_i − u_j) (the middle term, the
turn of n, is 0 for the vertical component), so the barrier condition ḣ + γ h ≥ 0 is one
linear row per pair:

    nᵀ(u_i − u_j) ≥ b = −γ h − A ḋ/√(2A(d − D_eff)) − ‖Δv_⊥‖²/d,   capped at b ≤ A,

and b = A inside the component (d < D_eff). On h ≥ 0 the cap never binds (there
−ḋ ≤ √(2A(d − D_eff)), so b ≤ A); below it, it asks the pair for its full braking A along n
instead of an impossible recovery, so a lone pair's row is always feasible (A ≤ 2 a_max ≤ the
most nᵀ(u_i − u_j) the box allows).

**Cylinder.** ratio ≥ 1 holds when either component keeps d ≥ D. The pair is constrained on
the component with the larger h: max(h_h, h_v) is the nonsmooth barrier of the union of the two
safe sets (Glotfelter, Cortés, Egerstedt 2017), and choosing by h (not by the spec's distance
term alone) never picks a component whose barrier is negative while the other's is positive.
Where the components' h are equal both are safe; ties go to the horizontal component. One
exception, when both are negative: if only one component is still outside its band
(d > D_eff), the pair is constrained on that one. Inside a band h is below −√(2A·depth), so a
pair at one altitude that closes too fast horizontally would otherwise be sent apart
vertically, a recovery of 1.5 m or more, while it meets horizontally.

**Class K.** Linear, γ h (γ in 1/s): the filter runs at a sample period T, and h_{k+1} ≈
(1 − γT)·h_k stays ≥ 0 whenever γT ≤ 1 (the first-order discrete-time condition). The paper's
γh³ has γ in s/m² and its discrete step keeps h ≥ 0 only for h < 1/√(γT).

**Delay.** Each vehicle's state is measured ``age_s`` ago. It is carried forward by its age
under the acceleration it was commanded (``u_carry``); if its true acceleration differs by at
most e = ``accel_error_m_s2``, its true position differs by ≤ ½ e·age² and its velocity by
≤ e·age (Euclidean). For the pair these add (e_p = e_p,i + e_p,j, e_v likewise): D_eff gains
e_p, and h loses c = e_v + 2 e_p ‖Δv‖/d (the range rate's error: ‖Δv − Δv̂‖ plus the turn of n,
‖n − n̂‖ ≤ 2 e_p/d). So h computed on the prediction is a lower bound of the true h.

Pure: numpy and OSQP, model types in, a typed :class:`BarrierResult` out, never an exception
for a numeric state (non-finite inputs are refused with :class:`BarrierInputError`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from enum import Enum

import numpy as np
import osqp
import scipy.sparse as sp

from gcs.errors import UserError
from gcs.model.geometry import Shape
from gcs.model.separation import SeparationSpec
from gcs.safety.obstacles import ObstacleRows, obstacle_rows
from gcs.safety.row import distance_row

HORIZONTAL, VERTICAL = 0, 1  # barrier component of a pair (BarrierResult.mode)
_SLACK_MIN_M = 1e-12  # distance floor of the turn terms' 1/d (coincident pairs)
_TIGHTEN_M_S2 = 1e-5  # rows are solved this much tighter, so OSQP's tolerance lands inside
_ROW_TOL_M_S2 = 1e-6  # a row counts as satisfied / binding within this


class BarrierParamError(UserError):
    """A barrier parameter out of range (names the field and value)."""


class BarrierInputError(ValueError):
    """States or accelerations of the wrong shape or not finite."""


@dataclass(frozen=True)
class BarrierParams:
    """The filter's tuning (SI units; defaults and their reasons in docs/safety.md)."""

    a_max_m_s2: float = 3.0  # |u_i|∞: per-axis acceleration bound (the MPC's acc_down 3.0)
    a_brake_m_s2: float = 1.5  # the pair's relative braking deceleration A (≤ 2·a_max);
                               # a_max/2: a vehicle's authority is shared by its pairs
    gamma_1_s: float = 5.0  # class-K gain of ḣ ≥ −γh (γ·T ≤ 1 at the filter's period T)
    range_m: float = 8.0  # rows are built for pairs closer (3D) than this, or than
                          # row_range_m when the fleet is faster (docs/safety.md)
    margin_m: float = 0.25  # added to D: sample-and-hold, tracking lag (docs/safety.md)
    accel_error_m_s2: float = 1.0  # true − assumed acceleration bound over a state's age

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            positive = f.name not in ("margin_m", "accel_error_m_s2")
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and (value > 0 if positive else value >= 0)):
                raise BarrierParamError(
                    f"barrier {f.name} = {value!r}: must be a finite number "
                    f"{'> 0' if positive else '≥ 0'}")
        if self.a_brake_m_s2 > 2 * self.a_max_m_s2:
            raise BarrierParamError(
                f"barrier a_brake_m_s2 = {self.a_brake_m_s2!r}: must be ≤ 2·a_max_m_s2 "
                f"({2 * self.a_max_m_s2}), what a pair can brake at")


class FilterStatus(Enum):
    CLEAR = "clear"  # the nominal accelerations satisfy every row: returned unchanged
    FILTERED = "filtered"  # the QP changed some accelerations
    INACCURATE = "inaccurate"  # the QP's answer misses a row by more than the row tolerance
    INFEASIBLE = "infeasible"  # no acceleration satisfies every row: brake the involved
    SOLVER_FAILED = "solver_failed"  # OSQP gave no solution: brake the involved

    @property
    def braking(self) -> bool:
        return self in (FilterStatus.INFEASIBLE, FilterStatus.SOLVER_FAILED)


@dataclass(frozen=True)
class BarrierResult:
    """One solve. Pair arrays (K,) index the N vehicles of the call; u is (N, 3) m/s²."""

    status: FilterStatus
    u_ned_m_s2: np.ndarray  # the accelerations to command (braking ones when status.braking)
    u_nom_ned_m_s2: np.ndarray  # the nominal ones, as given
    pos_pred_ned_m: np.ndarray  # the states carried forward by their age
    vel_pred_ned_m_s: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    mode: np.ndarray  # HORIZONTAL / VERTICAL per pair
    normal: np.ndarray  # (K, 3): the row is normalᵀ(u_i − u_j) ≥ bound
    bound_m_s2: np.ndarray
    h_m_s: np.ndarray  # barrier value (delay margin included)
    ratio: np.ndarray  # spec ratio of the predicted positions
    nominal_ok: np.ndarray  # (K,) the nominal accelerations satisfy the row
    iterations: int = 0
    obstacles: ObstacleRows = field(default_factory=ObstacleRows.none)  # vehicle-obstacle rows

    @property
    def involved(self) -> np.ndarray:
        """(N,) vehicles that appear in a row."""
        mask = np.zeros(len(self.u_ned_m_s2), bool)
        mask[self.pair_i] = True
        mask[self.pair_j] = True
        mask[self.obstacles.vehicle] = True
        return mask

    @property
    def changed(self) -> np.ndarray:
        """(N,) vehicles whose command differs from the nominal (by > 1e-6 m/s²)."""
        return np.any(np.abs(self.u_ned_m_s2 - self.u_nom_ned_m_s2) > 1e-6, axis=1)

    @property
    def active(self) -> np.ndarray:
        """(K,) rows that bind at the answer or that the nominal accelerations violate."""
        return ~self.nominal_ok | (self.row_margin() <= _TIGHTEN_M_S2 + _ROW_TOL_M_S2)

    def row_margin(self, u_ned_m_s2: np.ndarray | None = None) -> np.ndarray:
        """(K,) normalᵀ(u_i − u_j) − bound for ``u`` (default: the answer); ≥ 0 satisfies."""
        u = self.u_ned_m_s2 if u_ned_m_s2 is None else u_ned_m_s2
        du = u[self.pair_i] - u[self.pair_j]
        return np.einsum("kc,kc->k", self.normal, du) - self.bound_m_s2


def _checked(name: str, a: np.ndarray, n: int | None) -> np.ndarray:
    a = np.asarray(a, float)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and len(a) != n):
        raise BarrierInputError(f"barrier {name} must have shape (N, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise BarrierInputError(f"barrier {name} has non-finite values")
    return a


def braking_acceleration(vel_ned_m_s: np.ndarray, a_max_m_s2: float,
                         period_s: float) -> np.ndarray:
    """(N, 3) decelerations along −v within the box, reaching v = 0 without overshoot:
    u = −v / max(‖v‖∞/a_max, period) (the last resort when the QP has no answer)."""
    v = np.asarray(vel_ned_m_s, float)
    t_stop = np.maximum(np.max(np.abs(v), axis=1) / a_max_m_s2, period_s)
    return -v / t_stop[:, None]


def candidate_pairs(pos_ned_m: np.ndarray, range_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j) closer than ``range_m`` (3D), in lexicographic order."""
    n = len(pos_ned_m)
    i, j = np.triu_indices(n, 1)
    d2 = np.sum((pos_ned_m[i] - pos_ned_m[j]) ** 2, axis=1)
    keep = d2 < range_m * range_m
    return i[keep], j[keep]


def row_range_m(vel_ned_m_s: np.ndarray, e_p_m: np.ndarray, e_v_m_s: np.ndarray,
                spec: SeparationSpec, params: BarrierParams, reach_m_s2: float) -> float:
    """3D distance beyond which a pair's row holds for any accelerations within ``reach``
    per axis (so it is not built): ``params.range_m`` or more. With s the largest closing
    speed (2·max‖v‖ + delay margins), a component at distance d' = d − D_eff with
    √(2A d') ≥ s + (2√2·reach + A)/γ has b ≤ −2√2·reach, below what nᵀ(u_i − u_j) can
    reach; the larger component of a pair is ≥ its 3D distance / √2."""
    a = params.a_brake_m_s2
    s = 2.0 * float(np.max(np.linalg.norm(vel_ned_m_s, axis=1), initial=0.0)) + 2.0 * float(
        np.max(e_v_m_s, initial=0.0))
    depth = max(spec.horizontal_m, spec.vertical_m) + params.margin_m + 2.0 * float(
        np.max(e_p_m, initial=0.0))
    root = s + (2.0 * math.sqrt(2.0) * reach_m_s2 + a) / params.gamma_1_s
    return max(params.range_m, math.sqrt(2.0) * (depth + root * root / (2.0 * a)))


def _implied_by_box(rows: PairRows, reach_m_s2: float) -> np.ndarray:
    """(K,) rows any accelerations within ``reach`` per axis satisfy: b ≤ −2·reach·‖n‖₁."""
    return rows.bound_m_s2 <= -2.0 * reach_m_s2 * np.sum(np.abs(rows.normal), axis=1)


@dataclass(frozen=True)
class PairRows:
    """Barrier rows of K pairs (see the module docstring for each quantity)."""

    mode: np.ndarray
    normal: np.ndarray
    bound_m_s2: np.ndarray
    h_m_s: np.ndarray


def pair_rows(dp: np.ndarray, dv: np.ndarray, e_p_m: np.ndarray, e_v_m_s: np.ndarray,
              spec: SeparationSpec, params: BarrierParams) -> PairRows:
    """Rows for pairs with relative states ``dp``, ``dv`` (K, 3) and delay bounds (K,)."""
    a = params.a_brake_m_s2
    k = len(dp)
    dh = np.hypot(dp[:, 0], dp[:, 1])
    n_h = np.zeros((k, 3))
    tiny = dh < 1e-9  # coincident horizontally: any horizontal normal (north) will do
    n_h[:, 0] = np.where(tiny, 1.0, dp[:, 0] / np.where(tiny, 1.0, dh))
    n_h[:, 1] = np.where(tiny, 0.0, dp[:, 1] / np.where(tiny, 1.0, dh))
    n_v = np.zeros((k, 3))
    n_v[:, 2] = np.where(dp[:, 2] >= 0.0, 1.0, -1.0)
    dz = np.abs(dp[:, 2])
    speed = np.linalg.norm(dv, axis=1)
    out = []
    for normal, d, depth_d, turn in (
            (n_h, dh, spec.horizontal_m, True), (n_v, dz, spec.vertical_m, False)):
        rdot = np.einsum("kc,kc->k", normal, dv)
        slack = d - (depth_d + params.margin_m + e_p_m)
        c = e_v_m_s + (2.0 * e_p_m * speed / np.maximum(d, _SLACK_MIN_M) if turn else 0.0)
        across2 = 0.0
        if turn:  # ‖Δv_ne‖² − ḋ² = the horizontal relative velocity across n, squared
            across2 = np.maximum(dv[:, 0] ** 2 + dv[:, 1] ** 2 - rdot**2, 0.0)
        # Inside the component (d < D_eff) its h stays negative whatever ḋ is (a pair
        # separating fast inside the vertical band is not safe by the vertical component),
        # and the pair is asked for its full braking A apart (recovery).
        h, bound = distance_row(slack, rdot, c, a, params.gamma_1_s,
                                across2 / np.maximum(d, _SLACK_MIN_M))
        out.append((normal, h, bound, slack > 0.0))
    # By h (the union of the two safe sets), except where only one component is still
    # outside its band: recovery is along that one (inside the other, nothing but it helps).
    outside_h, outside_v = out[0][3], out[1][3]
    vertical = np.where(outside_h != outside_v, outside_v, out[1][1] > out[0][1])
    pick = vertical[:, None]
    return PairRows(np.where(vertical, VERTICAL, HORIZONTAL).astype(np.int8),
                    np.where(pick, out[1][0], out[0][0]),
                    np.where(vertical, out[1][2], out[0][2]),
                    np.where(vertical, out[1][1], out[0][1]))


def filter_accelerations(pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                         u_nom_ned_m_s2: np.ndarray, spec: SeparationSpec,
                         params: BarrierParams, age_s: np.ndarray | float = 0.0,
                         u_carry_ned_m_s2: np.ndarray | None = None,
                         period_s: float = 0.05) -> BarrierResult:
    """Filter the nominal accelerations (N, 3) of N vehicles measured ``age_s`` ago (scalar or
    (N,), s), carried forward under ``u_carry`` (default: the nominal ones). Nominal
    accelerations that keep every row are returned as they are (even beyond the box); else one
    OSQP solve, whose answer is in the box. ``period_s``: how long the answer is held (it
    shapes the braking answer of a failed solve)."""
    p = _checked("pos_ned_m", pos_ned_m, None)
    n = len(p)
    v = _checked("vel_ned_m_s", vel_ned_m_s, n)
    u_nom = _checked("u_nom_ned_m_s2", u_nom_ned_m_s2, n)
    u_carry = u_nom if u_carry_ned_m_s2 is None else _checked("u_carry_ned_m_s2",
                                                               u_carry_ned_m_s2, n)
    age = _horizon("age_s", age_s, n)
    p = p + v * age[:, None] + 0.5 * u_carry * (age**2)[:, None]
    v = v + u_carry * age[:, None]
    return filter_predicted(p, v, u_nom, spec, params, age, period_s)


def _horizon(name: str, value: np.ndarray | float, n: int) -> np.ndarray:
    out = np.broadcast_to(np.asarray(value, float), (n,))
    if not (np.all(np.isfinite(out)) and np.all(out >= 0)):
        raise BarrierInputError(f"barrier {name} must be finite and ≥ 0, got {value!r}")
    return out


def filter_predicted(pos_pred_ned_m: np.ndarray, vel_pred_ned_m_s: np.ndarray,
                     u_nom_ned_m_s2: np.ndarray, spec: SeparationSpec, params: BarrierParams,
                     horizon_s: np.ndarray | float, period_s: float = 0.05,
                     obstacles: Sequence[Shape] = ()) -> BarrierResult:
    """As :func:`filter_accelerations`, for states the caller already predicted to the time
    the answer takes effect, ``horizon_s`` (scalar or (N,), s) after each was measured: the
    horizon sizes the delay bounds (e_p = ½·e·h², e_v = e·h, e = ``accel_error_m_s2``).
    ``obstacles``: static shapes each vehicle keeps ``spec.clearance_m(margin_m)`` from
    (gcs/safety/obstacles.py)."""
    p = _checked("pos_pred_ned_m", pos_pred_ned_m, None)
    n = len(p)
    v = _checked("vel_pred_ned_m_s", vel_pred_ned_m_s, n)
    box = params.a_max_m_s2
    # Not clipped: a nominal beyond the box that keeps every row is passed as it is (the rows
    # are the safety condition; the box is what the filter itself may command).
    u_nom = _checked("u_nom_ned_m_s2", u_nom_ned_m_s2, n)
    age = _horizon("horizon_s", horizon_s, n)
    e_p = 0.5 * params.accel_error_m_s2 * age**2
    e_v = params.accel_error_m_s2 * age
    # Rows every acceleration within `reach` (per axis) satisfies are not built: `reach`
    # covers the box (what the QP commands) and every nominal (what the others keep).
    reach = max(box, float(np.max(np.abs(u_nom), initial=0.0)))
    i, j = candidate_pairs(p, row_range_m(v, e_p, e_v, spec, params, reach))
    rows = pair_rows(p[i] - p[j], v[i] - v[j], e_p[i] + e_p[j], e_v[i] + e_v[j], spec, params)
    needed = ~_implied_by_box(rows, reach)
    i, j = i[needed], j[needed]
    rows = PairRows(rows.mode[needed], rows.normal[needed], rows.bound_m_s2[needed],
                    rows.h_m_s[needed])
    ratio = spec.ratio(p[i], p[j])
    obs = obstacle_rows(p, v, e_p, e_v, obstacles, spec.clearance_m(params.margin_m),
                        params.a_brake_m_s2, params.gamma_1_s, reach)

    def result(status: FilterStatus, u: np.ndarray, ok: np.ndarray, iters: int = 0
               ) -> BarrierResult:
        return BarrierResult(status, u, u_nom, p, v, i, j, rows.mode, rows.normal,
                             rows.bound_m_s2, rows.h_m_s, ratio, ok, iters, obs)

    du = u_nom[i] - u_nom[j]
    nominal_ok = np.einsum("kc,kc->k", rows.normal, du) >= rows.bound_m_s2
    if np.all(nominal_ok) and np.all(obs.margin(u_nom) >= 0.0):
        return result(FilterStatus.CLEAR, u_nom.copy(), nominal_ok)
    status, u_sub, iters = _solve(u_nom, i, j, rows, obs, box)
    if status.braking:
        u = u_nom.copy()
        involved = np.union1d(np.union1d(i, j), obs.vehicle)
        u[involved] = braking_acceleration(v[involved], box, period_s)
        return result(status, u, nominal_ok, iters)
    res = result(status, u_sub, nominal_ok, iters)
    worst = min(np.min(res.row_margin(), initial=np.inf),
                np.min(obs.margin(u_sub), initial=np.inf))
    if status is FilterStatus.FILTERED and worst < -_ROW_TOL_M_S2:
        res = result(FilterStatus.INACCURATE, u_sub, nominal_ok, iters)
    return res


def _solve(u_nom: np.ndarray, i: np.ndarray, j: np.ndarray, rows: PairRows,
           obs: ObstacleRows, box: float) -> tuple[FilterStatus, np.ndarray, int]:
    """min Σ‖u − u_nom‖² over the vehicles in a row, rows and box; others keep u_nom."""
    involved = np.union1d(np.union1d(i, j), obs.vehicle).astype(int)
    m = len(involved)
    slot = np.full(len(u_nom), -1)
    slot[involved] = np.arange(m)
    k = len(i)
    xyz = np.arange(3)
    cols = np.concatenate([3 * slot[i][:, None] + xyz, 3 * slot[j][:, None] + xyz],
                          axis=1).ravel()
    vals = np.concatenate([rows.normal, -rows.normal], axis=1).ravel()
    pair_block = sp.csc_matrix((vals, (np.repeat(np.arange(k), 6), cols)), shape=(k, 3 * m))
    n_obs = len(obs)
    obs_cols = (3 * slot[obs.vehicle][:, None] + xyz).ravel()
    obs_block = sp.csc_matrix((obs.normal.ravel(), (np.repeat(np.arange(n_obs), 3), obs_cols)),
                              shape=(n_obs, 3 * m))
    a_mat = sp.vstack([pair_block, obs_block, sp.identity(3 * m, format="csc")], format="csc")
    x_nom = u_nom[involved].ravel()
    lo = np.concatenate([rows.bound_m_s2 + _TIGHTEN_M_S2, obs.bound_m_s2 + _TIGHTEN_M_S2,
                         np.full(3 * m, -box)])
    hi = np.concatenate([np.full(k + n_obs, np.inf), np.full(3 * m, box)])
    solver = osqp.OSQP()
    solver.setup(2.0 * sp.identity(3 * m, format="csc"), -2.0 * x_nom, a_mat, lo, hi,
                 verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=True, max_iter=10000)
    res = solver.solve(raise_error=False)
    info = res.info
    u = u_nom.copy()
    if info.status_val in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                           osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
        return FilterStatus.INFEASIBLE, u, int(info.iter)
    x = res.x
    if info.status_val not in (osqp.SolverStatus.OSQP_SOLVED,
                               osqp.SolverStatus.OSQP_SOLVED_INACCURATE) or x is None or not (
            np.all(np.isfinite(x))):
        return FilterStatus.SOLVER_FAILED, u, int(info.iter)
    u[involved] = np.clip(x.reshape(m, 3), -box, box)
    return FilterStatus.FILTERED, u, int(info.iter)
