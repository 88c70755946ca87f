"""The sparse QP of eq.11 with a fixed sparsity pattern, and its per-step vectors (vectorised).

Decision vector z = [x_0 … x_N (6 each), a_0 … a_{N−1} (3 each), s_1 … s_P]: states,
accelerations, one slack per plane *slot* shared by its N steps (an ℓ∞ exact penalty on that
plane's worst violation; per-row slacks would add N·P variables and rows for nothing).
OSQP form: min ½zᵀHz + gᵀz, l ≤ Mz ≤ u.

Cost   Σ_{k<N} ‖x_k − r_k‖²_Q + ‖a_k‖²_R + ‖x_N − r_N‖²_{Q_N} + Σ_j (w₁ s_j + w₂ s_j²)
Rows   dynamics   x_0 = x̂;  x_{k+1} − A x_k − B a_k = 0                   6(N+1)
       velocity   k = 1..N: v_n, v_e, v_d, (v_n ± v_e)/√2 in bounds          5N
       accel.     k = 0..N−1: a_n, a_e, a_d, (a_n ± a_e)/√2 in bounds         5N
       planes     n_kjᵀ p_k + s_j ≥ b_kj  (inactive: l = −∞)                  N·P
       slack      s_j ≥ 0                                                      P

The horizontal octagon rows are the regular octagon inscribed in the circle ‖·‖ ≤ limit
(bound limit·cos(π/8)), so anything they allow also satisfies the round limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gcs.local_planning.model import NU, NX, POS, VEL, DoubleIntegrator, stage_weights
from gcs.local_planning.model import terminal_weight as dare_terminal
from gcs.local_planning.params import MpcParams

OCTAGON = math.cos(math.pi / 8)  # apothem / circumradius of the inscribed octagon
_S2 = 1.0 / math.sqrt(2.0)
# Rows of the 5-row box+octagon block acting on a 3-vector (n, e, d).
BOUND_ROWS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [_S2, _S2, 0], [_S2, -_S2, 0]], float)
N_BOUND_ROWS = len(BOUND_ROWS)


@dataclass(frozen=True)
class Layout:
    """Index bookkeeping for z and for the constraint rows (named, no magic offsets)."""

    steps: int
    planes: int

    @property
    def x0(self) -> int:
        return 0

    @property
    def u0(self) -> int:
        return NX * (self.steps + 1)

    @property
    def s0(self) -> int:
        return self.u0 + NU * self.steps

    @property
    def n_var(self) -> int:
        return self.s0 + self.planes

    @property
    def row_dyn(self) -> int:
        return 0

    @property
    def row_vel(self) -> int:
        return NX * (self.steps + 1)

    @property
    def row_acc(self) -> int:
        return self.row_vel + N_BOUND_ROWS * self.steps

    @property
    def row_plane(self) -> int:
        return self.row_acc + N_BOUND_ROWS * self.steps

    @property
    def row_slack(self) -> int:
        return self.row_plane + self.steps * self.planes

    @property
    def n_row(self) -> int:
        return self.row_slack + self.planes

    def x_index(self, k: np.ndarray, i: np.ndarray) -> np.ndarray:
        return self.x0 + NX * k + i

    def u_index(self, k: np.ndarray, i: np.ndarray) -> np.ndarray:
        return self.u0 + NU * k + i


@dataclass
class QpMatrices:
    """H (upper triangle), M, and where the plane normals sit in M's CSC data."""

    hessian: sp.csc_matrix
    constraints: sp.csc_matrix
    normal_data_index: np.ndarray  # (N, P, 3) positions in constraints.data
    q: np.ndarray  # Q (6×6)
    r: np.ndarray  # R (3×3)
    q_terminal: np.ndarray  # Q_N (6×6)


# The slack variable is scaled, σ = κ·s with κ = w₁ / SLACK_COST_SCALED = 10, so its cost entry
# in g is 1e4 instead of w₁ = 1e5: OSQP's relative tolerances scale with ‖g‖∞, and the raw entry
# left warm-started first inputs ~0.1 m/s² (up to 1 m/s²) from an interior-point solve of the
# same QP; κ = 10 gives ~0.01. Larger κ (1e3, 1e4) stalled OSQP when a plane starts metres
# violated (σ then ~1e4): measured on the bench's recorded QPs and test_mpc's soft-plane case.
SLACK_COST_SCALED = 1.0e4


def slack_scale(params: MpcParams) -> float:
    """κ: the QP's slack variable is κ times the plane violation in metres."""
    return params.slack_linear_weight / SLACK_COST_SCALED


