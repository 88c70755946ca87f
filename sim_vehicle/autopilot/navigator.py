"""What each flight mode asks of the controller: one task per navigation state.

A task turns the vehicle's state into a :class:`~sim_vehicle.core.Target` (fleet-frame NED),
like PX4's navigator + flight tasks do. All heights are above the vehicle's home ground
(``ground_down_m``, the down coordinate of the spawn point), all times simulated seconds.

- Hold / Position (virtual centred sticks): hold the point where the mode began, current yaw.
- Altitude / Stabilized (virtual centred sticks): hold the altitude, no horizontal command
  (the vehicle coasts level, as PX4 does with centred sticks and no position control).
- Takeoff: climb at MPC_TKO_SPEED to the goal above the start point; done within NAV_MC_ALT_RAD.
- Land: hold x/y, descend at MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below
  MPC_LAND_ALT2 (linear in between, as PX4); idle once landed.
- Return: climb to RTL_RETURN_ALT, fly home at MPC_XY_CRUISE, land there.
- Offboard: the newest accepted setpoint, unchanged.
On the ground (landed) the hold-type tasks ask for nothing: the motors idle.
"""

from __future__ import annotations

import enum

import numpy as np

from sim_vehicle.autopilot.parameters import ParamStore
from sim_vehicle.core import Target, VehicleSnapshot

RTL_ARRIVED_M = 1.0  # Return: horizontal distance to home at which it may land
RTL_STOPPED_M_S = 0.5  # ... once its horizontal speed is below this


class LandedPhase(enum.Enum):
    """What EXTENDED_SYS_STATE reports (besides on ground / in air)."""

    NONE = 0
    TAKEOFF = 1
    LANDING = 2


class Task:
    """Base: a task starts from a snapshot and is asked for a target at each update."""

    phase = LandedPhase.NONE
    done = False

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        raise NotImplementedError


class IdleTask(Task):
    """Disarmed or terminated: nothing to control."""

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        return None


class HoldTask(Task):
    """Hold a point (Hold, Position): the given one, or where the vehicle is at the start."""

    def __init__(self, snap: VehicleSnapshot, point_ned_m: np.ndarray | None = None) -> None:
        self.on_ground = snap.landed and point_ned_m is None
        point = np.array(snap.pos_ned_m if point_ned_m is None else point_ned_m, float)
        self._target = Target(pos_ned_m=point, vel_ned_m_s=np.zeros(3), yaw_rad=snap.yaw_rad)

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        return None if self.on_ground else self._target


class AltitudeTask(Task):
    """Hold altitude, level, no horizontal command (Altitude, Stabilized)."""

    def __init__(self, snap: VehicleSnapshot) -> None:
        self.on_ground = snap.landed
        self._target = Target(pos_ned_m=np.array([np.nan, np.nan, snap.pos_ned_m[2]]),
                              vel_ned_m_s=np.array([np.nan, np.nan, 0.0]),
                              acc_ned_m_s2=np.array([0.0, 0.0, np.nan]), yaw_rad=snap.yaw_rad)

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        return None if self.on_ground else self._target


class _Ramp:
    """A setpoint moving at constant speed from a start to a goal (position, metres)."""

    def __init__(self, start: np.ndarray, goal: np.ndarray, speed_m_s: float, t0_s: float):
        self.start = np.array(start, float)
        self.goal = np.array(goal, float)
        self.speed = speed_m_s
        self.t0 = t0_s
        delta = self.goal - self.start
        self.length = float(np.linalg.norm(delta))
        self.direction = delta / self.length if self.length > 0 else np.zeros_like(delta)

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """(position, velocity feed-forward, reached) at t_s."""
        s = self.speed * max(0.0, t_s - self.t0)
        if s >= self.length:
            return self.goal.copy(), np.zeros_like(self.goal), True
        return self.start + s * self.direction, self.speed * self.direction, False


class TakeoffTask(Task):
    """Climb (or descend) vertically to ``goal_down_m`` once armed."""

    phase = LandedPhase.TAKEOFF

    def __init__(self, snap: VehicleSnapshot, goal_down_m: float, params: ParamStore) -> None:
        self.goal_down = goal_down_m
        self.params = params
        self.xy = np.array(snap.pos_ned_m[:2], float)
        self.yaw = snap.yaw_rad
        self.ramp: _Ramp | None = None

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        if not snap.armed:
            self.ramp = None
            return None
        if self.ramp is None:  # start climbing from where the vehicle is when it is armed
            self.xy = np.array(snap.pos_ned_m[:2], float)
            self.ramp = _Ramp(np.array([snap.pos_ned_m[2]]), np.array([self.goal_down]),
                              self.params.get("MPC_TKO_SPEED"), t_s)
        z, vz, reached = self.ramp.at(t_s)
        if reached and abs(snap.pos_ned_m[2] - self.goal_down) <= self.params.get(
                "NAV_MC_ALT_RAD"):
            self.done = True
        return Target(pos_ned_m=np.array([self.xy[0], self.xy[1], z[0]]),
                      vel_ned_m_s=np.array([0.0, 0.0, vz[0]]), yaw_rad=self.yaw)

    @property
    def hold_point(self) -> np.ndarray:
        return np.array([self.xy[0], self.xy[1], self.goal_down])


