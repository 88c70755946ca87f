"""Rotor energy of flying a reference trajectory with the simulated quadrotor (benchmarks only).

Energy is the seed paper's Table I column, defined here as E = ∫ Σ_i k_τ ω_i³ dt (joules) over
the flight: the sim_vehicle dynamics (eq. 1/6/10, RK4) and its onboard PID cascade run
in-process in a :class:`sim_vehicle.core.VehicleBank`, and ``snapshot().energy_j`` is read
before and after. The vehicle takes off from the ground below the trajectory's first point,
settles there, then tracks the trajectory (position + velocity + acceleration feed-forward,
yaw held) and hovers ``settle_s`` at the end; only the tracking part and the settle are
counted, so every planner pays the same fixed settle and the take-off is excluded.

This module imports sim_vehicle; product code (gcs outside gcs/bench) must not import it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.model.trajectory import Trajectory
from sim_vehicle.core import Target, VehicleBank
from sim_vehicle.params import AirframeParams, load_airframe

TAKEOFF_TIMEOUT_S = 30.0
SETTLE_POS_M = 0.05
SETTLE_VEL_M_S = 0.05


class EnergyError(RuntimeError):
    """The simulated vehicle could not reach the trajectory's start (names where it got)."""


@dataclass(frozen=True)
class FlightEnergy:
    """Result of one simulated flight: energy (J), counted duration (s), mean rotor power (W),
    largest position tracking error (m) during the tracking part."""

    energy_j: float
    duration_s: float
    mean_power_w: float
    max_tracking_error_m: float


def _target(pos: np.ndarray, vel: np.ndarray | None = None,
            acc: np.ndarray | None = None) -> Target:
    return Target(pos_ned_m=np.asarray(pos, float),
                  vel_ned_m_s=np.zeros(3) if vel is None else np.asarray(vel, float),
                  acc_ned_m_s2=np.zeros(3) if acc is None else np.asarray(acc, float))


def fly_energy(trajectory: Trajectory, params: AirframeParams | None = None,
               settle_s: float = 2.0, dt_s: float = 0.01, physics_hz: float = 500.0,
               control_hz: float = 250.0) -> FlightEnergy:
    """Fly ``trajectory`` (local NED, ground at z = 0) and return its rotor energy.

    ``dt_s`` is the setpoint period (s): the trajectory is sampled every ``dt_s`` of sim time.
    """
    params = params or load_airframe()
    start = trajectory.pos_ned_m[0]
    home = np.array([[start[0], start[1], 0.0]])
    bank = VehicleBank(params, home_ned_m=home, physics_hz=physics_hz, control_hz=control_hz)
    bank.set_armed(0, True)
    bank.set_target(0, _target(start))
    settled_for = 0.0
    while bank.t_s < TAKEOFF_TIMEOUT_S:
        bank.step(dt_s)
        snap = bank.snapshot(0)
        close = (np.linalg.norm(snap.pos_ned_m - start) < SETTLE_POS_M
                 and np.linalg.norm(snap.vel_ned_m_s) < SETTLE_VEL_M_S)
        settled_for = settled_for + dt_s if close else 0.0
        if settled_for >= 1.0:
            break
    else:
        snap = bank.snapshot(0)
        raise EnergyError(f"vehicle did not settle at the trajectory start {start.tolist()} "
                          f"within {TAKEOFF_TIMEOUT_S} s (at {snap.pos_ned_m.tolist()})")
    e0 = bank.snapshot(0).energy_j
    t0 = bank.t_s
    duration = trajectory.t_end_s - trajectory.t_start_s
    steps = math.ceil((duration + settle_s) / dt_s)
    worst = 0.0
    for k in range(steps):
        t_traj = trajectory.t_start_s + k * dt_s
        sp = trajectory.sample(t_traj)
        bank.set_target(0, _target(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2))
        bank.step(dt_s)
        if t_traj <= trajectory.t_end_s:
            err = float(np.linalg.norm(bank.snapshot(0).pos_ned_m
                                       - trajectory.sample(t_traj + dt_s).pos_ned_m))
            worst = max(worst, err)
    snap = bank.snapshot(0)
    counted = bank.t_s - t0
    energy = snap.energy_j - e0
    return FlightEnergy(energy_j=float(energy), duration_s=float(counted),
                        mean_power_w=float(energy / counted), max_tracking_error_m=worst)


__all__ = ["EnergyError", "FlightEnergy", "fly_energy"]
