"""VehicleBank interface: errors, time keeping, NED/FRD at the boundary, batching, energy.

Budget: ~6 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicle.core import (
    BankError,
    ControlLimits,
    LimitsError,
    Target,
    TargetError,
    VehicleBank,
)
from sim_vehicle.params import load_airframe

PARAMS = load_airframe()
NAN = math.nan


def _bank(count: int = 1, **kw) -> VehicleBank:
    return VehicleBank(PARAMS, np.zeros((count, 3)), **kw)


@pytest.mark.parametrize(
    ("home", "kw", "match"),
    [
        (np.zeros((2, 2)), {}, "home_ned_m has shape"),
        (np.array([[0.0, NAN, 0.0]]), {}, "home_ned_m"),
        (np.zeros((1, 3)), {"physics_hz": 0.0}, "physics_hz = 0.0"),
        (np.zeros((1, 3)), {"control_hz": 1000.0}, "control_hz = 1000.0"),
    ],
)
def test_bad_construction_is_rejected_with_the_argument_named(home, kw, match):
    with pytest.raises(BankError, match=match):
        VehicleBank(PARAMS, home, **kw)


def test_bad_calls_are_rejected():
    bank = _bank(2)
    with pytest.raises(BankError, match="vehicle index 2"):
        bank.set_armed(2, True)
    with pytest.raises(BankError, match="dt_s = -1"):
        bank.step(-1.0)
    with pytest.raises(TargetError, match="every field is NaN"):
        bank.set_target(0, Target())
    with pytest.raises(TargetError, match="pos_ned_m has shape"):
        bank.set_target(0, Target(pos_ned_m=np.zeros(2)))
    with pytest.raises(TargetError, match="vel_ned_m_s"):
        bank.set_target(0, Target(vel_ned_m_s=np.array([math.inf, 0.0, 0.0])))
    with pytest.raises(LimitsError, match=r"tilt_max_rad = 2\.0"):
        bank.set_limits(0, ControlLimits(tilt_max_rad=2.0))
    with pytest.raises(LimitsError, match="xy_vel_max_m_s = -1"):
        bank.set_limits(0, ControlLimits(xy_vel_max_m_s=-1.0))


def test_time_advances_in_physics_steps_and_remainders_carry_over():
    bank = _bank(physics_hz=500.0)  # 2 ms steps (the default is 4 ms): the counts below
    bank.set_armed(0, True)  # idling motors: a bank at rest would skip its steps (at_rest)
    calls = {"control": 0, "physics": 0}
    control, physics = bank.control_step, bank.physics_step

    def count_control():
        calls["control"] += 1
        control()

    def count_physics(dt):
        calls["physics"] += 1
        physics(dt)

    bank.control_step, bank.physics_step = count_control, count_physics
    bank.step(0.001)
    assert bank.t_s == 0.0
    bank.step(0.001)
    assert bank.t_s == pytest.approx(0.002)
    for _ in range(30):
        bank.step(1.0 / 30.0)
    assert bank.t_s == pytest.approx(1.002)
    assert calls["physics"] == 501
    assert calls["control"] == 251  # 250 Hz on simulated time (ticks at 0, 4 ms, ...)


def test_snapshot_is_ned_frd():
    bank = _bank()
    bank.set_armed(0, True)
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, -4.0])))
    bank.step(4.0)
    s = bank.snapshot(0)
    np.testing.assert_allclose(s.pos_ned_m, [0.0, 0.0, -4.0], atol=0.02)  # up is -z
    # Accelerate north: nose down = negative NED pitch. Then east: right wing down = + roll.
    bank.set_target(0, Target(pos_ned_m=np.array([NAN, 0.0, -4.0]),
                              vel_ned_m_s=np.array([4.0, NAN, NAN])))
    bank.step(0.15)
    s = bank.snapshot(0)
    assert s.pitch_rad < -0.1
    assert s.acc_ned_m_s2[0] > 1.0
    bank.step(3.0)
    assert bank.snapshot(0).vel_ned_m_s[0] == pytest.approx(4.0, abs=0.1)
    bank.set_target(0, Target(pos_ned_m=np.array([NAN, NAN, -4.0]),
                              vel_ned_m_s=np.array([4.0, 3.0, NAN])))
    bank.step(0.15)
    s = bank.snapshot(0)
    assert s.roll_rad > 0.1
    assert s.vel_ned_m_s[1] > 0.0  # moving east
    # Turn clockwise seen from above: positive FRD yaw rate r.
    bank.set_target(0, Target(pos_ned_m=s.pos_ned_m, yaw_rate_rad_s=0.8))
    bank.step(2.0)
    s = bank.snapshot(0)
    assert s.rates_frd_rad_s[2] == pytest.approx(0.8, abs=0.05)
    assert -math.pi <= s.yaw_rad < math.pi


def test_energy_is_the_integral_of_rotor_power():
    bank = _bank(physics_hz=500.0)  # a physics step per 2 ms sample below
    bank.set_armed(0, True)
    bank.set_target(0, Target(pos_ned_m=np.array([3.0, 1.0, -5.0])))
    dt = 1.0 / 500.0
    power, energy = [], []
    for _ in range(2500):
        bank.step(dt)
        s = bank.snapshot(0)
        power.append(s.rotor_power_w)
        energy.append(s.energy_j)
    energy = np.array(energy)
    assert (np.diff(energy) > 0).all()
    trapezoid = energy[0] + np.sum(0.5 * (np.array(power[1:]) + np.array(power[:-1])) * dt)
    assert energy[-1] == pytest.approx(trapezoid, rel=2e-3)
    # Settled in hover after 5 s: 4 k_tau w_h^3.
    hover = 4 * PARAMS.k_tau_n_m_s2 * PARAMS.hover_omega_rad_s**3
    assert power[-1] == pytest.approx(hover, rel=0.05)


def test_batched_bank_equals_single_vehicle_banks():
    goals = [np.array([2.0, -1.0, -3.0]), np.array([-1.0, 2.0, -2.0]), np.array([0.0, 0, -1])]
    homes = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, -1.0], [0.0, 5.0, 0.0]])
    batched = VehicleBank(PARAMS, homes)
    singles = [VehicleBank(PARAMS, homes[i:i + 1]) for i in range(3)]
    for i in range(3):
        for bank, j in ((batched, i), (singles[i], 0)):
            bank.set_armed(j, True)
            bank.set_target(j, Target(pos_ned_m=homes[i] + goals[i], yaw_rad=0.3 * i))
    for _ in range(10):
        batched.step(0.2)
        for bank in singles:
            bank.step(0.2)
        for i in range(3):
            a, b = batched.snapshot(i), singles[i].snapshot(0)
            np.testing.assert_allclose(a.pos_ned_m, b.pos_ned_m, atol=1e-9)
            np.testing.assert_allclose(a.motor_omega_rad_s, b.motor_omega_rad_s, atol=1e-6)
            assert a.landed == b.landed


def test_no_target_in_the_air_holds_position():
    bank = _bank()
    bank.set_armed(0, True)
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, -5.0]),
                              vel_ned_m_s=np.array([1.0, 0.0, 0.0])))
    bank.step(5.0)
    bank.set_target(0, Target(pos_ned_m=np.array([NAN, NAN, -5.0]),
                              vel_ned_m_s=np.array([2.0, 0.0, NAN])))
    bank.step(2.0)
    here = bank.snapshot(0).pos_ned_m
    bank.set_target(0, None)
    bank.step(4.0)
    s = bank.snapshot(0)
    assert not s.landed
    # It brakes from 2 m/s (about 1 m) and comes back to where set_target(None) was called.
    np.testing.assert_allclose(s.pos_ned_m, here, atol=0.05)
    np.testing.assert_allclose(s.vel_ned_m_s, 0.0, atol=0.05)


def test_acceleration_only_target_accelerates():
    bank = _bank()
    bank.set_armed(0, True)
    bank.set_target(0, Target(pos_ned_m=np.array([0.0, 0.0, -5.0])))
    bank.step(4.0)
    bank.set_target(0, Target(acc_ned_m_s2=np.array([1.0, -0.5, 0.0])))
    bank.step(2.0)
    s = bank.snapshot(0)
    np.testing.assert_allclose(s.acc_ned_m_s2, [1.0, -0.5, 0.0], atol=0.05)
    np.testing.assert_allclose(s.vel_ned_m_s[:2], [2.0, -1.0], atol=0.25)
