"""gcs.bench.energy (the Table I energy column): hover oracle and path ordering.

Budget: about 5 s (three short simulated flights).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.bench.energy import fly_energy
from gcs.global_planning.timing import time_parametrize
from gcs.model.trajectory import Trajectory
from sim_vehicle.params import load_airframe


def test_hover_energy_matches_momentum_free_rotor_power():
    # Hovering: 4 k_f ω² = m g, so the rotor power Σ k_τ ω³ = 4 k_τ (m g / 4 k_f)^(3/2).
    p = load_airframe()
    omega = math.sqrt(p.mass_kg * p.gravity_m_s2 / (4 * p.k_f_n_s2))
    hover_w = 4 * p.k_tau_n_m_s2 * omega**3
    hold = Trajectory.hold(0.0, np.array([1.0, -2.0, -1.5]), duration_s=2.0)
    f = fly_energy(hold, settle_s=1.0)
    assert f.duration_s == pytest.approx(3.0, abs=0.011)
    assert f.mean_power_w == pytest.approx(hover_w, rel=0.01)
    assert f.energy_j == pytest.approx(hover_w * f.duration_s, rel=0.01)
    assert f.max_tracking_error_m < 0.05  # the take-off settle criterion (SETTLE_POS_M)


def test_a_detour_costs_more_energy_than_the_straight_path():
    straight = np.array([[0.0, 0.0, -1.0], [4.0, 0.0, -1.0]])
    detour = np.array([[0.0, 0.0, -1.0], [2.0, 1.5, -1.0], [4.0, 0.0, -1.0]])
    e = {}
    for name, path in (("straight", straight), ("detour", detour)):
        traj = time_parametrize(path, 2.0, 2.0)
        f = fly_energy(traj, settle_s=0.5)
        # The PX4-like cascade lags the reference at its 2 m/s, 2 m/s² corners: measured
        # 0.038 m (straight) and 0.056 m (detour), deterministic, 2026-12-18; bar ~3x that.
        assert f.max_tracking_error_m < 0.17
        e[name] = f
    assert e["detour"].duration_s > e["straight"].duration_s
    assert e["detour"].energy_j > e["straight"].energy_j
