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
                  tan_tilt_max: np.ndarray, thrust_min_n: float,
                  thrust_max_n: float) -> ThrustVector:
    """Force m (a + g e_z) with vertical priority, then tilt and total-thrust limits on xy.

    ``tan_tilt_max`` is tan(tilt limit) per vehicle (K,).
    """
    fz_wanted = mass_kg * (acc_sp_m_s2[:, 2] + g_m_s2)
    fz = clamp(fz_wanted, thrust_min_n, thrust_max_n)
    force = mass_kg * acc_sp_m_s2  # xy part: m a_xy
    norm = np.hypot(force[:, 0], force[:, 1])
    room = np.maximum(thrust_max_n**2 - fz * fz, 0.0)
    xy_max = np.minimum(fz * tan_tilt_max, np.sqrt(room, out=room))
    limited = norm > xy_max
    # xy_max / norm where limited (< 1 there), else 1; a zero norm gives 1 (or 0 * 0 = 0).
    scale = np.minimum(xy_max / np.maximum(norm, 1e-300), 1.0)
    force[:, :2] *= scale[:, None]
    force[:, 2] = fz
    return ThrustVector(force, limited, fz_wanted >= thrust_max_n, fz_wanted <= thrust_min_n)


def attitude_from_thrust(force_n: np.ndarray,
                         yaw_sp_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (K,), (K,) [rad] that point body +z along the force, for the given yaw.

    With R = Rz(psi) Ry(theta) Rx(phi), Rz(-psi) b3 = (cos phi sin theta, -sin phi,
    cos phi cos theta), so phi = asin(-b3'_y), theta = atan2(b3'_x, b3'_z).
    """
    fx, fy, fz = force_n[:, 0], force_n[:, 1], force_n[:, 2]
    norm = np.sqrt(np.add.reduce(force_n * force_n, axis=1))
    cy, sy = np.cos(yaw_sp_rad), np.sin(yaw_sp_rad)
    bx = cy * fx
    bx += sy * fy
    minus_by = sy * fx
    minus_by -= cy * fy
    minus_by /= norm
    roll = np.arcsin(clamp(minus_by, -1.0, 1.0))
    pitch = np.arctan2(bx / norm, fz / norm)
    return roll, pitch


def collective_thrust(force_n: np.ndarray, att_rad: np.ndarray, thrust_min_n: float,
                      thrust_max_n: float) -> np.ndarray:
    """U1 [N] (K,): the desired force projected on the current body z axis, limited."""
    c = np.cos(att_rad.T)
    s = np.sin(att_rad.T)
    cphi, ctheta, cpsi = c
    sphi, stheta, spsi = s
    cphi_stheta = cphi * stheta
    b3x = cphi_stheta * cpsi
    b3x += sphi * spsi
    b3y = cphi_stheta * spsi
    b3y -= sphi * cpsi
    u1 = force_n[:, 0] * b3x
    u1 += force_n[:, 1] * b3y
    u1 += force_n[:, 2] * (cphi * ctheta)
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

    Inverts the angular rows of eq.10, cancelling the gyroscopic coupling terms:
    U2 = (Ix phi'' - theta' psi' (Iy - Iz)) / l, U3 = (Iy theta'' - phi' psi' (Iz - Ix)) / l,
    U4 = Iz psi'' - phi' theta' (Ix - Iy).
    """
    ix, iy, iz = inertia_kg_m2
    dphi, dtheta, dpsi = rate_rad_s[:, 0], rate_rad_s[:, 1], rate_rad_s[:, 2]
    coupling = np.empty_like(ang_acc_sp_rad_s2)
    coupling[:, 0] = dtheta * dpsi
    coupling[:, 1] = dphi * dpsi
    coupling[:, 2] = dphi * dtheta
    coupling *= (iy - iz, iz - ix, ix - iy)
    out = inertia_kg_m2 * ang_acc_sp_rad_s2
    out -= coupling
    out /= (arm_m, arm_m, 1.0)
    return out
