"""The only place where frames are converted.

Outside (MAVLink, the VehicleBank interface): local **NED** world (x north, y east, z down) and
**FRD** body (x forward, y right, z down); Euler angles ZYX (yaw, pitch, roll) of R_ned_frd,
as in MAVLink ATTITUDE: yaw 0 = north, positive clockwise seen from above.

Inside (``dynamics/``, ``control/``): the paper's eq.10 is z-up, so the dynamics use **NWU**
world (x north, y west, z up) and **FLU** body (x forward, y left, z up), Euler ZYX of
R_nwu_flu: yaw positive counter-clockwise seen from above.

Both pairs differ by the same rotation T = diag(1, -1, -1) (a half turn about north/forward):
v_nwu = T v_ned and R_nwu_flu = T R_ned_frd T. Because T Rx(a) T = Rx(a), T Ry(a) T = Ry(-a)
and T Rz(a) T = Rz(-a): roll_nwu = roll_ned, pitch_nwu = -pitch_ned, yaw_nwu = -yaw_ned;
body rates (p, q, r)_flu = (p, -q, -r)_frd. T is its own inverse, so each conversion is too.
All functions accept arrays of shape (..., 3) or scalars and return new arrays.
"""

from __future__ import annotations

import numpy as np

_FLIP = np.array([1.0, -1.0, -1.0])


def flip_ned_nwu(v: np.ndarray) -> np.ndarray:
    """Apply T = diag(1, -1, -1) on the last axis (..., 3); T is its own inverse."""
    return np.asarray(v, dtype=float) * _FLIP


# Every vector conversion is the same map T; the names say what is being converted.
vec_ned_to_nwu = flip_ned_nwu  # position [m], velocity [m/s], acceleration [m/s^2]
vec_nwu_to_ned = flip_ned_nwu
rates_frd_to_flu = flip_ned_nwu  # body rates (p, q, r) [rad/s]
rates_flu_to_frd = flip_ned_nwu
euler_ned_to_nwu = flip_ned_nwu  # ZYX (roll, pitch, yaw) [rad] -> (roll, -pitch, -yaw)
euler_nwu_to_ned = flip_ned_nwu


def yaw_ned_to_nwu(yaw_ned_rad: float | np.ndarray) -> float | np.ndarray:
    """Yaw [rad] (or yaw rate [rad/s]): NED (clockwise from above) -> NWU (counter-clockwise)."""
    return -yaw_ned_rad


def yaw_nwu_to_ned(yaw_nwu_rad: float | np.ndarray) -> float | np.ndarray:
    """Yaw [rad] (or yaw rate [rad/s]): NWU -> NED."""
    return -yaw_nwu_rad


def rotation_zyx(roll_rad: np.ndarray, pitch_rad: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), shape (..., 3, 3): maps body vectors to world vectors.

    The same formula holds in both frame pairs (NED/FRD and NWU/FLU); the third column is the
    thrust direction of eq.7/eq.10.
    """
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return np.moveaxis(np.array(rows, dtype=float), (0, 1), (-2, -1))


def euler_zyx_from_rotation(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_zyx`: (..., 3, 3) -> (..., 3) as (roll, pitch, yaw) [rad].

    Pitch is in [-pi/2, pi/2]; roll and yaw in (-pi, pi].
    """
    rot = np.asarray(rot, dtype=float)
    pitch = np.arcsin(np.clip(-rot[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)
