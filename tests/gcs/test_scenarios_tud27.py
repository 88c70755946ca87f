"""The committed scenarios meet their briefs: tud27's forest, planes, moving obstacles, landing
spots; the generator reproduces the file; every committed scenario loads (budget < 2 s)."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import numpy as np
import pytest

from gcs.config import PhaseKind, load_scenario
from gcs.config.connections import per_vehicle_url, vehicle_port
from gcs.config.toml_out import dumps
from gcs.model.geometry import Cylinder

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def tud27():
    return load_scenario(SCENARIOS / "tud27.toml")


def _generator():
    spec = importlib.util.spec_from_file_location("make_tud27",
                                                  SCENARIOS / "tools" / "make_tud27.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generator_reproduces_the_committed_file():
    assert _generator().render() == (SCENARIOS / "tud27.toml").read_text(encoding="utf-8")


def test_fleet_on_a_ground_grid(tud27):
    f = tud27.fleet
    assert f.count == 27
    np.testing.assert_array_equal(f.spawn_ned_m[0], [0, -8, 0])
    np.testing.assert_array_equal(f.spawn_ned_m[26], [4, 8, 0])
    assert np.all(f.spawn_ned_m[:, 2] == 0)
    assert f.urls[9] == "udpin:127.0.0.1:14549"
    assert f.urls[10] == "udpin:127.0.0.1:20010"
    assert f.sysids == tuple(range(1, 28))


def test_port_scheme():
    assert [vehicle_port(i) for i in (0, 9, 10, 99)] == [14540, 14549, 20010, 20099]
    assert per_vehicle_url(3) == "udpin:127.0.0.1:14543"
    with pytest.raises(ValueError, match="instance"):
        vehicle_port(-1)


def test_formations_in_vertical_planes(tud27):
    f18, tud = tud27.formation("18"), tud27.formation("TUD")
    assert f18.slots_ned_m.shape == tud.slots_ned_m.shape == (27, 3)
    assert np.all(f18.slots_ned_m[:, 0] == 10.0)
    assert np.all(tud.slots_ned_m[:, 0] == 40.0)
    # First CSV rows: "18" (-6.856, 2.0), "TUD" (-13.578, 12.2); x runs east.
    np.testing.assert_allclose(f18.slots_ned_m[0], [10.0, -6.856, -2.0])
    np.testing.assert_allclose(tud.slots_ned_m[0], [40.0, -13.578, -12.2])
    for f in (f18, tud):
        assert tud27.separation.pairwise_min_ratio(f.slots_ned_m)[0] >= 1.0
        assert np.all(-f.slots_ned_m[:, 2] < -tud27.ceiling_ned_m)


def _trees(s):
    return [o for o in s.world.obstacles if isinstance(o, Cylinder)]


def test_forest_is_dense_and_passable(tud27):
    trees = _trees(tud27)
    assert len(trees) >= 40
    ne = np.array([t.centre_ne_m for t in trees])
    r = np.array([t.radius_m for t in trees])
    assert r.min() >= 0.3
    assert r.max() <= 0.6
    gap = np.linalg.norm(ne[:, None] - ne[None], axis=-1) - r[:, None] - r[None]
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 1.8 - 1e-9
    # Taller than the ceiling: through, not over.
    assert max(t.z_top_ned_m for t in trees) < tud27.ceiling_ned_m
    # Between the planes and clear of them (and of spawn and landing rows) by ≥ 5 m.
    assert ne[:, 0].min() - r.max() >= 10.0 + 5.0
    assert ne[:, 0].max() + r.max() <= 40.0 - 5.0
    # The forest spans the whole width, so the swarm cannot fly around it.
    lo, hi = tud27.world.bounds.min_ned_m, tud27.world.bounds.max_ned_m
    assert ne[:, 1].min() - lo[1] < 2.5
    assert hi[1] - ne[:, 1].max() < 2.5


def test_moving_obstacles_cross_the_corridor(tud27):
    moving = tud27.world.moving
    assert len(moving) >= 2
    tud_e = tud27.formation("TUD").slots_ned_m[:, 1]
    for m in moving:
        w = m.waypoints_ned_m
        assert w[:, 0].min() > 10.0  # between the planes
        assert w[:, 0].max() < 40.0
        # Its path spans the corridor's width (the wider pattern's east extent).
        assert w[:, 1].min() < tud_e.min()
        assert w[:, 1].max() > tud_e.max()
        # It never touches a tree (sampled along one period of its motion).
        t = np.linspace(0, 2 * m.path_length_m / m.speed_m_s + m.start_time_s, 400)
        pts = m.position_at(t)
        if m.height_m is not None:
            pts = pts + np.array([0.0, 0.0, -m.height_m / 2])
        assert tud27.world.static_distance(pts).min() > m.radius_m


def test_mission_lands_on_distinct_spots(tud27):
    phases = tud27.mission.phases
    assert [p.kind for p in phases] == [PhaseKind.TAKEOFF, PhaseKind.FORMATION,
                                        PhaseKind.FORMATION, PhaseKind.LAND]
    assert [p.target for p in phases[1:3]] == ["18", "TUD"]
    spots = phases[-1].targets_ned_m
    assert len({tuple(s) for s in spots}) == 27
    assert spots[:, 0].min() > 40.0  # beyond the TUD plane
    assert tud27.separation.pairwise_min_ratio(spots)[0] >= 1.0


@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.toml")))
def test_every_committed_scenario_loads_and_round_trips(name):
    s = load_scenario(SCENARIOS / name)
    assert s.version == 1
    doc = tomllib.loads((SCENARIOS / name).read_text(encoding="utf-8"))
    assert tomllib.loads(dumps(doc)) == doc
