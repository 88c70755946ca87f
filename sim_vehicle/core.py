"""VehicleBank: K simulated quadrotors, batched physics + onboard control, NED at the boundary.

No I/O and no clocks: the caller advances simulated time with :meth:`VehicleBank.step`.
Physics (eq.1/6/10 + motor lag, RK4, ground contact) runs at ``physics_hz`` and the cascade at
``control_hz``, both on simulated time. Inside, everything is NWU/FLU; only
``sim_vehicle.frames`` converts, and only here at the boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_vehicle import frames
from sim_vehicle.control.attitude import wrap_pi
from sim_vehicle.control.cascade import CascadeController, LimitArrays, TargetArrays
from sim_vehicle.control.limits import ControlLimits, LimitsError
from sim_vehicle.dynamics.ground import apply_ground_contact
from sim_vehicle.dynamics.integrator import Rk4
from sim_vehicle.dynamics.model import QuadModel, body_rates_flu
from sim_vehicle.dynamics.state import QuadState
from sim_vehicle.dynamics.state import StateIndex as S
from sim_vehicle.params import AirframeParams

__all__ = [
    "CONTROL_HZ_DEFAULT",
    "PHYSICS_HZ_DEFAULT",
    "BankError",
    "BankSnapshot",
    "ControlLimits",
    "LimitsError",
    "Target",
    "TargetError",
    "VehicleBank",
    "VehicleSnapshot",
]

# Default physics rate [Hz of simulated time]: 4 ms steps, as PX4 SITL's Gazebo default and
# jMAVSim. Measured (tests/sim_vehicle/test_physics_rate.py): a 10 s climb/transit/descent,
# control at 250 Hz, replayed open-loop against eq.10 by DOP853 at 1e-12 from the bank's own
# motor commands, drifts at most 4.3 mm at 250 Hz (0.25 mm at 500 Hz; the replay has no
# feedback, so attitude error integrates into position); flown closed-loop, the 250 Hz and
# 500 Hz trajectories differ by at most 0.002 mm. Half the physics cost of 500 Hz, which a
# loaded machine needs. (The supervisor's head-on loopback test once failed at 250 Hz only by
# chance of timing: its filter did not model the vehicle's 0.2 s response delay, at either
# rate; see gcs/safety/delay.py.)
PHYSICS_HZ_DEFAULT = 250.0
CONTROL_HZ_DEFAULT = 250.0

# Below this speed a disarmed motor is taken as stopped [rad/s] (thrust < 1e-5 N).
_STOPPED_RAD_S = 1.0


class TargetError(ValueError):
    """A Target with a wrong shape, an infinite value, or nothing given."""


class BankError(ValueError):
    """Bad VehicleBank construction or call argument (names the argument and value)."""


def _nan3() -> np.ndarray:
    return np.full(3, np.nan)


@dataclass
class Target:
    """Setpoint like PX4's trajectory_setpoint, local NED. NaN on an axis = not given.

    Per axis: position given -> P to velocity (+ vel as feed-forward); else velocity given ->
    velocity control (+ acc feed-forward); else acceleration given -> acceleration control.
    No yaw and no yaw rate -> hold the yaw the vehicle had when such a target was first set.
    """

    pos_ned_m: np.ndarray = field(default_factory=_nan3)
    vel_ned_m_s: np.ndarray = field(default_factory=_nan3)
    acc_ned_m_s2: np.ndarray = field(default_factory=_nan3)
    yaw_rad: float = math.nan  # NED yaw (0 = north, + = clockwise seen from above)
    yaw_rate_rad_s: float = math.nan

    def checked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three vectors as float (3,) arrays; raise TargetError on bad input."""
        out = []
        for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,):
                raise TargetError(f"Target.{name} has shape {v.shape}: must be (3,)")
            if np.isinf(v).any():
                raise TargetError(f"Target.{name} = {v.tolist()}: infinite value")
            out.append(v)
        for name in ("yaw_rad", "yaw_rate_rad_s"):
            if math.isinf(float(getattr(self, name))):
                raise TargetError(f"Target.{name} = {getattr(self, name)!r}: infinite value")
        if all(np.isnan(v).all() for v in out) and math.isnan(self.yaw_rad) and math.isnan(
                self.yaw_rate_rad_s):
            raise TargetError("Target: every field is NaN (nothing to control)")
        return out[0], out[1], out[2]


