"""hello4 can be flown without planners: straight legs between phases keep clear of every
obstacle (static and moving) and of each other, and the mission fits in 40 s (budget < 1 s)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.config import PhaseKind, Scenario, load_scenario
from gcs.model.geometry import segment_min_distance

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def hello4() -> Scenario:
    return load_scenario(SCENARIOS / "hello4.toml")


def _legs(s: Scenario) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(start (N, 3), end (N, 3), hold_s) of each straight leg, vehicle k → target k."""
    pos = s.fleet.spawn_ned_m
    legs = []
    for p in s.mission.phases:
        if p.kind is PhaseKind.TAKEOFF:
            end = p.targets_ned_m
        elif p.kind is PhaseKind.FORMATION:
            end = s.formation(p.target).slots_ned_m
        elif p.kind is PhaseKind.WAYPOINTS:
            end = s.waypoint_set(p.target).positions_ned_m
        elif p.kind is PhaseKind.LAND:
            end = pos.copy() if p.targets_ned_m is None else p.targets_ned_m
            end[:, 2] = 0.0
        else:
            end = pos
        legs.append((pos, end, p.hold_s))
        pos = end
    return legs


def test_straight_legs_clear_static_obstacles(hello4):
    r = hello4.separation.vehicle_radius_m + hello4.planning.margin_m
    for start, end, _ in _legs(hello4):
        for a, b in zip(start, end, strict=True):
            for shape in hello4.world.obstacles:
                assert segment_min_distance(shape, a, b, tol_m=0.01) > r


def test_straight_legs_keep_vehicles_separated(hello4):
    """Flown at the same pace (all legs start and end together), pairs stay separated."""
    u = np.linspace(0, 1, 101)[:, None, None]
    for start, end, _ in _legs(hello4):
        pts = start[None] + u * (end - start)[None]  # (T, N, 3)
        for frame in pts:
            assert hello4.separation.pairwise_min_ratio(frame)[0] >= 1.0


def test_mission_flies_in_under_40_s_and_misses_the_moving_obstacle(hello4):
    vmax = hello4.planning.vmax_m_s
    t, samples = 0.0, []
    for start, end, hold in _legs(hello4):
        dur = float(np.linalg.norm(end - start, axis=1).max() / vmax) + 2.0  # + accel/settle
        for tau in np.linspace(0, dur, 50):
            samples.append((t + tau, start + (end - start) * tau / dur))
        t += dur + hold
    assert t < 40.0
    (drone,) = hello4.world.moving
    r = hello4.separation.vehicle_radius_m + drone.radius_m
    # At any time and speed along the legs, the drone stays clear (it flies above the fleet).
    for t_s, pos in samples:
        assert np.linalg.norm(pos - drone.position_at(t_s), axis=1).min() > r + 1.0