def _csc_with_positions(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple,
                        ) -> tuple[sp.csc_matrix, np.ndarray]:
    """CSC matrix keeping explicit zeros, and the data position of each input entry."""
    tags = np.arange(1, len(rows) + 1, dtype=float)
    tagged = sp.coo_matrix((tags, (rows, cols)), shape=shape).tocsc()
    if tagged.nnz != len(rows):
        raise ValueError("duplicate (row, col) entries in the QP layout")
    position = np.empty(len(rows), dtype=np.int64)
    position[tagged.data.astype(np.int64) - 1] = np.arange(tagged.nnz)
    data = np.empty(len(rows))
    data[position] = vals
    mat = sp.csc_matrix((data, tagged.indices.copy(), tagged.indptr.copy()), shape=shape)
    return mat, position


def build_matrices(params: MpcParams, layout: Layout) -> QpMatrices:
    """Assemble H and M once (fixed sparsity; normals start as (1, 0, 0) structural entries)."""
    n_steps, n_pl = layout.steps, layout.planes
    model = DoubleIntegrator(params.dt_s)
    q, r = stage_weights(params.q_pos, params.q_vel, params.r_acc)
    q_n = dare_terminal(model, q, r, params.terminal_q_multiple)
    # Hessian: block diagonal, upper triangle only.
    blocks = [2 * q] * n_steps + [2 * q_n] + [2 * r] * n_steps
    kappa = slack_scale(params)
    blocks.append(2 * params.slack_quadratic_weight / kappa**2 * np.eye(n_pl))
    hessian = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")

    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []

    def add(r_: np.ndarray, c_: np.ndarray, v_: np.ndarray) -> None:
        rows.append(np.ravel(r_))
        cols.append(np.ravel(c_))
        vals.append(np.ravel(np.broadcast_to(v_, np.shape(r_))))

    k_all = np.arange(n_steps + 1)
    i6 = np.arange(NX)
    # x_k coefficient +I on dynamics row block k (row k covers x_0 = x̂ and x_k − A x_{k−1} …).
    kk, ii = np.meshgrid(k_all, i6, indexing="ij")
    add(layout.row_dyn + NX * kk + ii, layout.x_index(kk, ii), 1.0)
    # −A on x_k and −B on a_k in row block k+1 (only A's and B's nonzeros are structural).
    a_mat, b_mat = model.a_mat, model.b_mat
    ar, ac = np.nonzero(a_mat)
    k1 = np.arange(n_steps)[:, None]
    add(layout.row_dyn + NX * (k1 + 1) + ar, layout.x_index(k1, ac), -a_mat[ar, ac])
    br, bc = np.nonzero(b_mat)
    add(layout.row_dyn + NX * (k1 + 1) + br, layout.u_index(k1, bc), -b_mat[br, bc])
    # Velocity rows for k = 1..N, acceleration rows for k = 0..N−1.
    jr, jc = np.nonzero(BOUND_ROWS)
    kv = np.arange(n_steps)[:, None]
    add(layout.row_vel + N_BOUND_ROWS * kv + jr, layout.x_index(kv + 1, VEL.start + jc),
        BOUND_ROWS[jr, jc])
    add(layout.row_acc + N_BOUND_ROWS * kv + jr, layout.u_index(kv, jc), BOUND_ROWS[jr, jc])
    # Plane rows: normal on p_k (k = 1..N) and +1 on the slack.
    kp, jp, ip = np.meshgrid(np.arange(n_steps), np.arange(n_pl), np.arange(3), indexing="ij")
    plane_row = layout.row_plane + n_pl * kp + jp
    first_normal = len(np.concatenate(rows)) if rows else 0
    add(plane_row, layout.x_index(kp + 1, POS.start + ip), np.where(ip == 0, 1.0, 0.0))
    add(plane_row[..., 0], layout.s0 + jp[..., 0], 1.0 / kappa)
    add(layout.row_slack + np.arange(n_pl), layout.s0 + np.arange(n_pl), 1.0)

    r_all, c_all, v_all = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    mat, position = _csc_with_positions(r_all, c_all, v_all, (layout.n_row, layout.n_var))
    normal_pos = position[first_normal:first_normal + n_steps * n_pl * 3]
    return QpMatrices(hessian, mat, normal_pos.reshape(n_steps, n_pl, 3), q, r, q_n)


class LinearCost:
    """g for reference states (N+1, 6); input and slack entries constant."""

    def __init__(self, mats: QpMatrices, layout: Layout, slack_linear_weight: float) -> None:
        self.mats = mats
        self.layout = layout
        self.g = np.zeros(layout.n_var)
        self.g[layout.s0:] = SLACK_COST_SCALED
        self._gx = self.g[layout.x0:layout.u0].reshape(layout.steps + 1, NX)
        self._minus_2q = -2.0 * mats.q
        self._minus_2q_terminal = -2.0 * mats.q_terminal

    def update(self, ref_state: np.ndarray) -> np.ndarray:
        np.matmul(ref_state, self._minus_2q, out=self._gx)  # Q symmetric
        np.matmul(self._minus_2q_terminal, ref_state[-1], out=self._gx[-1])
        return self.g


