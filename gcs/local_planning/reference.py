"""Vectorised sampling of a :class:`~gcs.model.trajectory.Trajectory` at many times at once.

``Trajectory.sample`` answers one time with a Python-level Hermite evaluation (~10 µs); the MPC
needs N+1 = 21 samples of the reference and of every neighbour's published trajectory per
step, so this evaluates the same cubic Hermite position / linear velocity and acceleration
interpolation for an array of times in one numpy pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.model.trajectory import Trajectory


@dataclass(frozen=True)
class SampledStates:
    """(T, 3) NED position, velocity and acceleration at the (T,) times ``t_s``."""

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray


def hermite(u: np.ndarray, h: np.ndarray, p0: np.ndarray, p1: np.ndarray, v0: np.ndarray,
            v1: np.ndarray) -> np.ndarray:
    """Cubic Hermite position at fraction ``u`` of an interval of length ``h`` (broadcasts)."""
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * v0
            + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * h * v1)


def sample_many(traj: Trajectory, t_s: np.ndarray, extrapolate: bool = False) -> SampledStates:
    """Sample ``traj`` at the times ``t_s`` (T,), seconds.

    Before the start the first sample holds. After the end the last position holds
    (``extrapolate=False``, as ``Trajectory.sample`` does) or continues at the last velocity
    (``extrapolate=True``: constant-velocity prediction of a neighbour past its published plan).
    """
    t_req = np.asarray(t_s, float).reshape(-1)
    t = np.clip(t_req, traj.t_start_s, traj.t_end_s)
    if len(traj.t_s) == 1:
        pos = np.repeat(traj.pos_ned_m, len(t), axis=0)
        vel = np.repeat(traj.vel_ned_m_s, len(t), axis=0)
        acc = np.repeat(traj.acc_ned_m_s2, len(t), axis=0)
    else:
        k = np.clip(np.searchsorted(traj.t_s, t, side="right") - 1, 0, len(traj.t_s) - 2)
        h = (traj.t_s[k + 1] - traj.t_s[k])[:, None]
        u = (t - traj.t_s[k])[:, None] / h
        p0, p1 = traj.pos_ned_m[k], traj.pos_ned_m[k + 1]
        v0, v1 = traj.vel_ned_m_s[k], traj.vel_ned_m_s[k + 1]
        pos = hermite(u, h, p0, p1, v0, v1)
        vel = (1 - u) * v0 + u * v1
        acc = (1 - u) * traj.acc_ned_m_s2[k] + u * traj.acc_ned_m_s2[k + 1]
    if extrapolate:
        late = (t_req - traj.t_end_s)[:, None]
        pos = np.where(late > 0, traj.pos_ned_m[-1] + traj.vel_ned_m_s[-1] * late, pos)
        acc = np.where(late > 0, 0.0, acc)
    return SampledStates(t_req, pos, vel, acc)


def sample_stack(t_s: np.ndarray, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                 times_s: np.ndarray) -> np.ndarray:
    """Positions (M, T, 3) of M trajectories with L samples each — times (M, L), pos/vel
    (M, L, 3) — at the shared times (T,): Hermite inside, the last velocity after the end,
    the first sample before the start (as :func:`sample_many` with ``extrapolate=True``)."""
    m, length = t_s.shape
    times = np.asarray(times_s, float)
    t_end = t_s[:, -1:]
    t = np.clip(times[None, :], t_s[:, :1], t_end)  # (M, T)
    if length == 1:
        pos = np.repeat(pos_ned_m, len(times), axis=1)
    else:
        k = np.clip((t_s[:, None, :] <= t[:, :, None]).sum(axis=2) - 1, 0, length - 2)
        rows = np.arange(m)[:, None]
        t0, t1 = t_s[rows, k], t_s[rows, k + 1]
        h = (t1 - t0)[..., None]
        u = ((t - t0)[..., None]) / h
        p0, p1 = pos_ned_m[rows, k], pos_ned_m[rows, k + 1]
        v0, v1 = vel_ned_m_s[rows, k], vel_ned_m_s[rows, k + 1]
        pos = hermite(u, h, p0, p1, v0, v1)
    late = (times[None, :] - t_end)[..., None]
    return np.where(late > 0, pos_ned_m[:, -1:, :] + vel_ned_m_s[:, -1:, :] * late, pos)
