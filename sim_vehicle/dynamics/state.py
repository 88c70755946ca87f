"""Batched quadrotor state: K vehicles as rows of one array, read through named fields.

The integrator works on the whole (K, SIZE) array (fast RK4); everything else reads and writes
through the named slices of :class:`StateIndex` or the views of :class:`QuadState`.
Frames: NWU world, FLU body (see sim_vehicle/frames.py); SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class StateIndex:
    """Named column ranges of a state row."""

    POS = slice(0, 3)  # x, y, z NWU [m]
    VEL = slice(3, 6)  # vx, vy, vz NWU [m/s]
    ATT = slice(6, 9)  # roll phi, pitch theta, yaw psi of R_nwu_flu (ZYX) [rad]
    ATT_RATE = slice(9, 12)  # Euler rates d(phi, theta, psi)/dt [rad/s] (eq.9/10)
    OMEGA = slice(12, 16)  # motor speeds w_1..w_4 [rad/s]
    ENERGY = 16  # rotor energy integral of sum k_tau w_i^3 dt [J]
    SIZE = 17

    # Components inside the 3-vectors.
    X, Y, Z = 0, 1, 2
    ROLL, PITCH, YAW = 0, 1, 2


@dataclass
class QuadState:
    """Views into a (K, StateIndex.SIZE) array; writes go to the array."""

    data: np.ndarray

    @classmethod
    def zeros(cls, count: int) -> QuadState:
        return cls(np.zeros((count, StateIndex.SIZE)))

    @property
    def count(self) -> int:
        return self.data.shape[0]

    @property
    def pos(self) -> np.ndarray:
        return self.data[:, StateIndex.POS]

    @property
    def vel(self) -> np.ndarray:
        return self.data[:, StateIndex.VEL]

    @property
    def att(self) -> np.ndarray:
        return self.data[:, StateIndex.ATT]

    @property
    def att_rate(self) -> np.ndarray:
        return self.data[:, StateIndex.ATT_RATE]

    @property
    def omega(self) -> np.ndarray:
        return self.data[:, StateIndex.OMEGA]

    @property
    def energy(self) -> np.ndarray:
        return self.data[:, StateIndex.ENERGY]
