"""Between setpoints and accelerations: what the autopilot will do with a commanded setpoint
(the filter's nominal acceleration), and the setpoint that makes it fly a filtered one.

PX4's multicopter position controller (PositionControl, and sim_vehicle's copy of it) tracks a
SET_POSITION_TARGET_LOCAL_NED with position, velocity and acceleration as

    v_sp' = v_sp + K_p (p_sp − p),      a = a_ff + K_v (v_sp' − v)   (+ I and D terms),

and holds each setpoint until the next one arrives (one stream period τ later).

**Nominal acceleration** (:func:`nominal_acceleration`): that law without its integrator
(the I term is slow and bounded; the D term acts on measured acceleration), evaluated at the
vehicle's measured state, clipped to the autopilot's own acceleration limit (not the filter's
box: the state is carried forward under it, and a vehicle left alone does fly it).

**Setpoint of a filtered acceleration u** (:func:`setpoint_from_acceleration`): the state the
vehicle will have ``lead_s`` after now if it flies u, p + v·L + ½u·L², v + u·L, with a_ff = u.
Held for τ, the position and velocity errors of the law above then pass through zero at t + L;
with L = τ/2 (the default the supervisor uses) they are zero *on average* over the hold
interval to first order, so the feedback terms add nothing on average and the vehicle's mean
acceleration is u. L = τ (the end of the hold) would leave a mean velocity error of u·τ/2
plus K_p·v·τ/2 of position error: with PX4-like gains (K_v = 5 /s, K_p = 2.6 /s), v = 3 m/s and
τ = 50 ms that is ≈ 1 m/s² along v — exactly against the braking the filter asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from gcs.errors import UserError
from gcs.model.trajectory import Setpoint


class TrackingParamError(UserError):
    """A tracking-model gain out of range (names the field and value)."""


@dataclass(frozen=True)
class TrackingModel:
    """The autopilot's position and velocity P gains (1/s). Defaults: the simulated airframe
    (sim_vehicle/airframe_450.toml); for a real PX4 use its MPC_XY_P, MPC_Z_P,
    MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC."""

    pos_p_xy_1_s: float = 2.6
    pos_p_z_1_s: float = 3.0
    vel_p_xy_1_s: float = 5.0
    vel_p_z_1_s: float = 8.0
    a_max_m_s2: float = 8.0  # what the autopilot may command itself per axis (g·tan 45° · 0.8)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise TrackingParamError(f"tracking {f.name} = {value!r}: must be finite, ≥ 0")

    def gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_p, K_v) as (3,) arrays in NED axis order."""
        return (np.array([self.pos_p_xy_1_s, self.pos_p_xy_1_s, self.pos_p_z_1_s]),
                np.array([self.vel_p_xy_1_s, self.vel_p_xy_1_s, self.vel_p_z_1_s]))


def nominal_acceleration(setpoint: Setpoint, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                         model: TrackingModel) -> np.ndarray:
    """(3,) the acceleration the autopilot commands itself for ``setpoint`` at this state,
    clipped to the autopilot's own limit (``model.a_max_m_s2``), not the filter's box."""
    kp, kv = model.gains()
    vel_sp = setpoint.vel_ned_m_s + kp * (setpoint.pos_ned_m - pos_ned_m)
    acc = setpoint.acc_ned_m_s2 + kv * (vel_sp - vel_ned_m_s)
    return np.clip(acc, -model.a_max_m_s2, model.a_max_m_s2)


def setpoint_from_acceleration(t_s: float, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                               u_ned_m_s2: np.ndarray, lead_s: float,
                               yaw_rad: float = math.nan) -> Setpoint:
    """The setpoint that flies ``u`` from the state (p, v) at ``t_s``: the state ``lead_s``
    ahead under u, with u as the acceleration feed-forward."""
    p = np.asarray(pos_ned_m, float)
    v = np.asarray(vel_ned_m_s, float)
    u = np.asarray(u_ned_m_s2, float)
    return Setpoint(t_s, p + v * lead_s + 0.5 * u * lead_s * lead_s, v + u * lead_s, u.copy(),
                    yaw_rad)