@dataclass(frozen=True)
class VehicleSnapshot:
    """One vehicle at bank time t_s, NED/FRD, SI units."""

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    roll_rad: float  # NED/FRD Euler ZYX, as MAVLink ATTITUDE
    pitch_rad: float
    yaw_rad: float
    rates_frd_rad_s: np.ndarray  # body p, q, r
    motor_omega_rad_s: np.ndarray  # (4,), paper numbering (see dynamics/propeller.py)
    rotor_power_w: float  # sum_i k_tau w_i^3
    energy_j: float  # integral of rotor_power_w since start
    landed: bool
    armed: bool


def _limit_arrays(limits: ControlLimits, count: int) -> LimitArrays:
    return LimitArrays(np.full(count, float(limits.xy_vel_max_m_s)),
                       np.full(count, float(limits.z_vel_max_up_m_s)),
                       np.full(count, float(limits.z_vel_max_dn_m_s)),
                       np.full(count, float(limits.tilt_max_rad)))


class VehicleBank:
    """K quadrotors, batched numpy physics (eq.1/6/10, RK4) + onboard PID cascade."""

    def __init__(self, params: AirframeParams, home_ned_m: np.ndarray,
                 physics_hz: float = PHYSICS_HZ_DEFAULT,
                 control_hz: float = CONTROL_HZ_DEFAULT) -> None:
        home = np.asarray(home_ned_m, dtype=float)
        if home.ndim == 1:
            home = home.reshape(1, -1)
        if home.ndim != 2 or home.shape[1] != 3 or home.shape[0] < 1:
            raise BankError(f"home_ned_m has shape {home.shape}: must be (K, 3) with K >= 1")
        if not np.isfinite(home).all():
            raise BankError(f"home_ned_m = {home.tolist()}: must be finite")
        if not (math.isfinite(physics_hz) and physics_hz > 0):
            raise BankError(f"physics_hz = {physics_hz!r}: must be > 0")
        if not (math.isfinite(control_hz) and 0 < control_hz <= physics_hz):
            raise BankError(f"control_hz = {control_hz!r}: must be in (0, physics_hz]")
        self.params = params
        self.count = home.shape[0]
        self.physics_hz = float(physics_hz)
        self.control_hz = float(control_hz)
        self.model = QuadModel(params)
        self.controller = CascadeController(params, self.count)
        self.state = QuadState.zeros(self.count)
        self._rk4 = Rk4(self.state.data.shape)
        self.state.pos[:] = frames.vec_ned_to_nwu(home)
        self.ground_z_m = self.state.pos[:, S.Z].copy()
        self.omega_cmd_rad_s = np.zeros((self.count, 4))
        self.acc_m_s2 = np.zeros((self.count, 3))  # NWU, mean over the last physics step
        self.armed = np.zeros(self.count, dtype=bool)
        self.has_target = np.zeros(self.count, dtype=bool)
        self.target = TargetArrays.empty(self.count)
        self.target.pos_m[:] = self.state.pos
        self._free_yaw = np.ones(self.count, dtype=bool)  # current target has no yaw/yaw rate
        self.limits = _limit_arrays(params.limits, self.count)
        self.resting = np.ones(self.count, dtype=bool)
        self._n_physics = 0
        self._n_control = 0
        self._t_requested_s = 0.0

    # --- time ---------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated time reached by the physics [s] (a whole number of physics steps)."""
        return self._n_physics / self.physics_hz

    def step(self, dt_s: float) -> None:
        """Advance simulated time by dt_s [s]; a remainder below one physics step carries over."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise BankError(f"dt_s = {dt_s!r}: must be finite and >= 0")
        self._t_requested_s += dt_s
        n_target = math.floor(self._t_requested_s * self.physics_hz + 1e-9)
        dt_phys = 1.0 / self.physics_hz
        # Every vehicle disarmed and at rest: a control and a physics step leave the state as
        # it is (see at_rest), so only the step counters advance.
        compute = n_target > self._n_physics and not self.at_rest()
        for n in range(self._n_physics, n_target):
            if self._n_control / self.control_hz <= n * dt_phys + 1e-12:
                if compute:
                    self.control_step()
                self._n_control = math.floor(n * dt_phys * self.control_hz + 1e-9) + 1
            if compute:
                self.physics_step(dt_phys)
            self._n_physics = n + 1

    def at_rest(self) -> bool:
        """Every vehicle disarmed, resting level and still on its ground, motors stopped and
        commanded to zero, controller integrators cleared and yaw setpoint at its yaw: the
        fixed point of :meth:`control_step` + :meth:`physics_step` (gravity pulls the vehicle
        below the ground, the contact puts it back exactly: z = ground, speeds and rates 0,
        x, y and yaw from before; with the motors stopped no energy is added). Checked once
        per :meth:`step` call, so a ground full of idle vehicles costs nothing to simulate."""
        if self.armed.any() or not self.resting.all():
            return False
        x = self.state.data
        ctl = self.controller
        return bool(not self.omega_cmd_rad_s.any() and not x[:, S.VEL.start:S.ATT.start + 2].any()
                    and not x[:, S.ATT_RATE.start:S.OMEGA.stop].any()
                    and (x[:, S.POS.start + S.Z] == self.ground_z_m).all()
                    and not self.acc_m_s2.any() and not ctl.vel_integral.any()
                    and not ctl.rate_integral.any()
                    and (ctl.yaw_sp_rad == x[:, S.ATT.start + S.YAW]).all())

    def physics_step(self, dt_s: float) -> None:
        """One RK4 step of dt_s [s] for all vehicles, then ground contact (no scheduling and no
        change of t_s: use :meth:`step`; public for benchmarks and tests)."""
        x = self.state.data
        cmd = self.omega_cmd_rad_s
        derivative_into = self.model.derivative_into
        x_new = self._rk4.step(lambda s, out: derivative_into(s, cmd, out), x, dt_s)
        self.resting = apply_ground_contact(x_new, x, self.ground_z_m, self.model)
        acc = np.subtract(x_new[:, S.VEL], x[:, S.VEL], out=self.acc_m_s2)
        acc /= dt_s
        self.state.data = x_new

    def control_step(self) -> None:
        """One control update for all vehicles (as :meth:`step` runs it at control_hz)."""
        state = self.state
        out = self.controller.update(state, self.acc_m_s2, self.target, self.limits,
                                     1.0 / self.control_hz)
        idle = self.armed & self.resting & ~(self.has_target & out.wants_lift)
        off = ~self.armed
        cmd = out.omega_cmd_rad_s
        self.omega_cmd_rad_s = cmd
        held = idle | off
        if not held.any():  # every vehicle flying: nothing to override (the common case)
            return
        cmd[idle] = self.params.omega_min_rad_s
        cmd[off] = 0.0
        self.controller.reset(held, state.att[:, S.YAW])
        stopped = off & (np.maximum.reduce(state.omega, axis=1) < _STOPPED_RAD_S)
        if stopped.any():
            state.omega[stopped] = 0.0

    # --- commands -----------------------------------------------------------------------
    def _index(self, i: int) -> int:
        if not (isinstance(i, int | np.integer) and 0 <= i < self.count):
            raise BankError(f"vehicle index {i!r}: must be in [0, {self.count})")
        return int(i)

    def set_armed(self, i: int, armed: bool) -> None:
        """Arm (idle spin on the ground) or disarm (motors to zero) vehicle i."""
        i = self._index(i)
        if bool(armed) and not self.armed[i]:
            mask = np.zeros(self.count, dtype=bool)
            mask[i] = True
            self.controller.reset(mask, self.state.att[:, S.YAW])
            if not self.has_target[i]:
                self.target.pos_m[i] = self.state.pos[i]
        self.armed[i] = bool(armed)
        if not armed:
            self.omega_cmd_rad_s[i] = 0.0

    def set_target(self, i: int, target: Target | None) -> None:
        """Set vehicle i's setpoint (NED); None = no target (idle if landed, else hold here)."""
        i = self._index(i)
        yaw_now = self.state.att[i, S.YAW]
        tgt = self.target
        if target is None:
            self.has_target[i] = False
            tgt.pos_m[i] = self.state.pos[i]
            tgt.vel_m_s[i] = tgt.acc_m_s2[i] = np.nan
            tgt.yaw_rad[i] = tgt.yaw_rate_rad_s[i] = np.nan
            self.controller.yaw_sp_rad[i] = yaw_now
            self._free_yaw[i] = True
            return
        pos, vel, acc = target.checked()
        tgt.pos_m[i] = frames.vec_ned_to_nwu(pos)
        tgt.vel_m_s[i] = frames.vec_ned_to_nwu(vel)
        tgt.acc_m_s2[i] = frames.vec_ned_to_nwu(acc)
        tgt.yaw_rad[i] = frames.yaw_ned_to_nwu(float(target.yaw_rad))
        tgt.yaw_rate_rad_s[i] = frames.yaw_ned_to_nwu(float(target.yaw_rate_rad_s))
        free_yaw = math.isnan(target.yaw_rad) and math.isnan(target.yaw_rate_rad_s)
        if free_yaw and not (self._free_yaw[i] and self.has_target[i]):
            self.controller.yaw_sp_rad[i] = yaw_now
        self._free_yaw[i] = free_yaw
        self.has_target[i] = True

    def set_limits(self, i: int, limits: ControlLimits) -> None:
        """Change vehicle i's velocity and tilt limits (takes effect at the next control step)."""
        i = self._index(i)
        limits.validated()
        self.limits.xy_vel_max_m_s[i] = limits.xy_vel_max_m_s
        self.limits.z_vel_max_up_m_s[i] = limits.z_vel_max_up_m_s
        self.limits.z_vel_max_dn_m_s[i] = limits.z_vel_max_dn_m_s
        self.limits.tilt_max_rad[i] = limits.tilt_max_rad

    # --- queries ------------------------------------------------------------------------
    def landed(self) -> np.ndarray:
        """(K,) bool: resting on the ground (thrust below weight, held still by the gear)."""
        return self.resting.copy()

    def snapshot(self, i: int) -> VehicleSnapshot:
        """Vehicle i's state in NED/FRD at t_s (for all K at once use :meth:`snapshots`)."""
        i = self._index(i)
        return self._snapshot_rows(slice(i, i + 1)).vehicle(0)

    def snapshots(self) -> BankSnapshot:
        """Every vehicle's state in NED/FRD at t_s, as (K, ...) arrays computed in one pass;
        ``snapshots().vehicle(i)`` equals ``snapshot(i)``. Take it once per tick: each call
        costs about as much as one :meth:`snapshot` (numpy overhead, not K)."""
        return self._snapshot_rows(slice(None))

    def _snapshot_rows(self, rows: slice) -> BankSnapshot:
        st = self.state
        att_ned = frames.euler_nwu_to_ned(st.att[rows])
        att_ned[:, S.YAW] = wrap_pi(att_ned[:, S.YAW])
        omega = st.omega[rows].copy()
        return BankSnapshot(
            t_s=self.t_s,
            pos_ned_m=frames.vec_nwu_to_ned(st.pos[rows]),
            vel_ned_m_s=frames.vec_nwu_to_ned(st.vel[rows]),
            acc_ned_m_s2=frames.vec_nwu_to_ned(self.acc_m_s2[rows]),
            euler_ned_rad=att_ned,
            rates_frd_rad_s=frames.rates_flu_to_frd(
                body_rates_flu(st.att[rows], st.att_rate[rows])),
            motor_omega_rad_s=omega,
            rotor_power_w=self.model.rotor_power_w(omega),
            energy_j=st.energy[rows].copy(),
            landed=self.resting[rows].copy(),
            armed=self.armed[rows].copy(),
        )


