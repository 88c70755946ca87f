"""The MPC's prediction model: a 3D double integrator, exactly discretised (zero-order hold).

State x = [p (3), v (3)] (NED metres, m/s), input u = a (3, NED m/s²), constant over each step:

    p_{k+1} = p_k + dt·v_k + dt²/2·a_k,     v_{k+1} = v_k + dt·a_k

This *is* the exact ZOH discretisation of ṗ = v, v̇ = a (the matrix exponential of a nilpotent
system terminates after the linear term). Why not the hover linearisation of eq.10: the vehicle's
own PID cascade tracks the acceleration feed-forward we send (SET_POSITION_TARGET_LOCAL_NED with
position, velocity and acceleration), so from the ground station the closed inner loop *is* a
double integrator up to the attitude lag; the extra attitude states of eq.10 are states the
ground station neither measures at the MPC rate nor commands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

# Named slices into the 6-vector state (no magic indices elsewhere).
POS = slice(0, 3)
VEL = slice(3, 6)
NX = 6
NU = 3


@dataclass(frozen=True)
class DoubleIntegrator:
    """x_{k+1} = A x_k + B u_k for step ``dt_s`` (seconds)."""

    dt_s: float

    @property
    def a_mat(self) -> np.ndarray:
        a = np.eye(NX)
        a[POS, VEL] = self.dt_s * np.eye(3)
        return a

    @property
    def b_mat(self) -> np.ndarray:
        b = np.zeros((NX, NU))
        b[POS, :] = 0.5 * self.dt_s**2 * np.eye(3)
        b[VEL, :] = self.dt_s * np.eye(3)
        return b

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States x_0..x_N (N+1, 6) from ``x0`` (6,) under inputs ``u`` (N, 3), vectorised."""
        u = np.asarray(u, float).reshape(-1, NU)
        dt = self.dt_s
        out = np.empty((len(u) + 1, NX))
        out[0] = x0
        vel = out[:, VEL]
        np.cumsum(u, axis=0, out=vel[1:])
        vel[1:] *= dt
        vel[1:] += x0[VEL]
        # p_{k+1} = p_k + dt·v_k + dt²/2·a_k  →  cumulative sum of the increments.
        pos = out[:, POS]
        np.cumsum(dt * vel[:-1] + (0.5 * dt**2) * u, axis=0, out=pos[1:])
        pos[1:] += x0[POS]
        return out


def state(pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray) -> np.ndarray:
    """The (6,) state vector from position and velocity."""
    return np.concatenate([np.asarray(pos_ned_m, float).reshape(3),
                           np.asarray(vel_ned_m_s, float).reshape(3)])


def stage_weights(q_pos: float, q_vel: float, r_acc: float) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal Q (6×6) and R (3×3)."""
    q = np.diag([q_pos] * 3 + [q_vel] * 3)
    r = np.diag([r_acc] * 3)
    return q, r


def terminal_weight(model: DoubleIntegrator, q: np.ndarray, r: np.ndarray,
                    q_multiple: float) -> np.ndarray:
    """Terminal weight Q_N: the DARE solution when ``q_multiple`` is 0, else q_multiple·Q."""
    if q_multiple > 0:
        return q_multiple * q
    p = scipy.linalg.solve_discrete_are(model.a_mat, model.b_mat, q, r)
    return 0.5 * (p + p.T)
