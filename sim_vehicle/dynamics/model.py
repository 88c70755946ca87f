"""The paper's quadrotor model, eq.10, batched over K vehicles, plus motor lag and energy.

State (see state.py): position and velocity in NWU, ZYX Euler angles (phi, theta, psi) of
R_nwu_flu and their rates, motor speeds, rotor energy. Eq.10 as printed:

    x''     = (cos phi sin theta cos psi + sin phi sin psi) U1 / m
    y''     = (cos phi sin theta sin psi - sin phi cos psi) U1 / m
    z''     =  cos phi cos theta U1 / m - g
    phi''   = [l U2 + theta' psi' (Iy - Iz)] / Ix
    theta'' = [l U3 + phi' psi' (Iz - Ix)] / Iy
    psi''   = [U4 + phi' theta' (Ix - Iy)] / Iz

with U from eq.6 (propeller.mix) of the rotor forces of eq.1 (propeller.rotor_forces).
Additions, each documented in docs/sim_vehicle_dynamics.md:
- motor lag: w_i' = (w_cmd_i - w_i) / T_m (first order, time constant motor_time_constant_s);
- energy: E' = sum_i k_tau w_i^3 (rotor shaft power: torque times speed) [W];
- optional propeller gyroscopic term (params.gyroscopic): with the rotor angular momentum
  h = J_r sum_i s_i w_i along body +z (s_i = +1 for CCW rotors), the torque -w x h adds
  -J_r theta' Omega / Ix to phi'' and +J_r phi' Omega / Iy to theta'' (Omega = sum s_i w_i).
"""

from __future__ import annotations

import numpy as np

from sim_vehicle.dynamics.propeller import MOTOR_SPIN_CCW, mixer_matrix
from sim_vehicle.dynamics.state import StateIndex as S
from sim_vehicle.params import AirframeParams


class _Scratch:
    """Work arrays of :meth:`QuadModel.derivative_into` for K vehicles (no state kept)."""

    def __init__(self, count: int) -> None:
        self.cos = np.empty((3, count))
        self.sin = np.empty((3, count))
        self.w2 = np.empty((count, 4))
        self.w3 = np.empty((count, 4))
        self.u = np.empty((count, 4))
        self.a = np.empty(count)
        self.b = np.empty(count)
        self.tmp = np.empty(count)
        self.power = np.empty(count)


