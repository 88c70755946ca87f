"""Time-stamped reference trajectories (local NED) and the setpoints sampled from them.

Planners (global time parametrisation, MPC) produce a :class:`Trajectory`; the link samples
it at send time. Position is interpolated with cubic Hermite splines using the velocities,
velocity and acceleration linearly; outside [t_start, t_end] the trajectory has *expired*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Setpoint:
    """What goes on the wire: position, velocity and acceleration feed-forward, yaw (NED)."""

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: float = float("nan")  # NaN = keep current yaw

    def is_finite(self) -> bool:
        return bool(
            np.all(np.isfinite(self.pos_ned_m))
            and np.all(np.isfinite(self.vel_ned_m_s))
            and np.all(np.isfinite(self.acc_ned_m_s2))
        )


@dataclass(frozen=True)
class Trajectory:
    """Samples at strictly increasing times ``t_s`` (N,), with (N, 3) pos/vel/acc in NED."""

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, float).reshape(-1)
        n = len(t)
        if n < 1:
            raise ValueError("trajectory needs at least one sample")
        if n > 1 and not np.all(np.diff(t) > 0):
            raise ValueError("trajectory t_s must be strictly increasing")
        arrays = {}
        for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            a = np.asarray(getattr(self, name), float)
            if a.shape != (n, 3):
                raise ValueError(f"trajectory {name} must have shape ({n}, 3), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"trajectory {name} has non-finite values")
            arrays[name] = a
        object.__setattr__(self, "t_s", t)
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        if self.yaw_rad is not None:
            y = np.asarray(self.yaw_rad, float).reshape(-1)
            if y.shape != (n,):
                raise ValueError(f"trajectory yaw_rad must have shape ({n},)")
            object.__setattr__(self, "yaw_rad", y)

    @property
    def t_start_s(self) -> float:
        return float(self.t_s[0])

    @property
    def t_end_s(self) -> float:
        return float(self.t_s[-1])

    def expired(self, t_s: float) -> bool:
        return t_s > self.t_end_s

    def sample(self, t_s: float) -> Setpoint:
        """The setpoint at time ``t_s``, clamped to the trajectory's time span."""
        # Scalar clamps in plain Python: the link samples every vehicle's trajectory at 20 Hz.
        t = min(max(float(t_s), self.t_start_s), self.t_end_s)
        if len(self.t_s) == 1:
            k, u, h = 0, 0.0, 0.0
        else:
            k = min(max(int(np.searchsorted(self.t_s, t, side="right")) - 1, 0), len(self.t_s) - 2)
            h = float(self.t_s[k + 1] - self.t_s[k])
            u = (t - float(self.t_s[k])) / h
        if h == 0.0:
            pos, vel, acc = self.pos_ned_m[k], self.vel_ned_m_s[k], self.acc_ned_m_s2[k]
        else:
            p0, p1 = self.pos_ned_m[k], self.pos_ned_m[k + 1]
            v0, v1 = self.vel_ned_m_s[k], self.vel_ned_m_s[k + 1]
            h00 = 2 * u**3 - 3 * u**2 + 1
            h10 = u**3 - 2 * u**2 + u
            h01 = -2 * u**3 + 3 * u**2
            h11 = u**3 - u**2
            pos = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
            vel = (1 - u) * v0 + u * v1
            acc = (1 - u) * self.acc_ned_m_s2[k] + u * self.acc_ned_m_s2[k + 1]
        yaw = float("nan")
        if self.yaw_rad is not None:
            yaw = float(self.yaw_rad[k] if h == 0.0 else self.yaw_rad[k] + u * (
                np.angle(np.exp(1j * (self.yaw_rad[k + 1] - self.yaw_rad[k])))))
        return Setpoint(t, np.array(pos), np.array(vel), np.array(acc), yaw)

    def positions_at(self, t_s: np.ndarray) -> np.ndarray:
        """(M, 3) positions at times ``t_s`` (M,), vectorised; the same Hermite curve as
        :meth:`sample` (times clamped to the trajectory's span)."""
        t = np.clip(np.asarray(t_s, float).reshape(-1), self.t_start_s, self.t_end_s)
        if len(self.t_s) == 1:
            return np.repeat(self.pos_ned_m, len(t), axis=0)
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2)
        h = (self.t_s[k + 1] - self.t_s[k])[:, None]
        u = (t - self.t_s[k])[:, None] / h
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        p, v = self.pos_ned_m, self.vel_ned_m_s
        return h00 * p[k] + h10 * h * v[k] + h01 * p[k + 1] + h11 * h * v[k + 1]

    @classmethod
    def hold(cls, t_s: float, pos_ned_m: np.ndarray, duration_s: float = 1.0) -> Trajectory:
        """A trajectory that holds ``pos_ned_m`` from ``t_s`` for ``duration_s``."""
        p = np.asarray(pos_ned_m, float).reshape(1, 3).repeat(2, axis=0)
        z = np.zeros((2, 3))
        return cls(np.array([t_s, t_s + duration_s]), p, z, z.copy())
