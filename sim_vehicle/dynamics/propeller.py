"""Propeller model (paper eq.1) and the X-configuration mixer (paper eq.6).

Motor layout (FLU body, seen from above, x forward, y left), derived from the signs of eq.6
so that the signs are physical (see docs/sim_vehicle_dynamics.md):

          front (+x)
      4 (CW)    1 (CCW)
           \\  /
            \\/
            /\\
           /  \\
      2 (CCW)   3 (CW)
          rear

  motor 1 front-right (+x, -y), spins CCW seen from above
  motor 2 rear-left   (-x, +y), spins CCW
  motor 3 rear-right  (-x, -y), spins CW
  motor 4 front-left  (+x, +y), spins CW

Every arm is at 45 deg to the x axis, so each thrust acts with lever sqrt(2)/2 * l about x and y.
- Roll torque about +x (FLU) = l * U2: left motors (2, 4) push it positive.
- Pitch torque about +y (FLU, left) = l * U3: rear motors (2, 3) push it positive (nose down).
- Yaw torque about +z (up) = U4: a rotor spinning CCW is driven CCW by its motor, so its
  reaction torque on the airframe is CW (negative): -tau_1 - tau_2 + tau_3 + tau_4.
This is the paper's numbering, not PX4's (PX4 quad X has motor 3 front-left, 4 rear-right).
"""

from __future__ import annotations

import numpy as np

SQRT2_2 = np.sqrt(2.0) / 2.0

# Spin direction seen from above: +1 = counter-clockwise (angular velocity along +z up).
MOTOR_SPIN_CCW = np.array([1.0, 1.0, -1.0, -1.0])
# Motor positions in FLU body coordinates for a unit arm length (multiply by arm_length_m).
MOTOR_POSITION_FLU_UNIT = np.array(
    [
        [SQRT2_2, -SQRT2_2, 0.0],  # 1 front-right
        [-SQRT2_2, SQRT2_2, 0.0],  # 2 rear-left
        [-SQRT2_2, -SQRT2_2, 0.0],  # 3 rear-right
        [SQRT2_2, SQRT2_2, 0.0],  # 4 front-left
    ]
)


def rotor_forces(omega_rad_s: np.ndarray, k_f: float,
                 k_tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq.1: thrust f_i = k_f w_i^2 [N] and reaction torque tau_i = k_tau w_i^2 [N m]; (..., 4)."""
    w2 = np.square(omega_rad_s)
    return k_f * w2, k_tau * w2


def mix(f_n: np.ndarray, tau_n_m: np.ndarray) -> np.ndarray:
    """Eq.6: rotor thrusts and torques (..., 4) -> U = (U1, U2, U3, U4) (..., 4).

    U1 [N] collective thrust; U2, U3 [N] roll/pitch force terms (torque = l * U); U4 [N m] yaw.
    """
    f1, f2, f3, f4 = np.moveaxis(np.asarray(f_n, dtype=float), -1, 0)
    t1, t2, t3, t4 = np.moveaxis(np.asarray(tau_n_m, dtype=float), -1, 0)
    return np.stack(
        [
            f1 + f2 + f3 + f4,
            SQRT2_2 * (-f1 + f2 - f3 + f4),
            SQRT2_2 * (-f1 + f2 + f3 - f4),
            -t1 - t2 + t3 + t4,
        ],
        axis=-1,
    )


def mixer_matrix(k_f: float, k_tau: float) -> np.ndarray:
    """The linear map A with U = A @ (w^2), built by applying eq.1 and eq.6 to unit columns."""
    eye = np.eye(4)
    f, tau = k_f * eye, k_tau * eye
    return mix(f, tau).T
