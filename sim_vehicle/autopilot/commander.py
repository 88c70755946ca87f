"""PX4's Commander for one vehicle: arming, the user's mode, failsafes, auto-disarm.

Follows PX4 ``src/modules/commander`` (Commander.cpp, UserModeIntention.cpp, failsafe/):

- Boot mode Hold (AUTO_LOITER). A mode change is kept as the *user intended* mode; the mode that
  actually runs (``nav_state``) can differ while a failsafe holds. After disarming, the mode
  returns to the last requested mode that does not prevent arming (Land, Return, ... do).
- Arming runs the checks even when forced from MAVLink (PX4 does); refused in the air, in a mode
  that prevents arming, in Offboard without a fresh setpoint, with an injected sensor failure or
  a critically low battery. Disarming in the air needs the force code 21196.
- Offboard loss (no valid setpoint for COM_OF_LOSS_T): the mode COM_OBL_RC_ACT names runs; it
  clears by itself when setpoints come back (PX4's mode fallback, ClearCondition
  WhenConditionClears). The sim has no RC: Position/Altitude/Stabilized fly with virtual
  centred sticks, so the default (0, Position) holds where the vehicle is.
- GCS link loss (NAV_DLL_ACT != 0, no GCS HEARTBEAT for COM_DL_LOSS_T, armed, user mode not
  Land): as PX4's ``Failsafe::fromNavDllOrRclActParam``, Hold (1) clears by itself when the
  GCS is heard again; Return (2) and Land (3) run until the user changes the mode or the
  vehicle disarms; Terminate (5) is final; Disarm (6) disarms at once.
- Auto-disarm COM_DISARM_LAND s after landing (once it took off), COM_DISARM_PRFLT s after
  arming if it never took off. Takeoff done -> Hold at the takeoff point.
Pure logic: inputs are snapshots and simulated times; outputs the armed flag and a Target.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from sim_vehicle.autopilot import navigator as nav
from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.autopilot.parameters import ParamStore
from sim_vehicle.autopilot.px4_modes import NavState
from sim_vehicle.core import Target, VehicleSnapshot

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
WARNING = mavlink.MAV_SEVERITY_WARNING
INFO = mavlink.MAV_SEVERITY_INFO

# COM_OBL_RC_ACT value -> mode (None: disarm). PX4 Failsafe::fromOffboardLossActParam.
OFFBOARD_LOSS_MODE = {0: NavState.POSCTL, 1: NavState.ALTCTL, 2: NavState.STAB,
                      3: NavState.AUTO_RTL, 4: NavState.AUTO_LAND, 5: NavState.AUTO_LOITER,
                      6: NavState.TERMINATION, 7: None}
# NAV_DLL_ACT value -> mode (None: disarm). PX4 Failsafe::fromNavDllOrRclActParam.
LINK_LOSS_MODE = {1: NavState.AUTO_LOITER, 2: NavState.AUTO_RTL, 3: NavState.AUTO_LAND,
                  5: NavState.TERMINATION, 6: None}
# NAV_DLL_ACT values whose action stays after the GCS is heard again (PX4 ClearCondition
# OnModeChangeOrDisarm / Never); Hold (1) keeps PX4's default, WhenConditionClears.
LINK_LOSS_LATCHED = frozenset({2, 3, 5})


class Failsafe(enum.Enum):
    NONE = "none"
    OFFBOARD_LOSS = "no offboard signal"
    GCS_LINK_LOSS = "no GCS connection"


@dataclass(frozen=True)
class Control:
    """What the controller should do now."""

    armed: bool
    target: Target | None


class Commander:
    """Mode and arming state machine of one vehicle (NED fleet frame, simulated seconds)."""

    def __init__(self, params: ParamStore, home_ned_m: np.ndarray, origin_alt_amsl_m: float,
                 boot_snapshot: VehicleSnapshot) -> None:
        self.params = params
        self.home_ned_m = np.array(home_ned_m, float)  # set again at every arming
        self.ground_down_m = float(home_ned_m[2])
        self.origin_alt_amsl_m = origin_alt_amsl_m
        self.armed = False
        self.user_mode = NavState.AUTO_LOITER
        self.after_disarm = NavState.AUTO_LOITER
        self.nav_state = NavState.AUTO_LOITER
        self.failsafe = Failsafe.NONE
        self.terminated = False  # flight termination is final (PX4: until reboot)
        self._link_loss_mode: NavState | None = None  # latched until mode change / disarm
        self.texts: deque[tuple[int, str]] = deque(maxlen=32)
        self.failures: set[str] = set()
        self.battery_remaining = 1.0
        self._battery_warned = False
        self.setpoint: Target | None = None
        self.setpoint_t_s = -math.inf
        self.gcs_heartbeat_t_s = -math.inf
        self._armed_t_s = 0.0
        self._taken_off = False
        self._landed_since_s: float | None = None
        self._takeoff_goal_down_m = self.ground_down_m - params.get("MIS_TAKEOFF_ALT")
        self._last_reject_t_s = -math.inf
        self._snap = boot_snapshot
        self.task: nav.Task = nav.HoldTask(boot_snapshot)

    # --- queries ----------------------------------------------------------------------
    def setpoint_fresh(self, t_s: float) -> bool:
        """offboardCheck: the last valid setpoint is younger than COM_OF_LOSS_T."""
        return t_s - self.setpoint_t_s < self.params.get("COM_OF_LOSS_T")

    @property
    def landed_phase(self) -> nav.LandedPhase:
        return self.task.phase

    def _say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))

    def _reject_mode(self, state: NavState, t_s: float) -> int:
        if t_s - self._last_reject_t_s > 1.0:  # PX4 printRejectMode: at most once a second
            self._say(CRITICAL, f"Switching to {state.label} is currently not available")
            self._last_reject_t_s = t_s
        return TEMPORARILY_REJECTED

    # --- inputs -----------------------------------------------------------------------
    def on_setpoint(self, target: Target, t_s: float) -> None:
        """A valid SET_POSITION_TARGET_LOCAL_NED (proof of life; flown only in Offboard)."""
        self.setpoint = target
        self.setpoint_t_s = t_s
        if isinstance(self.task, nav.OffboardTask):
            self.task.setpoint = target

    def on_gcs_heartbeat(self, t_s: float) -> None:
        self.gcs_heartbeat_t_s = t_s

    def request_mode(self, state: NavState, t_s: float,
                     takeoff_goal_down_m: float | None = None) -> int:
        """DO_SET_MODE / SET_MODE / mode commands: MAV_RESULT.

        Takeoff selected as a mode (not by NAV_TAKEOFF) climbs to home + MIS_TAKEOFF_ALT."""
        if not state.simulated:
            return self._reject_mode(state, t_s)
        if state is NavState.OFFBOARD and not self.setpoint_fresh(t_s):
            return self._reject_mode(state, t_s)
        if state is NavState.AUTO_TAKEOFF:
            self._takeoff_goal_down_m = (self.home_ned_m[2] - self.params.get("MIS_TAKEOFF_ALT")
                                         if takeoff_goal_down_m is None else takeoff_goal_down_m)
        self.user_mode = state
        if not state.prevents_arming:
            self.after_disarm = state
        self._link_loss_mode = None  # PX4: ClearCondition::OnModeChangeOrDisarm
        self._select(t_s, restart=state is NavState.AUTO_TAKEOFF)
        return ACCEPTED

    def request_takeoff(self, alt_amsl_m: float, t_s: float) -> int:
        """NAV_TAKEOFF: param7 is AMSL; below home + MIS_TAKEOFF_ALT (or NaN) -> the minimum."""
        home_amsl = self.origin_alt_amsl_m - self.home_ned_m[2]
        minimum = home_amsl + self.params.get("MIS_TAKEOFF_ALT")
        alt = minimum
        if math.isfinite(alt_amsl_m) and alt_amsl_m >= minimum:
            alt = alt_amsl_m
        else:
            level = CRITICAL if math.isfinite(alt_amsl_m) and alt_amsl_m < minimum - 0.1 else INFO
            self._say(level, f"Using minimum takeoff altitude: {minimum - home_amsl:.2f} m")
        return self.request_mode(NavState.AUTO_TAKEOFF, t_s, self.origin_alt_amsl_m - alt)

    def request_arm(self, t_s: float) -> int:
        if self.armed:
            return ACCEPTED
        reason = self._arming_blocker(t_s)
        if reason:
            self._say(CRITICAL, f"Arming denied: {reason}")
            return TEMPORARILY_REJECTED
        self.armed = True
        self._armed_t_s = t_s
        self._taken_off = False
        self._landed_since_s = None
        self.home_ned_m = np.array(self._snap.pos_ned_m, float)  # PX4 sets home on arming
        self._say(INFO, "Armed by external command")
        self._select(t_s, restart=True)
        return ACCEPTED

    def _arming_blocker(self, t_s: float) -> str:
        if not self._snap.landed:
            return "vehicle not landed"
        if self.terminated:
            return "flight termination active"
        if self.user_mode.prevents_arming:
            return f"not possible in {self.user_mode.label} mode"
        if self.user_mode is NavState.OFFBOARD and not self.setpoint_fresh(t_s):
            return "no offboard signal"
        if int(self.params.get("NAV_DLL_ACT")) != 0 and self._gcs_lost(t_s):
            return "no connection to the ground control station"
        if self.failures:
            return f"Preflight Fail: {sorted(self.failures)[0]} failure"
        if self.battery_remaining <= self.params.get("BAT_CRIT_THR"):
            return f"battery critically low ({100 * self.battery_remaining:.0f}%)"
        return ""

    def request_disarm(self, forced: bool, t_s: float) -> int:
        if not self.armed:
            return ACCEPTED
        if not forced and not self._snap.landed:
            self._say(CRITICAL, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self._disarm("external command", t_s)
        return ACCEPTED

    def _disarm(self, reason: str, t_s: float) -> None:
        self.armed = False
        self._taken_off = False
        self._link_loss_mode = None
        if self.nav_state is not NavState.TERMINATION:
            self.user_mode = self.after_disarm
        self._say(INFO, f"Disarmed by {reason}")
        self._select(t_s, restart=True)

    # --- the periodic update -------------------------------------------------------------
    def update(self, t_s: float, snap: VehicleSnapshot, battery_remaining: float) -> Control:
        """Run failsafes, auto-disarm and the current task; return what to fly."""
        self._snap = snap
        self.battery_remaining = battery_remaining
        if not self._battery_warned and battery_remaining < self.params.get("BAT_LOW_THR"):
            self._battery_warned = True
            self._say(WARNING, f"Low battery: {100 * battery_remaining:.0f}% remaining")
        if self.armed:
            self._auto_disarm(t_s, snap)
        self._select(t_s)
        target = self.task.target(t_s, snap) if self.armed else None
        if self.task.done and self.nav_state is NavState.AUTO_TAKEOFF:
            hold = self.task.hold_point  # type: ignore[attr-defined]
            self.request_mode(NavState.AUTO_LOITER, t_s)
            self.task = nav.HoldTask(snap, hold)
            target = self.task.target(t_s, snap)
        return Control(self.armed, target)

    def _auto_disarm(self, t_s: float, snap: VehicleSnapshot) -> None:
        if not snap.landed:
            self._taken_off = True
            self._landed_since_s = None
            return
        if self._landed_since_s is None:
            self._landed_since_s = t_s
        land_t = self.params.get("COM_DISARM_LAND")
        preflight_t = self.params.get("COM_DISARM_PRFLT")
        if self._taken_off and land_t > 0 and t_s - self._landed_since_s >= land_t:
            self._disarm("landing", t_s)
        elif (not self._taken_off and preflight_t > 0
              and t_s - self._armed_t_s >= preflight_t):
            self._disarm("auto preflight disarming", t_s)

    def _gcs_lost(self, t_s: float) -> bool:
        return t_s - self.gcs_heartbeat_t_s > self.params.get("COM_DL_LOSS_T")

    def _wanted_state(self, t_s: float) -> tuple[NavState | None, Failsafe]:
        """(mode that should run, failsafe cause); mode None = disarm now."""
        if self.terminated:
            return NavState.TERMINATION, self.failsafe
        if not self.armed:
            return self.user_mode, Failsafe.NONE
        if self._link_loss_mode is None:
            action = int(self.params.get("NAV_DLL_ACT"))
            if (action in LINK_LOSS_MODE and self._gcs_lost(t_s)
                    and self.user_mode is not NavState.AUTO_LAND):
                mode = LINK_LOSS_MODE[action]
                if mode is None:
                    return None, Failsafe.GCS_LINK_LOSS
                if action not in LINK_LOSS_LATCHED:
                    return mode, Failsafe.GCS_LINK_LOSS  # clears when the GCS is heard again
                self._link_loss_mode = mode
        if self._link_loss_mode is not None:
            return self._link_loss_mode, Failsafe.GCS_LINK_LOSS
        if self.user_mode is NavState.OFFBOARD and not self.setpoint_fresh(t_s):
            return OFFBOARD_LOSS_MODE[int(self.params.get("COM_OBL_RC_ACT"))], \
                Failsafe.OFFBOARD_LOSS
        return self.user_mode, Failsafe.NONE

    def _select(self, t_s: float, restart: bool = False) -> None:
        """Make nav_state follow the wanted mode; start its task when it changes."""
        wanted, cause = self._wanted_state(t_s)
        if wanted is None:
            self._say(CRITICAL, f"Failsafe: {cause.value}, disarming")
            self._disarm("failsafe", t_s)
            return
        if cause is not self.failsafe:
            if cause is Failsafe.NONE:
                self._say(WARNING, f"Failsafe cleared, back in {wanted.label} mode")
            else:
                self._say(CRITICAL, f"Failsafe: {cause.value}, switching to {wanted.label}")
            self.failsafe = cause
        if wanted is self.nav_state and not restart:
            return
        self.nav_state = wanted
        self.task = self._make_task(wanted, t_s)

    def _make_task(self, state: NavState, t_s: float) -> nav.Task:
        snap = self._snap
        if state is NavState.TERMINATION:
            if not self.terminated:
                self.terminated = True
                self.armed = False
                self._say(CRITICAL, "Flight termination: motors off")
            return nav.IdleTask()
        if state in (NavState.AUTO_LOITER, NavState.POSCTL):
            return nav.HoldTask(snap)
        if state in (NavState.ALTCTL, NavState.STAB):
            return nav.AltitudeTask(snap)
        if state is NavState.AUTO_TAKEOFF:
            return nav.TakeoffTask(snap, self._takeoff_goal_down_m, self.params)
        if state is NavState.AUTO_LAND:
            return nav.LandTask(snap, self.ground_down_m, self.params)
        if state is NavState.AUTO_RTL:
            return nav.RtlTask(snap, self.home_ned_m, self.ground_down_m, self.params, t_s)
        if state is NavState.OFFBOARD:
            return nav.OffboardTask(self.setpoint)
        raise ValueError(f"no task for navigation state {state.name}")
