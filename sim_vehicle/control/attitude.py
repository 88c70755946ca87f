"""Acceleration -> thrust vector + attitude (differential flatness) -> Euler rates -> U1..U4.

NWU world, ZYX Euler angles of R_nwu_flu (the dynamics' frame), batched over K vehicles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_vehicle.control.numeric import clamp


@dataclass
class ThrustVector:
    """Desired force [N] (K, 3) in NWU and which limits cut it (for anti-windup)."""

    force_n: np.ndarray
    xy_limited: np.ndarray  # (K,) horizontal part scaled down (tilt or thrust limit)
    z_at_max: np.ndarray  # (K,) vertical part at the maximum thrust
    z_at_min: np.ndarray  # (K,) vertical part at the minimum thrust


def thrust_vector(acc_sp_m_s2: np.ndarray, mass_kg: float, g_m_s2: float,
                  tilt_max_rad: np.ndarray, thrust_min_n: float,
                  thrust_max_n: float) -> ThrustVector:
    """Force m (a + g e_z) with vertical priority, then tilt and total-thrust limits on xy."""
    fz_wanted = mass_kg * (acc_sp_m_s2[:, 2] + g_m_s2)
    fz = clamp(fz_wanted, thrust_min_n, thrust_max_n)
    fxy = mass_kg * acc_sp_m_s2[:, :2]
    norm = np.hypot(fxy[:, 0], fxy[:, 1])
    room = np.sqrt(np.maximum(thrust_max_n**2 - fz**2, 0.0))
    xy_max = np.minimum(fz * np.tan(tilt_max_rad), room)
    limited = norm > xy_max
    scale = np.where(limited, xy_max / np.maximum(norm, 1e-300), 1.0)
    force = np.empty_like(acc_sp_m_s2)
    force[:, :2] = fxy * scale[:, None]
    force[:, 2] = fz
    return ThrustVector(force, limited, fz_wanted >= thrust_max_n, fz_wanted <= thrust_min_n)


def attitude_from_thrust(force_n: np.ndarray, yaw_sp_rad: np.ndarray) -> np.ndarray:
    """Roll and pitch (K, 2) [rad] that point body +z along the force, for the given yaw.

    With R = Rz(psi) Ry(theta) Rx(phi), Rz(-psi) b3 = (cos phi sin theta, -sin phi,
    cos phi cos theta), so phi = asin(-b3'_y), theta = atan2(b3'_x, b3'_z).
    """
    b3 = force_n / np.linalg.norm(force_n, axis=1, keepdims=True)
    cy, sy = np.cos(yaw_sp_rad), np.sin(yaw_sp_rad)
    bx = cy * b3[:, 0] + sy * b3[:, 1]
    by = -sy * b3[:, 0] + cy * b3[:, 1]
    roll = np.arcsin(clamp(-by, -1.0, 1.0))
    pitch = np.arctan2(bx, b3[:, 2])
    return np.stack([roll, pitch], axis=1)


def collective_thrust(force_n: np.ndarray, att_rad: np.ndarray, thrust_min_n: float,
                      thrust_max_n: float) -> np.ndarray:
    """U1 [N] (K,): the desired force projected on the current body z axis, limited."""
    cphi, ctheta, cpsi = (np.cos(att_rad[:, i]) for i in range(3))
    sphi, stheta, spsi = (np.sin(att_rad[:, i]) for i in range(3))
    b3x = cphi * stheta * cpsi + sphi * spsi
    b3y = cphi * stheta * spsi - sphi * cpsi
    b3z = cphi * ctheta
    u1 = force_n[:, 0] * b3x + force_n[:, 1] * b3y + force_n[:, 2] * b3z
    return clamp(u1, thrust_min_n, thrust_max_n)


def wrap_pi(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def euler_rate_setpoint(att_rad: np.ndarray, att_sp_rad: np.ndarray, yaw_rate_ff_rad_s: np.ndarray,
                        kp_1_s: np.ndarray, rate_max_rad_s: np.ndarray) -> np.ndarray:
    """P on the Euler-angle error (yaw wrapped) + yaw-rate feed-forward, limited; (K, 3)."""
    err = att_sp_rad - att_rad
    err[:, 2] = wrap_pi(err[:, 2])
    rate = kp_1_s * err
    rate[:, 2] += yaw_rate_ff_rad_s
    return clamp(rate, -rate_max_rad_s, rate_max_rad_s)


def torque_inputs(rate_rad_s: np.ndarray, ang_acc_sp_rad_s2: np.ndarray,
                  inertia_kg_m2: np.ndarray, arm_m: float) -> np.ndarray:
    """U2, U3 [N] and U4 [N m] (K, 3) that give the wanted Euler accelerations under eq.10.

    Inverts the angular rows of eq.10, cancelling the gyroscopic coupling terms.
    """
    ix, iy, iz = inertia_kg_m2
    dphi, dtheta, dpsi = rate_rad_s[:, 0], rate_rad_s[:, 1], rate_rad_s[:, 2]
    out = np.empty_like(ang_acc_sp_rad_s2)
    out[:, 0] = (ix * ang_acc_sp_rad_s2[:, 0] - dtheta * dpsi * (iy - iz)) / arm_m
    out[:, 1] = (iy * ang_acc_sp_rad_s2[:, 1] - dphi * dpsi * (iz - ix)) / arm_m
    out[:, 2] = iz * ang_acc_sp_rad_s2[:, 2] - dphi * dtheta * (ix - iy)
    return out