class QuadModel:
    """Right-hand side of eq.10 (+ motor lag, energy) for a batch of identical airframes."""

    def __init__(self, params: AirframeParams) -> None:
        self.params = params
        self.mass_kg = params.mass_kg
        self.g_m_s2 = params.gravity_m_s2
        self.arm_m = params.arm_length_m
        self.ixx, self.iyy, self.izz = params.inertia_kg_m2
        self.k_f = params.k_f_n_s2
        self.k_tau = params.k_tau_n_m_s2
        self.motor_tc_s = params.motor_time_constant_s
        self.rotor_j = params.rotor_inertia_kg_m2 if params.gyroscopic else 0.0
        # U = w^2 @ mixer.T  (eq.1 composed with eq.6)
        self.mixer = mixer_matrix(self.k_f, self.k_tau)
        self._mixer_t = np.ascontiguousarray(self.mixer.T)
        # Constants of derivative_into: the mixer rows scaled to U1 / m, l U2 / Ix, l U3 / Iy,
        # U4 / Iz, and the angular coupling coefficients over the inertias.
        row_scale = np.array([1.0 / self.mass_kg, self.arm_m / self.ixx, self.arm_m / self.iyy,
                              1.0 / self.izz])
        self._mixer_scaled_t = np.ascontiguousarray((self.mixer * row_scale[:, None]).T)
        self._coupling_over_inertia = np.array([(self.iyy - self.izz) / self.ixx,
                                                (self.izz - self.ixx) / self.iyy,
                                                (self.ixx - self.iyy) / self.izz])
        self._inv_motor_tc = 1.0 / self.motor_tc_s
        self._k_tau4 = np.full(4, self.k_tau)
        self._scratch_by_count: dict[int, _Scratch] = {}

    def inputs(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """U1..U4 (K, 4) from motor speeds (K, 4) via eq.1 and eq.6."""
        return np.square(omega_rad_s) @ self._mixer_t

    def derivative(self, x: np.ndarray, omega_cmd_rad_s: np.ndarray) -> np.ndarray:
        """dx/dt for states x (K, SIZE) with motor speed commands (K, 4) held constant."""
        return self.derivative_into(x, omega_cmd_rad_s, np.empty_like(x))

    def derivative_into(self, x: np.ndarray, omega_cmd_rad_s: np.ndarray,
                        out: np.ndarray) -> np.ndarray:
        """:meth:`derivative` written into ``out`` (K, SIZE), which must not alias x.

        Cost is numpy's per-call overhead at small K, so every operation writes into
        ``out`` or into scratch buffers kept per K (about 30 calls, none allocating).
        """
        w = self._scratch(x.shape[0])
        c, s = w.cos, w.sin  # (3, K): rows phi, theta, psi
        att_t = x[:, S.ATT].T
        np.cos(att_t, out=c)
        np.sin(att_t, out=s)
        omega = x[:, S.OMEGA]
        np.multiply(omega, omega, out=w.w2)
        # (U1 / m, l U2 / Ix, l U3 / Iy, U4 / Iz) at once: eq.1 and eq.6 with the scales folded in.
        u = np.dot(w.w2, self._mixer_scaled_t, out=w.u)
        u1_m = u[:, 0]
        out[:, S.POS] = x[:, S.VEL]
        # Eq.10 translational rows: the body z axis (third column of Rz Ry Rx) times U1 / m:
        #   x'' = (cphi stheta cpsi + sphi spsi) U1/m = a cpsi + b spsi
        #   y'' = (cphi stheta spsi - sphi cpsi) U1/m = a spsi - b cpsi
        #   z'' = cphi ctheta U1/m - g,     with a = cphi stheta U1/m, b = sphi U1/m.
        a, b, tmp = w.a, w.b, w.tmp
        np.multiply(c[0], s[1], out=a)
        a *= u1_m
        np.multiply(s[0], u1_m, out=b)
        acc_x, acc_y, acc_z = out[:, 3], out[:, 4], out[:, 5]
        np.multiply(a, c[2], out=acc_x)
        acc_x += np.multiply(b, s[2], out=tmp)
        np.multiply(a, s[2], out=acc_y)
        acc_y -= np.multiply(b, c[2], out=tmp)
        np.multiply(c[0], c[1], out=acc_z)
        acc_z *= u1_m
        acc_z -= self.g_m_s2
        out[:, S.ATT] = x[:, S.ATT_RATE]
        # Eq.10 angular rows, all three at once (coupling coefficients over inertia folded):
        #   phi''   = [l U2 + theta' psi' (Iy - Iz)] / Ix
        #   theta'' = [l U3 + phi' psi' (Iz - Ix)] / Iy
        #   psi''   = [U4 + phi' theta' (Ix - Iy)] / Iz
        i_rate = S.ATT_RATE.start
        dphi, dtheta, dpsi = x[:, i_rate], x[:, i_rate + 1], x[:, i_rate + 2]
        ang = out[:, S.ATT_RATE]
        np.multiply(dtheta, dpsi, out=out[:, i_rate])
        np.multiply(dphi, dpsi, out=out[:, i_rate + 1])
        np.multiply(dphi, dtheta, out=out[:, i_rate + 2])
        ang *= self._coupling_over_inertia
        ang += u[:, 1:]
        if self.rotor_j > 0.0:
            big_omega = omega @ MOTOR_SPIN_CCW
            out[:, i_rate] -= self.rotor_j * dtheta * big_omega / self.ixx
            out[:, i_rate + 1] += self.rotor_j * dphi * big_omega / self.iyy
        motor = out[:, S.OMEGA]
        np.subtract(omega_cmd_rad_s, omega, out=motor)
        motor *= self._inv_motor_tc
        np.multiply(w.w2, omega, out=w.w3)
        out[:, S.ENERGY] = np.dot(w.w3, self._k_tau4, out=w.power)
        return out

    def _scratch(self, count: int) -> _Scratch:
        """This model's scratch buffers for K = count (made once per K, reused)."""
        buf = self._scratch_by_count.get(count)
        if buf is None:
            buf = self._scratch_by_count[count] = _Scratch(count)
        return buf

    def rotor_power_w(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """Rotor shaft power sum_i k_tau w_i^3 [W], (K,)."""
        return self.k_tau * np.sum(np.asarray(omega_rad_s) ** 3, axis=-1)


def body_rates_flu(att_rad: np.ndarray, euler_rates_rad_s: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r) in FLU (..., 3) from ZYX Euler angles and their rates.

    p = phi' - sin(theta) psi'; q = cos(phi) theta' + sin(phi) cos(theta) psi';
    r = -sin(phi) theta' + cos(phi) cos(theta) psi'. (Eq.9 approximates this map by identity.)
    """
    phi, theta = att_rad[..., 0], att_rad[..., 1]
    dphi, dtheta, dpsi = (euler_rates_rad_s[..., i] for i in range(3))
    p = dphi - np.sin(theta) * dpsi
    q = np.cos(phi) * dtheta + np.sin(phi) * np.cos(theta) * dpsi
    r = -np.sin(phi) * dtheta + np.cos(phi) * np.cos(theta) * dpsi
    return np.stack([p, q, r], axis=-1)
