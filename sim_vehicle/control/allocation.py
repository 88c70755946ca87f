"""Control allocation: the inverse of eq.6 with motor limits (U1..U4 -> motor speed commands).

Priorities when the motors saturate (like PX4's mixer without airmode):
1. roll/pitch: if their differential thrust spans more than the motor range, it is scaled down;
2. collective thrust: shifted so the roll/pitch pattern fits between the motor limits;
3. yaw: gets whatever headroom is left (scaled down, never beyond a limit).
The result always lies in [omega_min, omega_max]; ``saturated`` flags vehicles where any
demand was cut, so integrators can stop winding up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_vehicle.control.numeric import clamp
from sim_vehicle.dynamics.propeller import mixer_matrix


@dataclass
class Allocation:
    """Motor speed commands (K, 4) [rad/s] and a per-vehicle saturation flag (K,)."""

    omega_cmd_rad_s: np.ndarray
    saturated: np.ndarray


class Allocator:
    """Inverse mixer for one airframe: f = B U, f_i in [k_f w_min^2, k_f w_max^2]."""

    def __init__(self, k_f: float, k_tau: float, omega_min_rad_s: float, omega_max_rad_s: float):
        self.k_f = k_f
        # Thrust-space mixer: U = A_f f (eq.6 with tau_i = (k_tau / k_f) f_i).
        a_f = mixer_matrix(k_f, k_tau) / k_f
        b = np.linalg.inv(a_f)  # columns: motor-thrust pattern per unit U1, U2, U3, U4
        self._col_u1 = b[:, 0]
        self._col_u2 = b[:, 1]
        self._col_u3 = b[:, 2]
        self._col_u4 = b[:, 3]
        self.f_min_n = k_f * omega_min_rad_s**2
        self.f_max_n = k_f * omega_max_rad_s**2

    def allocate(self, u: np.ndarray) -> Allocation:
        """U (K, 4) = (U1 [N], U2 [N], U3 [N], U4 [N m]) -> motor speed commands."""
        f_min, f_max = self.f_min_n, self.f_max_n
        span = f_max - f_min
        d = np.outer(u[:, 1], self._col_u2) + np.outer(u[:, 2], self._col_u3)
        d_lo, d_hi = d.min(axis=1), d.max(axis=1)
        spread = d_hi - d_lo
        rp_scale = np.where(spread > span, span / np.maximum(spread, 1e-300), 1.0)
        d *= rp_scale[:, None]
        d_lo *= rp_scale
        d_hi *= rp_scale
        # U1 spreads evenly over the motors (col_u1 = 1/4 each).
        c_wanted = u[:, 0] * self._col_u1[0]
        c = clamp(c_wanted, f_min - d_lo, f_max - d_hi)
        base = c[:, None] + d
        y = np.outer(u[:, 3], self._col_u4)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            room = np.where(y > 0.0, (f_max - base) / y,
                            np.where(y < 0.0, (f_min - base) / y, np.inf))
        yaw_scale = clamp(room.min(axis=1), 0.0, 1.0)
        f = clamp(base + y * yaw_scale[:, None], f_min, f_max)
        saturated = (rp_scale < 1.0) | (c != c_wanted) | (yaw_scale < 1.0)
        return Allocation(np.sqrt(f / self.k_f), saturated)
