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


def sqrt_shaped(err: np.ndarray, kp_1_s: float, acc_m_s2: float | np.ndarray) -> np.ndarray:
    """Speed [m/s] for a distance error [m] >= 0: k e near zero, sqrt(2 a e) far away.

    Linear below e0 = a / k^2, then sqrt(2 a (e - e0 / 2)): continuous with a continuous slope,
    and the speed it asks for can be braked from at acceleration a (no overshoot from
    saturated tilt on large steps).
    """
    e0 = acc_m_s2 / kp_1_s**2
    far = np.maximum(err - 0.5 * e0, 0.0)
    far *= 2.0 * acc_m_s2
    return np.where(err <= e0, kp_1_s * err, np.sqrt(far, out=far))


def velocity_setpoint(pos_m: np.ndarray, pos_sp_m: np.ndarray, vel_ff_m_s: np.ndarray,
                      kp_xy: float, kp_z: float, acc_xy_m_s2: np.ndarray,
                      acc_z_m_s2: float) -> np.ndarray:
    """(K, 3) velocity setpoint [m/s]; NaN on axes with neither position nor velocity.

    The horizontal error vector is shaped by its norm (direction kept), the vertical one alone.
    """
    err = pos_sp_m - pos_m  # NaN exactly where no position is given (positions are finite)
    has_pos = err == err
    err = np.where(has_pos, err, 0.0)
    ex, ey, ez = err[:, 0], err[:, 1], err[:, 2]
    norm_xy = np.hypot(ex, ey)
    speed_xy = sqrt_shaped(norm_xy, kp_xy, acc_xy_m_s2)
    gain_xy = np.where(norm_xy > 0.0, speed_xy / np.maximum(norm_xy, 1e-300), kp_xy)
    err[:, :2] *= gain_xy[:, None]
    abs_z = np.abs(ez)
    shaped_z = sqrt_shaped(abs_z, kp_z, acc_z_m_s2)
    np.copysign(shaped_z, ez, out=shaped_z)  # sign(e) * shaped, also for e = 0 (shaped 0)
    err[:, 2] = shaped_z
    ff = nan_to_zero(vel_ff_m_s)
    err += ff
    return np.where(has_pos, err, vel_ff_m_s)


def limit_velocity(vel_sp_m_s: np.ndarray, xy_max_m_s: np.ndarray, up_max_m_s: np.ndarray,
                   dn_max_m_s: np.ndarray) -> np.ndarray:
    """Cap the horizontal norm at xy_max and the vertical (NWU z up) to [-dn_max, up_max].

    Changes ``vel_sp_m_s`` in place (it is the fresh array of :func:`velocity_setpoint`)
    and returns it.
    """
    out = vel_sp_m_s
    xy = nan_to_zero(out[:, :2])
    norm = np.hypot(xy[:, 0], xy[:, 1])
    scale = np.minimum(xy_max_m_s / np.maximum(norm, 1e-300), 1.0)
    out[:, :2] *= scale[:, None]
    out[:, 2] = clamp(out[:, 2], -dn_max_m_s, up_max_m_s)  # NaN stays NaN
    return out


def acceleration_setpoint(vel_m_s: np.ndarray, vel_sp_m_s: np.ndarray, acc_ff_m_s2: np.ndarray,
                          acc_meas_m_s2: np.ndarray, integral_m_s2: np.ndarray,
                          kp_1_s: np.ndarray, kd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) acceleration setpoint [m/s^2] and the velocity error (0 on axes without one)."""
    err = vel_sp_m_s - vel_m_s  # NaN exactly where no velocity setpoint
    has_vel = err == err
    err = np.where(has_vel, err, 0.0)
    ff = nan_to_zero(acc_ff_m_s2)
    pid = kp_1_s * err
    pid += integral_m_s2
    pid -= kd * acc_meas_m_s2
    pid += ff
    return np.where(has_vel, pid, ff), err
