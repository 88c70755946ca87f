"""Position and velocity loops with PX4 PositionControl per-axis semantics (NWU, batched).

Per axis: position given -> P (sqrt-shaped far from the target) to a velocity setpoint
(+ velocity feed-forward if given); else velocity given -> that velocity. The velocity
setpoint (limited) -> PI (+ D on the measured acceleration) to an acceleration setpoint
(+ acceleration feed-forward if given); else the acceleration is used as given; an axis with
nothing given gets zero acceleration. NaN marks "not given" everywhere.
"""

from __future__ import annotations

import numpy as np

from sim_vehicle.control.numeric import clamp, nan_to_zero


def sqrt_shaped(err: np.ndarray, kp_1_s: float, acc_m_s2: float) -> np.ndarray:
    """Speed [m/s] for a distance error [m] >= 0: k e near zero, sqrt(2 a e) far away.

    Linear below e0 = a / k^2, then sqrt(2 a (e - e0 / 2)): continuous with a continuous slope,
    and the speed it asks for can be braked from at acceleration a (no overshoot from
    saturated tilt on large steps).
    """
    e0 = acc_m_s2 / kp_1_s**2
    far = np.sqrt(2.0 * acc_m_s2 * np.maximum(err - 0.5 * e0, 0.0))
    return np.where(err <= e0, kp_1_s * err, far)


def velocity_setpoint(pos_m: np.ndarray, pos_sp_m: np.ndarray, vel_ff_m_s: np.ndarray,
                      kp_xy: float, kp_z: float, acc_xy_m_s2: np.ndarray,
                      acc_z_m_s2: float) -> np.ndarray:
    """(K, 3) velocity setpoint [m/s]; NaN on axes with neither position nor velocity.

    The horizontal error vector is shaped by its norm (direction kept), the vertical one alone.
    """
    has_pos = ~np.isnan(pos_sp_m)
    err = nan_to_zero(pos_sp_m - pos_m)
    from_pos = np.empty_like(err)
    norm_xy = np.hypot(err[:, 0], err[:, 1])
    speed_xy = sqrt_shaped(norm_xy, kp_xy, acc_xy_m_s2)
    gain_xy = np.where(norm_xy > 0.0, speed_xy / np.maximum(norm_xy, 1e-300), kp_xy)
    from_pos[:, :2] = err[:, :2] * gain_xy[:, None]
    from_pos[:, 2] = np.sign(err[:, 2]) * sqrt_shaped(np.abs(err[:, 2]), kp_z, acc_z_m_s2)
    from_pos += nan_to_zero(vel_ff_m_s)
    return np.where(has_pos, from_pos, vel_ff_m_s)


def limit_velocity(vel_sp_m_s: np.ndarray, xy_max_m_s: np.ndarray, up_max_m_s: np.ndarray,
                   dn_max_m_s: np.ndarray) -> np.ndarray:
    """Cap the horizontal norm at xy_max and the vertical (NWU z up) to [-dn_max, up_max]."""
    out = vel_sp_m_s.copy()
    xy = nan_to_zero(out[:, :2])
    norm = np.hypot(xy[:, 0], xy[:, 1])
    scale = np.where(norm > xy_max_m_s, xy_max_m_s / np.maximum(norm, 1e-300), 1.0)
    out[:, :2] *= scale[:, None]
    out[:, 2] = clamp(out[:, 2], -dn_max_m_s, up_max_m_s)  # NaN stays NaN
    return out


def acceleration_setpoint(vel_m_s: np.ndarray, vel_sp_m_s: np.ndarray, acc_ff_m_s2: np.ndarray,
                          acc_meas_m_s2: np.ndarray, integral_m_s2: np.ndarray,
                          kp_1_s: np.ndarray, kd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) acceleration setpoint [m/s^2] and the velocity error (0 on axes without one)."""
    has_vel = ~np.isnan(vel_sp_m_s)
    err = np.where(has_vel, vel_sp_m_s - vel_m_s, 0.0)
    pid = kp_1_s * err + integral_m_s2 - kd * acc_meas_m_s2 + nan_to_zero(acc_ff_m_s2)
    acc = np.where(has_vel, pid, nan_to_zero(acc_ff_m_s2))
    return acc, err