class Bounds:
    """l, u for the QP: constant rows precomputed once, per-step rows written in place."""

    def __init__(self, params: MpcParams, layout: Layout) -> None:
        self.params = params
        self.layout = layout
        n_steps, n_row = layout.steps, layout.n_row
        self.lo = np.zeros(n_row)
        self.hi = np.zeros(n_row)
        self._t_k = params.dt_s * np.arange(1, n_steps + 1)
        self._v_xy = params.vel_xy_max_m_s * OCTAGON
        self._a_xy = params.acc_xy_max_m_s2 * OCTAGON
        self._write_velocity(np.zeros(3))
        a_xy = self._a_xy
        acc_hi = np.array([a_xy, a_xy, params.acc_down_max_m_s2, a_xy, a_xy])
        acc_lo = np.array([-a_xy, -a_xy, -params.acc_up_max_m_s2, -a_xy, -a_xy])
        self.lo[layout.row_acc:layout.row_plane] = np.tile(acc_lo, n_steps)
        self.hi[layout.row_acc:layout.row_plane] = np.tile(acc_hi, n_steps)
        self.lo[layout.row_plane:layout.row_slack] = -np.inf
        self.hi[layout.row_plane:] = np.inf
        self._widened = False

    def _write_velocity(self, v0: np.ndarray) -> None:
        """Velocity rows; where v0 already exceeds a limit, the limit is widened to what a
        90 % braking effort from v0 reaches by step k (so braking stays feasible)."""
        p, lay = self.params, self.layout
        speed_xy = float(np.hypot(v0[0], v0[1]))
        xy = np.maximum(self._v_xy, speed_xy - 0.9 * self._a_xy * self._t_k)
        z_lo = np.minimum(-p.vel_up_max_m_s, v0[2] + 0.9 * p.acc_down_max_m_s2 * self._t_k)
        z_hi = np.maximum(p.vel_down_max_m_s, v0[2] - 0.9 * p.acc_up_max_m_s2 * self._t_k)
        hi = self.hi[lay.row_vel:lay.row_acc].reshape(lay.steps, N_BOUND_ROWS)
        lo = self.lo[lay.row_vel:lay.row_acc].reshape(lay.steps, N_BOUND_ROWS)
        hi[:] = xy[:, None]
        lo[:] = -xy[:, None]
        hi[:, 2] = z_hi
        lo[:, 2] = z_lo

    def update(self, x0: np.ndarray, plane_offsets: np.ndarray,
               plane_active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """l, u (views, overwritten next call) for initial state x0 and planes (N, P)."""
        p, lay = self.params, self.layout
        self.lo[:NX] = x0
        self.hi[:NX] = x0
        v0 = x0[VEL]
        exceeds = (float(np.hypot(v0[0], v0[1])) > self._v_xy or v0[2] < -p.vel_up_max_m_s
                   or v0[2] > p.vel_down_max_m_s)
        if exceeds or self._widened:
            self._write_velocity(v0)
            self._widened = exceeds
        self.lo[lay.row_plane:lay.row_slack] = np.where(plane_active, plane_offsets,
                                                         -np.inf).ravel()
        return self.lo, self.hi


_XY_ROWS_T = np.ascontiguousarray(BOUND_ROWS[[0, 1, 3, 4], :2].T)  # the octagon's normals


def clip_acceleration(params: MpcParams, acc: np.ndarray) -> np.ndarray:
    """Scale (…, 3) accelerations radially into the octagon and clip z: exactly inside bounds."""
    a = np.array(acc, float)
    flat = a.reshape(-1, 3)  # a view of the fresh copy
    limit = params.acc_xy_max_m_s2 * OCTAGON
    worst = np.abs(flat[:, :2] @ _XY_ROWS_T).max(axis=-1)
    over = worst > limit
    if over.any():  # only the rows outside the octagon are scaled (scale = 1 elsewhere)
        flat[over, :2] *= (limit / worst[over])[:, None]
    np.clip(flat[:, 2], -params.acc_up_max_m_s2, params.acc_down_max_m_s2, out=flat[:, 2])
    return a


def clip_vector(params: MpcParams, acc: list[float]) -> list[float]:
    """:func:`clip_acceleration` for one acceleration as three Python floats (no numpy)."""
    x, y, z = acc
    limit = params.acc_xy_max_m_s2 * OCTAGON
    worst = max(abs(x), abs(y), abs(x * _S2 + y * _S2), abs(x * _S2 - y * _S2))
    if worst > limit:
        scale = limit / worst
        x, y = x * scale, y * scale
    return [x, y, min(max(z, -params.acc_up_max_m_s2), params.acc_down_max_m_s2)]