@dataclass(frozen=True)
class BankSnapshot:
    """Every vehicle of a bank at t_s, NED/FRD, SI units: row k is vehicle k.

    The arrays are fresh (no view of the bank's state), so rows handed out by
    :meth:`vehicle` stay valid after the bank steps on.
    """

    t_s: float
    pos_ned_m: np.ndarray  # (K, 3)
    vel_ned_m_s: np.ndarray  # (K, 3)
    acc_ned_m_s2: np.ndarray  # (K, 3)
    euler_ned_rad: np.ndarray  # (K, 3) roll, pitch, yaw (NED/FRD ZYX, yaw in [-pi, pi))
    rates_frd_rad_s: np.ndarray  # (K, 3)
    motor_omega_rad_s: np.ndarray  # (K, 4)
    rotor_power_w: np.ndarray  # (K,)
    energy_j: np.ndarray  # (K,)
    landed: np.ndarray  # (K,) bool
    armed: np.ndarray  # (K,) bool

    @property
    def count(self) -> int:
        return len(self.energy_j)

    def vehicle(self, k: int) -> VehicleSnapshot:
        """Row k as a :class:`VehicleSnapshot` (its arrays are views of this snapshot's rows)."""
        roll, pitch, yaw = self.euler_ned_rad[k].tolist()
        return VehicleSnapshot(
            t_s=self.t_s,
            pos_ned_m=self.pos_ned_m[k],
            vel_ned_m_s=self.vel_ned_m_s[k],
            acc_ned_m_s2=self.acc_ned_m_s2[k],
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            rates_frd_rad_s=self.rates_frd_rad_s[k],
            motor_omega_rad_s=self.motor_omega_rad_s[k],
            rotor_power_w=float(self.rotor_power_w[k]),
            energy_j=float(self.energy_j[k]),
            landed=bool(self.landed[k]),
            armed=bool(self.armed[k]),
        )
