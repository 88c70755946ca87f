"""The onboard cascade, batched: position -> velocity -> attitude -> Euler rates -> motors.

    pos error --P--> vel sp (+ff, limits) --PI--> acc sp (+ff) --flatness--> thrust vector,
    roll/pitch sp (+ yaw sp) --P--> Euler-rate sp --PI--> Euler accel --eq.10 inverse--> U2..U4,
    U1 = thrust vector on body z; U1..U4 --inverse eq.6 + saturation--> motor speed commands.

Anti-windup: the velocity integrator stops on an axis whose acceleration was cut by the tilt or
thrust limits (in the direction of the cut); the rate integrator stops while the allocation
saturates; both are clamped. Everything works in NWU / Euler ZYX of R_nwu_flu.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_vehicle.control import attitude, position
from sim_vehicle.control.allocation import Allocator
from sim_vehicle.control.numeric import nan_to_zero
from sim_vehicle.dynamics.state import QuadState
from sim_vehicle.params import AirframeParams


@dataclass
class TargetArrays:
    """Per-vehicle setpoints in NWU; NaN = not given (PX4 trajectory_setpoint semantics)."""

    pos_m: np.ndarray  # (K, 3)
    vel_m_s: np.ndarray  # (K, 3)
    acc_m_s2: np.ndarray  # (K, 3)
    yaw_rad: np.ndarray  # (K,)
    yaw_rate_rad_s: np.ndarray  # (K,)

    @classmethod
    def empty(cls, count: int) -> TargetArrays:
        nan3 = np.full((count, 3), np.nan)
        return cls(nan3.copy(), nan3.copy(), nan3.copy(), np.full(count, np.nan),
                   np.full(count, np.nan))


@dataclass
class LimitArrays:
    """Per-vehicle ControlLimits as arrays (K,)."""

    xy_vel_max_m_s: np.ndarray
    z_vel_max_up_m_s: np.ndarray
    z_vel_max_dn_m_s: np.ndarray
    tilt_max_rad: np.ndarray


@dataclass
class ControlOutput:
    """Result of one control update."""

    omega_cmd_rad_s: np.ndarray  # (K, 4)
    acc_sp_m_s2: np.ndarray  # (K, 3) NWU, before the thrust/tilt limits
    wants_lift: np.ndarray  # (K,) the vertical demand exceeds hover (used for take-off)


class CascadeController:
    """Cascaded PID for K identical airframes; holds the integrators and the yaw setpoints."""

    def __init__(self, params: AirframeParams, count: int) -> None:
        g = params.gains
        self.params = params
        self.count = count
        self.mass_kg = params.mass_kg
        self.g_m_s2 = params.gravity_m_s2
        self.inertia = np.array(params.inertia_kg_m2)
        self.thrust_min_n = g.thrust_min_frac * params.thrust_max_n
        self.thrust_max_n = g.thrust_max_frac * params.thrust_max_n
        self.vel_p = np.array([g.vel_p_xy, g.vel_p_xy, g.vel_p_z])
        self.vel_i = np.array([g.vel_i_xy, g.vel_i_xy, g.vel_i_z])
        self.vel_d = np.array([g.vel_d_xy, g.vel_d_xy, g.vel_d_z])
        self.att_p = np.array([g.att_p_rp, g.att_p_rp, g.att_p_yaw])
        self.rate_max = np.array([g.rate_max_rp_rad_s, g.rate_max_rp_rad_s, g.rate_max_yaw_rad_s])
        self.rate_p = np.array([g.rate_p_rp, g.rate_p_rp, g.rate_p_yaw])
        self.rate_i = np.array([g.rate_i_rp, g.rate_i_rp, g.rate_i_yaw])
        self.allocator = Allocator(params.k_f_n_s2, params.k_tau_n_m_s2,
                                   params.omega_min_rad_s, params.omega_max_rad_s)
        self.vel_integral = np.zeros((count, 3))
        self.rate_integral = np.zeros((count, 3))
        self.yaw_sp_rad = np.zeros(count)

    def reset(self, mask: np.ndarray, yaw_rad: np.ndarray) -> None:
        """Clear the integrators of the masked vehicles and hold their current yaw."""
        self.vel_integral[mask] = 0.0
        self.rate_integral[mask] = 0.0
        self.yaw_sp_rad[mask] = yaw_rad[mask]

    def update(self, state: QuadState, acc_meas_m_s2: np.ndarray, target: TargetArrays,
               limits: LimitArrays, dt_s: float) -> ControlOutput:
        """One control step of length dt_s [s] for all vehicles."""
        gains = self.params.gains
        att, rate = state.att, state.att_rate
        # Position -> velocity setpoint -> acceleration setpoint.
        # Brake with at most a fraction of what the tilt limit allows horizontally.
        tan_tilt = np.tan(limits.tilt_max_rad)
        acc_xy = np.minimum(gains.pos_acc_xy_m_s2, (0.8 * self.g_m_s2) * tan_tilt)
        vel_sp = position.velocity_setpoint(state.pos, target.pos_m, target.vel_m_s,
                                            gains.pos_p_xy, gains.pos_p_z, acc_xy,
                                            gains.pos_acc_z_m_s2)
        vel_sp = position.limit_velocity(vel_sp, limits.xy_vel_max_m_s,
                                         limits.z_vel_max_up_m_s, limits.z_vel_max_dn_m_s)
        acc_sp, vel_err = position.acceleration_setpoint(
            state.vel, vel_sp, target.acc_m_s2, acc_meas_m_s2, self.vel_integral,
            self.vel_p, self.vel_d)
        thrust = attitude.thrust_vector(acc_sp, self.mass_kg, self.g_m_s2, tan_tilt,
                                        self.thrust_min_n, self.thrust_max_n)
        # Anti-windup of the velocity integrator: freeze axes pushing into a limit.
        step = self.vel_i * vel_err
        step *= dt_s
        push_xy = vel_err[:, :2] * acc_sp[:, :2] > 0.0
        push_xy &= thrust.xy_limited[:, None]
        step[:, :2][push_xy] = 0.0
        err_z = vel_err[:, 2]
        freeze_z = (thrust.z_at_max & (err_z > 0.0)) | (thrust.z_at_min & (err_z < 0.0))
        step[:, 2][freeze_z] = 0.0
        integral = self.vel_integral
        integral += step
        np.maximum(integral, -gains.vel_i_max_m_s2, out=integral)  # clamp in place
        np.minimum(integral, gains.vel_i_max_m_s2, out=integral)
        # Yaw setpoint: absolute yaw, else integrate the yaw rate, else hold.
        yaw_rate_ff = nan_to_zero(target.yaw_rate_rad_s)
        yaw_abs = target.yaw_rad
        self.yaw_sp_rad = np.where(yaw_abs == yaw_abs, yaw_abs,
                                   attitude.wrap_pi(self.yaw_sp_rad + yaw_rate_ff * dt_s))
        # Thrust direction + yaw -> attitude setpoint (differential flatness).
        att_sp = np.empty_like(att)
        att_sp[:, 0], att_sp[:, 1] = attitude.attitude_from_thrust(thrust.force_n,
                                                                   self.yaw_sp_rad)
        att_sp[:, 2] = self.yaw_sp_rad
        u = np.empty((self.count, 4))
        u[:, 0] = attitude.collective_thrust(thrust.force_n, att, self.thrust_min_n,
                                             self.thrust_max_n)
        rate_sp = attitude.euler_rate_setpoint(att, att_sp, yaw_rate_ff, self.att_p,
                                               self.rate_max)
        rate_err = rate_sp - rate
        ang_acc_sp = self.rate_p * rate_err
        ang_acc_sp += self.rate_integral
        u[:, 1:] = attitude.torque_inputs(rate, ang_acc_sp, self.inertia,
                                          self.params.arm_length_m)
        alloc = self.allocator.allocate(u)
        rate_step = self.rate_i * rate_err
        rate_step *= dt_s
        rate_step[alloc.saturated] = 0.0
        rate_integral = self.rate_integral
        rate_integral += rate_step
        np.maximum(rate_integral, -gains.rate_i_max_rad_s2, out=rate_integral)
        np.minimum(rate_integral, gains.rate_i_max_rad_s2, out=rate_integral)
        return ControlOutput(alloc.omega_cmd_rad_s, acc_sp, acc_sp[:, 2] > 0.0)
