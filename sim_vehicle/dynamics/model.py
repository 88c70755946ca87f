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
        # Constants of the vectorised angular rows (see derivative).
        self._pair_a = np.array([1, 0, 0])  # theta', phi', phi'
        self._pair_b = np.array([2, 2, 1])  # psi',   psi',  theta'
        self._coupling_coef = np.array([self.iyy - self.izz, self.izz - self.ixx,
                                        self.ixx - self.iyy])
        self._torque_lever = np.array([self.arm_m, self.arm_m, 1.0])
        self._inv_inertia = 1.0 / np.array([self.ixx, self.iyy, self.izz])
        self._inv_motor_tc = 1.0 / self.motor_tc_s
        self._k_tau4 = np.full(4, self.k_tau)

    def inputs(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """U1..U4 (K, 4) from motor speeds (K, 4) via eq.1 and eq.6."""
        return np.square(omega_rad_s) @ self._mixer_t

    def derivative(self, x: np.ndarray, omega_cmd_rad_s: np.ndarray) -> np.ndarray:
        """dx/dt for states x (K, SIZE) with motor speed commands (K, 4) held constant."""
        dx = np.empty_like(x)
        att = x[:, S.ATT]
        rate = x[:, S.ATT_RATE]
        omega = x[:, S.OMEGA]
        c = np.cos(att)
        s = np.sin(att)
        cphi, ctheta, cpsi = c[:, 0], c[:, 1], c[:, 2]
        sphi, spsi = s[:, 0], s[:, 2]
        u = self.inputs(omega)
        u1_m = u[:, 0] / self.mass_kg
        cphi_stheta = cphi * s[:, 1]

        dx[:, S.POS] = x[:, S.VEL]
        acc = dx[:, S.VEL]
        # Eq.10 translational rows: the body z axis (third column of Rz Ry Rx) times U1 / m.
        acc[:, 0] = (cphi_stheta * cpsi + sphi * spsi) * u1_m
        acc[:, 1] = (cphi_stheta * spsi - sphi * cpsi) * u1_m
        acc[:, 2] = cphi * ctheta * u1_m - self.g_m_s2
        dx[:, S.ATT] = rate
        # Eq.10 angular rows, all three at once:
        #   phi''   = [l U2 + theta' psi' (Iy - Iz)] / Ix
        #   theta'' = [l U3 + phi' psi' (Iz - Ix)] / Iy
        #   psi''   = [U4 + phi' theta' (Ix - Iy)] / Iz
        coupling = rate[:, self._pair_a] * rate[:, self._pair_b] * self._coupling_coef
        ang = (u[:, 1:] * self._torque_lever + coupling) * self._inv_inertia
        if self.rotor_j > 0.0:
            big_omega = omega @ MOTOR_SPIN_CCW
            ang[:, 0] -= self.rotor_j * rate[:, 1] * big_omega / self.ixx
            ang[:, 1] += self.rotor_j * rate[:, 0] * big_omega / self.iyy
        dx[:, S.ATT_RATE] = ang
        dx[:, S.OMEGA] = (omega_cmd_rad_s - omega) * self._inv_motor_tc
        dx[:, S.ENERGY] = (omega * omega * omega) @ self._k_tau4
        return dx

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
