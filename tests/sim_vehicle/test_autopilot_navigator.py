"""Unit tests of the mode tasks (navigator.py) on constructed snapshots; budget < 1 s."""

from __future__ import annotations

import numpy as np
import pytest

from sim_vehicle.autopilot import navigator as nav
from sim_vehicle.autopilot.parameters import ParamStore, param_specs
from sim_vehicle.control.limits import ControlLimits
from sim_vehicle.core import VehicleSnapshot


def snap(pos, landed=False, armed=True, yaw=0.3) -> VehicleSnapshot:
    return VehicleSnapshot(0.0, np.array(pos, float), np.zeros(3), np.zeros(3), 0.0, 0.0, yaw,
                           np.zeros(3), np.zeros(4), 0.0, 0.0, landed, armed)


@pytest.fixture
def params() -> ParamStore:
    return ParamStore(param_specs(ControlLimits()))


def test_land_speed_blends_between_px4_altitudes(params):
    assert nav.land_speed_m_s(1.0, params) == pytest.approx(0.7)  # MPC_LAND_SPEED
    assert nav.land_speed_m_s(20.0, params) == pytest.approx(1.5)  # MPC_Z_VEL_MAX_DN
    assert nav.land_speed_m_s(7.5, params) == pytest.approx(1.1)  # halfway between 5 and 10 m


def test_land_task_holds_xy_descends_and_idles_on_the_ground(params):
    task = nav.LandTask(snap((3.0, 4.0, -8.0)), 0.0, params)
    t = task.target(0.0, snap((3.2, 4.1, -8.0)))
    np.testing.assert_allclose(t.pos_ned_m[:2], [3.0, 4.0])
    assert np.isnan(t.pos_ned_m[2])
    assert t.vel_ned_m_s[2] == pytest.approx(nav.land_speed_m_s(8.0, params))
    assert task.target(1.0, snap((3.0, 4.0, 0.0), landed=True)) is None
    assert task.done


def test_hold_on_the_ground_asks_for_nothing_in_the_air_holds_the_point():
    assert nav.HoldTask(snap((0, 0, 0), landed=True)).target(0.0, snap((0, 0, 0))) is None
    t = nav.HoldTask(snap((1.0, 2.0, -3.0), yaw=0.7)).target(5.0, snap((1.5, 2.0, -3.0)))
    np.testing.assert_allclose(t.pos_ned_m, [1.0, 2.0, -3.0])
    np.testing.assert_allclose(t.vel_ned_m_s, 0.0)
    assert t.yaw_rad == pytest.approx(0.7)


def test_altitude_task_holds_only_the_height():
    t = nav.AltitudeTask(snap((1.0, 2.0, -3.0))).target(1.0, snap((9.0, 9.0, -2.0)))
    assert np.isnan(t.pos_ned_m[:2]).all()
    assert t.pos_ned_m[2] == -3.0
    np.testing.assert_allclose(t.acc_ned_m_s2[:2], 0.0)


def test_return_climbs_flies_home_and_lands(params):
    params.set("RTL_RETURN_ALT", 10.0)
    params.set("MPC_XY_CRUISE", 5.0)
    home = np.zeros(3)
    task = nav.RtlTask(snap((30.0, 40.0, -4.0)), home, 0.0, params, 0.0)
    climb = task.target(1.0, snap((30.0, 40.0, -4.0)))
    np.testing.assert_allclose(climb.pos_ned_m, [30.0, 40.0, -4.0 - 1.5])  # MPC_TKO_SPEED
    task.target(5.0, snap((30.0, 40.0, -10.0)))  # climb done at t = 4 s
    cruise = task.target(7.0, snap((27.0, 36.0, -10.0)))
    assert np.linalg.norm(cruise.pos_ned_m[:2] - [30.0, 40.0]) == pytest.approx(10.0)
    assert np.linalg.norm(cruise.vel_ned_m_s) == pytest.approx(5.0)
    assert cruise.pos_ned_m[2] == pytest.approx(-10.0)
    assert task.phase is nav.LandedPhase.NONE
    task.target(20.0, snap((0.1, 0.1, -10.0)))  # home reached (50 m at 5 m/s)
    land = task.target(20.1, snap((0.1, 0.1, -10.0)))
    assert task.phase is nav.LandedPhase.LANDING
    np.testing.assert_allclose(land.pos_ned_m[:2], [0.0, 0.0])
    assert land.vel_ned_m_s[2] > 0


def test_return_above_the_return_altitude_keeps_its_altitude(params):
    params.set("RTL_RETURN_ALT", 10.0)
    task = nav.RtlTask(snap((5.0, 0.0, -30.0)), np.zeros(3), 0.0, params, 0.0)
    t = task.target(3.0, snap((5.0, 0.0, -30.0)))
    assert t.pos_ned_m[2] == pytest.approx(-30.0)
