"""Unit tests of the Commander (PX4 mode/arming/failsafe logic) on constructed snapshots.

Pure logic: the snapshots are plain VehicleSnapshot values, no physics; budget < 2 s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.autopilot.commander import Commander, Failsafe
from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.autopilot.navigator import LandedPhase
from sim_vehicle.autopilot.parameters import ParamStore, param_specs
from sim_vehicle.autopilot.px4_modes import NavState
from sim_vehicle.control.limits import ControlLimits
from sim_vehicle.core import Target, VehicleSnapshot

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
ORIGIN_ALT = 488.0


def snap(pos=(0.0, 0.0, 0.0), landed=True, armed=False, yaw=0.0, vel=(0.0, 0.0, 0.0),
         t=0.0) -> VehicleSnapshot:
    return VehicleSnapshot(t, np.array(pos, float), np.array(vel, float), np.zeros(3), 0.0, 0.0,
                           yaw, np.zeros(3), np.zeros(4), 0.0, 0.0, landed, armed)


def make() -> Commander:
    params = ParamStore(param_specs(ControlLimits()))
    return Commander(params, np.zeros(3), ORIGIN_ALT, snap())


def texts(c: Commander) -> list[str]:
    out = [t for _, t in c.texts]
    c.texts.clear()
    return out


def setpoint(x=0.0, y=0.0, z=-3.0) -> Target:
    return Target(pos_ned_m=np.array([x, y, z]))


def fly_offboard(c: Commander, t: float = 0.0) -> float:
    """Arm in Offboard with a fresh setpoint and lift off; returns the time reached."""
    c.on_setpoint(setpoint(), t)
    assert c.request_mode(NavState.OFFBOARD, t) == ACCEPTED
    assert c.request_arm(t) == ACCEPTED
    c.update(t + 0.1, snap((0, 0, -1.0), landed=False, armed=True), 1.0)
    return t + 0.1


def test_boots_disarmed_in_hold():
    c = make()
    assert not c.armed
    assert c.nav_state is NavState.AUTO_LOITER
    assert c.update(0.0, snap(), 1.0).target is None


def test_offboard_needs_a_setpoint_younger_than_com_of_loss_t():
    c = make()
    assert c.request_mode(NavState.OFFBOARD, 0.0) == REJECTED
    assert "Switching to Offboard is currently not available" in texts(c)
    c.on_setpoint(setpoint(), 1.0)
    assert c.request_mode(NavState.OFFBOARD, 1.9) == ACCEPTED
    assert c.nav_state is NavState.OFFBOARD
    c.request_mode(NavState.AUTO_LOITER, 2.0)
    assert c.request_mode(NavState.OFFBOARD, 2.1) == REJECTED  # 1.1 s old, limit 1.0 s
    c.params.set("COM_OF_LOSS_T", 5.0)
    assert c.request_mode(NavState.OFFBOARD, 2.2) == ACCEPTED


def test_modes_the_sim_cannot_fly_are_refused():
    c = make()
    for state in (NavState.MANUAL, NavState.ACRO, NavState.AUTO_MISSION):
        assert c.request_mode(state, 10.0 * (1 + state.main)) == REJECTED
        assert c.user_mode is NavState.AUTO_LOITER
    assert any("Switching to Manual" in t for t in texts(c))


def test_arming_checks():
    c = make()
    c.update(0.0, snap(landed=False), 1.0)
    assert c.request_arm(0.0) == REJECTED
    assert "Arming denied: vehicle not landed" in texts(c)
    c.update(0.1, snap(), 1.0)
    c.failures.add("GPS")
    assert c.request_arm(0.1) == REJECTED
    assert any("GPS" in t for t in texts(c))
    c.failures.clear()
    c.update(0.2, snap(), 0.05)  # below BAT_CRIT_THR (0.07)
    assert c.request_arm(0.2) == REJECTED
    assert any("battery" in t for t in texts(c))
    c.update(0.3, snap(), 0.9)
    c.request_mode(NavState.AUTO_LAND, 0.3)
    assert c.request_arm(0.3) == REJECTED  # Land prevents arming
    c.request_mode(NavState.AUTO_LOITER, 0.4)
    assert c.request_arm(0.4) == ACCEPTED
    assert c.armed
    assert c.request_arm(0.5) == ACCEPTED  # already armed: accepted, no change


def test_arming_in_offboard_needs_fresh_setpoint():
    c = make()
    c.on_setpoint(setpoint(), 0.0)
    assert c.request_mode(NavState.OFFBOARD, 0.0) == ACCEPTED
    assert c.request_arm(3.0) == REJECTED
    assert any("no offboard signal" in t for t in texts(c))


def test_disarm_in_air_needs_force():
    c = make()
    t = fly_offboard(c)
    assert c.request_disarm(False, t) == REJECTED
    assert c.armed
    assert "Disarming denied: not landed" in texts(c)
    assert c.request_disarm(True, t) == ACCEPTED
    assert not c.armed


@pytest.mark.parametrize(("action", "mode"), [
    (0, NavState.POSCTL), (1, NavState.ALTCTL), (3, NavState.AUTO_RTL), (4, NavState.AUTO_LAND),
    (5, NavState.AUTO_LOITER),
])
def test_offboard_loss_runs_com_obl_rc_act_and_clears_when_setpoints_return(action, mode):
    c = make()
    c.params.set("COM_OBL_RC_ACT", action)
    t = fly_offboard(c)
    air = snap((1.0, 2.0, -5.0), landed=False, armed=True)
    control = c.update(t + 0.5, air, 1.0)
    assert c.nav_state is NavState.OFFBOARD
    np.testing.assert_allclose(control.target.pos_ned_m, [0.0, 0.0, -3.0])
    control = c.update(t + 1.2, air, 1.0)  # last setpoint 1.2 s old
    assert c.nav_state is mode
    assert c.failsafe is Failsafe.OFFBOARD_LOSS
    assert c.user_mode is NavState.OFFBOARD  # the user's intention is kept
    assert any("no offboard signal" in s for s in texts(c))
    if mode in (NavState.POSCTL, NavState.AUTO_LOITER):
        np.testing.assert_allclose(control.target.pos_ned_m, [1.0, 2.0, -5.0])
    if mode is NavState.AUTO_LAND:
        assert control.target.vel_ned_m_s[2] > 0
        assert np.isnan(control.target.pos_ned_m[2])
    c.on_setpoint(setpoint(4.0, 4.0, -4.0), t + 2.0)
    control = c.update(t + 2.0, air, 1.0)
    assert c.nav_state is NavState.OFFBOARD
    assert c.failsafe is Failsafe.NONE
    np.testing.assert_allclose(control.target.pos_ned_m, [4.0, 4.0, -4.0])


def test_offboard_loss_disarm_and_terminate():
    c = make()
    c.params.set("COM_OBL_RC_ACT", 7)
    t = fly_offboard(c)
    c.update(t + 2.0, snap((0, 0, -3.0), landed=False, armed=True), 1.0)
    assert not c.armed
    c = make()
    c.params.set("COM_OBL_RC_ACT", 6)
    t = fly_offboard(c)
    c.update(t + 2.0, snap((0, 0, -3.0), landed=False, armed=True), 1.0)
    assert not c.armed
    assert c.nav_state is NavState.TERMINATION
    c.update(t + 5.0, snap(), 1.0)
    assert c.request_arm(t + 5.0) == REJECTED  # termination is final


def test_takeoff_altitude_rules_and_climb():
    c = make()
    assert c.request_takeoff(math.nan, 0.0) == ACCEPTED
    assert "Using minimum takeoff altitude: 2.50 m" in texts(c)
    assert c.request_takeoff(ORIGIN_ALT + 1.0, 0.0) == ACCEPTED  # below the minimum: raised
    assert any("minimum" in t for t in texts(c))
    assert c.request_takeoff(ORIGIN_ALT + 6.0, 0.0) == ACCEPTED
    assert c.nav_state is NavState.AUTO_TAKEOFF
    assert c.update(0.1, snap(), 1.0).target is None  # disarmed: nothing happens
    assert c.request_arm(1.0) == ACCEPTED
    speed = c.params.get("MPC_TKO_SPEED")
    t1 = c.update(2.0, snap(armed=True), 1.0).target
    t2 = c.update(3.0, snap((0, 0, -0.5), landed=False, armed=True), 1.0).target
    assert t2.pos_ned_m[2] - t1.pos_ned_m[2] == pytest.approx(-speed)
    assert t2.vel_ned_m_s[2] == pytest.approx(-speed)
    assert c.landed_phase is LandedPhase.TAKEOFF
    done = c.update(10.0, snap((0, 0, -5.8), landed=False, armed=True), 1.0)
    assert c.nav_state is NavState.AUTO_LOITER
    np.testing.assert_allclose(done.target.pos_ned_m, [0.0, 0.0, -6.0])


def test_auto_disarm_after_landing_and_mode_after_disarm():
    c = make()
    c.request_mode(NavState.POSCTL, 0.0)
    c.request_arm(0.0)
    c.update(1.0, snap((0, 0, -2), landed=False, armed=True), 1.0)
    c.request_mode(NavState.AUTO_LAND, 1.0)
    c.update(5.0, snap(armed=True), 1.0)
    c.update(6.5, snap(armed=True), 1.0)
    assert c.armed  # 1.5 s on the ground < COM_DISARM_LAND 2 s
    c.update(7.1, snap(armed=True), 1.0)
    assert not c.armed
    assert "Disarmed by landing" in texts(c)
    assert c.user_mode is NavState.POSCTL  # Land prevents arming: back to the mode before it


def test_auto_disarm_when_no_takeoff_follows_arming():
    c = make()
    c.request_arm(0.0)
    c.update(9.0, snap(armed=True), 1.0)
    assert c.armed
    c.update(10.1, snap(armed=True), 1.0)
    assert not c.armed


def test_gcs_link_loss_hold_clears_when_the_gcs_is_heard_again():
    # PX4 Failsafe::fromNavDllOrRclActParam: Hold keeps the default WhenConditionClears.
    c = make()
    c.params.set("NAV_DLL_ACT", 1)  # Hold
    assert c.params.get("COM_DL_LOSS_T") == 10.0
    assert c.request_arm(0.0) == REJECTED  # no GCS seen
    c.on_gcs_heartbeat(0.0)
    t_air = fly_offboard(c)
    flying = snap((0, 0, -3), landed=False, armed=True)
    for t in (t_air, 5.0, 9.9, 10.0):  # fresh setpoints, last GCS HEARTBEAT at 0: not > 10 s yet
        c.on_setpoint(setpoint(), t)
        c.update(t, flying, 1.0)
        assert (c.nav_state, c.failsafe) == (NavState.OFFBOARD, Failsafe.NONE), t
    c.on_setpoint(setpoint(), 10.1)
    c.update(10.1, flying, 1.0)  # 10.1 s > COM_DL_LOSS_T
    assert c.nav_state is NavState.AUTO_LOITER
    assert c.failsafe is Failsafe.GCS_LINK_LOSS
    c.on_gcs_heartbeat(11.5)
    c.on_setpoint(setpoint(), 11.5)
    c.update(11.5, flying, 1.0)
    assert c.nav_state is NavState.OFFBOARD  # the user's mode resumes by itself
    assert c.failsafe is Failsafe.NONE


@pytest.mark.parametrize(("action", "mode"), [(2, NavState.AUTO_RTL), (3, NavState.AUTO_LAND)])
def test_gcs_link_loss_return_or_land_is_latched_until_mode_change(action, mode):
    # PX4: Return and Land clear OnModeChangeOrDisarm, not when the GCS is heard again.
    c = make()
    c.params.set("NAV_DLL_ACT", action)
    c.on_gcs_heartbeat(0.0)
    fly_offboard(c)
    flying = snap((0, 0, -3), landed=False, armed=True)
    c.on_setpoint(setpoint(), 11.0)
    c.update(11.0, flying, 1.0)
    assert c.nav_state is mode
    assert c.failsafe is Failsafe.GCS_LINK_LOSS
    c.on_gcs_heartbeat(11.5)
    c.on_setpoint(setpoint(), 11.5)
    c.update(11.5, flying, 1.0)
    assert c.nav_state is mode  # stays until the user changes the mode
    assert c.request_mode(NavState.OFFBOARD, 11.6) == ACCEPTED
    c.update(11.7, flying, 1.0)
    assert c.nav_state is NavState.OFFBOARD
    assert c.failsafe is Failsafe.NONE


def test_offboard_loss_holds_then_link_loss_lands_then_disarms_after_com_disarm_land():
    # The ground station dies at t = 5: setpoints and heartbeats stop together.
    c = make()
    c.params.set("COM_OBL_RC_ACT", 5)  # Hold
    c.params.set("NAV_DLL_ACT", 3)  # Land
    c.on_gcs_heartbeat(0.0)
    fly_offboard(c)
    c.on_setpoint(setpoint(), 5.0)
    c.on_gcs_heartbeat(5.0)
    air = snap((0, 0, -3), landed=False, armed=True)
    c.update(5.99, air, 1.0)
    assert c.nav_state is NavState.OFFBOARD  # < COM_OF_LOSS_T 1 s
    c.update(6.01, air, 1.0)
    assert (c.nav_state, c.failsafe) == (NavState.AUTO_LOITER, Failsafe.OFFBOARD_LOSS)
    c.update(15.0, air, 1.0)
    assert c.nav_state is NavState.AUTO_LOITER  # 10 s = COM_DL_LOSS_T: not yet lost
    c.update(15.01, air, 1.0)
    assert (c.nav_state, c.failsafe) == (NavState.AUTO_LAND, Failsafe.GCS_LINK_LOSS)
    ground = snap((0, 0, 0), landed=True, armed=True)
    c.update(20.0, ground, 1.0)  # touchdown
    c.update(21.99, ground, 1.0)
    assert c.armed  # < COM_DISARM_LAND 2 s on the ground
    c.update(22.0, ground, 1.0)
    assert not c.armed
    assert "Disarmed by landing" in texts(c)


def test_gcs_link_loss_with_nav_dll_act_0_does_nothing():
    c = make()
    assert c.params.get("NAV_DLL_ACT") == 0  # PX4's default: disabled
    c.on_gcs_heartbeat(0.0)
    t_air = fly_offboard(c)
    for t in (t_air, 10.1, 30.0):
        c.on_setpoint(setpoint(), t)
        c.update(t, snap((0, 0, -3), landed=False, armed=True), 1.0)
        assert (c.nav_state, c.failsafe) == (NavState.OFFBOARD, Failsafe.NONE), t


def test_home_is_set_at_arming():
    c = make()
    c.update(0.0, snap((3.0, 4.0, 0.0)), 1.0)
    c.request_arm(0.0)
    np.testing.assert_allclose(c.home_ned_m, [3.0, 4.0, 0.0])


def test_low_battery_warns_once():
    c = make()
    c.update(0.0, snap(), 0.5)
    c.update(0.1, snap(), 0.14)  # below BAT_LOW_THR 0.15
    c.update(0.2, snap(), 0.13)
    assert [t for t in texts(c) if "Low battery" in t] == ["Low battery: 14% remaining"]


def test_takeoff_selected_as_a_mode_uses_the_current_mis_takeoff_alt():
    c = make()
    c.params.set("MIS_TAKEOFF_ALT", 7.0)
    assert c.request_mode(NavState.AUTO_TAKEOFF, 0.0) == ACCEPTED
    c.request_arm(0.0)
    done = c.update(30.0, snap((0, 0, -7.0), landed=False, armed=True), 1.0)
    assert c.nav_state is NavState.AUTO_LOITER
    assert done.target.pos_ned_m[2] == pytest.approx(-7.0)
