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
        self._rp_rows = np.ascontiguousarray(b[:, 1:3].T)  # (2, 4): patterns of U2, U3
        self._col_u4 = b[:, 3]
        self.f_min_n = k_f * omega_min_rad_s**2
        self.f_max_n = k_f * omega_max_rad_s**2
        self._inv_k_f = 1.0 / k_f

    def allocate(self, u: np.ndarray) -> Allocation:
        """U (K, 4) = (U1 [N], U2 [N], U3 [N], U4 [N m]) -> motor speed commands.

        Written for small K, where numpy's per-call overhead is the cost: ~30 calls, reductions
        through the ufuncs directly, no np.outer.
        """
        f_min, f_max = self.f_min_n, self.f_max_n
        span = f_max - f_min
        d = u[:, 1:3] @ self._rp_rows  # roll/pitch thrust pattern per motor (K, 4)
        d_lo = np.minimum.reduce(d, axis=1)
        d_hi = np.maximum.reduce(d, axis=1)
        # span / spread when the spread exceeds the span, else 1 (a zero spread gives 1 too).
        rp_scale = np.minimum(span / np.maximum(d_hi - d_lo, 1e-300), 1.0)
        d *= rp_scale[:, None]
        d_lo *= rp_scale
        d_hi *= rp_scale
        # U1 spreads evenly over the motors (col_u1 = 1/4 each).
        c_wanted = u[:, 0] * self._col_u1[0]
        c = clamp(c_wanted, f_min - d_lo, f_max - d_hi)
        base = d
        base += c[:, None]
        y = u[:, 3:4] * self._col_u4
        # Yaw headroom per motor: up to f_max where y > 0, down to f_min where y < 0, none
        # needed where y = 0 (inf); a tiny |y| overflows to inf, which is right too.
        with np.errstate(over="ignore"):
            room = np.divide(np.where(y > 0.0, f_max, f_min) - base, y,
                             out=np.full_like(y, np.inf), where=y != 0.0)
        yaw_scale = clamp(np.minimum.reduce(room, axis=1), 0.0, 1.0)
        y *= yaw_scale[:, None]
        y += base
        f = clamp(y, f_min, f_max)
        saturated = (rp_scale < 1.0) | (c != c_wanted) | (yaw_scale < 1.0)
        f *= self._inv_k_f
        return Allocation(np.sqrt(f, out=f), saturated)