def land_speed_m_s(height_m: float, params: ParamStore) -> float:
    """PX4's descent speed at a height above ground (MPC_LAND_ALT1/ALT2 blend)."""
    slow = params.get("MPC_LAND_SPEED")
    fast = params.get("MPC_Z_VEL_MAX_DN")
    alt1 = params.get("MPC_LAND_ALT1")
    alt2 = params.get("MPC_LAND_ALT2")
    if height_m <= alt2:
        return slow
    if height_m >= alt1 or alt1 <= alt2:
        return max(slow, fast)
    return slow + (max(slow, fast) - slow) * (height_m - alt2) / (alt1 - alt2)


class LandTask(Task):
    """Descend at the current (or given) x/y until landed, then idle."""

    phase = LandedPhase.LANDING

    def __init__(self, snap: VehicleSnapshot, ground_down_m: float, params: ParamStore,
                 xy: np.ndarray | None = None) -> None:
        self.xy = np.array(snap.pos_ned_m[:2] if xy is None else xy, float)
        self.ground_down = ground_down_m
        self.params = params
        self.yaw = snap.yaw_rad

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        if snap.landed:
            self.done = True
            return None
        height = self.ground_down - float(snap.pos_ned_m[2])
        vz = land_speed_m_s(height, self.params)
        return Target(pos_ned_m=np.array([self.xy[0], self.xy[1], np.nan]),
                      vel_ned_m_s=np.array([0.0, 0.0, vz]), yaw_rad=self.yaw)


class RtlTask(Task):
    """Return: climb to RTL_RETURN_ALT (if lower), fly to home x/y, land."""

    def __init__(self, snap: VehicleSnapshot, home_ned_m: np.ndarray, ground_down_m: float,
                 params: ParamStore, t_s: float) -> None:
        self.home = np.array(home_ned_m, float)
        self.ground_down = ground_down_m
        self.params = params
        self.yaw = snap.yaw_rad
        self.on_ground = snap.landed
        cruise_down = min(float(snap.pos_ned_m[2]),
                          self.home[2] - params.get("RTL_RETURN_ALT"))
        start = np.array(snap.pos_ned_m, float)
        top = np.array([start[0], start[1], cruise_down])
        self._climb = _Ramp(start, top, params.get("MPC_TKO_SPEED"), t_s)
        self._cruise_down = cruise_down
        self._return: _Ramp | None = None
        self._land: LandTask | None = None

    @property
    def phase(self) -> LandedPhase:  # type: ignore[override]
        return LandedPhase.LANDING if self._land is not None else LandedPhase.NONE

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        if self.on_ground:
            return None
        if self._land is not None:
            return self._land.target(t_s, snap)
        if self._return is None:
            pos, vel, reached = self._climb.at(t_s)
            if reached:
                goal = np.array([self.home[0], self.home[1], self._cruise_down])
                self._return = _Ramp(pos, goal, self.params.get("MPC_XY_CRUISE"), t_s)
            return Target(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=self.yaw)
        pos, vel, reached = self._return.at(t_s)
        # Land once home is reached and the vehicle has stopped there (PX4 lands after the
        # return point is reached): a vehicle still coasting past home would descend away
        # from it (measured: 4.5 m past home at MPC_XY_CRUISE 5 m/s, descending 1 m there).
        if (reached and np.linalg.norm(snap.pos_ned_m[:2] - self.home[:2]) < RTL_ARRIVED_M
                and np.linalg.norm(snap.vel_ned_m_s[:2]) < RTL_STOPPED_M_S):
            self._land = LandTask(snap, self.ground_down, self.params, xy=self.home[:2])
        return Target(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=self.yaw)


class OffboardTask(Task):
    """The newest accepted setpoint (already in the fleet frame)."""

    def __init__(self, setpoint: Target | None) -> None:
        self.setpoint = setpoint

    def target(self, t_s: float, snap: VehicleSnapshot) -> Target | None:
        return self.setpoint
