"""Loading the committed scenarios: counts, positions, NED conversion, URLs (budget < 1 s)."""

from pathlib import Path

import numpy as np
import pytest

from gcs.config import Autopilot, LinkScheme, PhaseKind, Scenario, load_scenario
from gcs.errors import UserError
from gcs.model.geometry import Box, Cylinder, Sphere

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def hello4() -> Scenario:
    return load_scenario(SCENARIOS / "hello4.toml")


def test_hello4_fleet(hello4):
    f = hello4.fleet
    assert f.count == 4
    np.testing.assert_array_equal(f.spawn_ned_m, [[0, -1, 0], [0, 1, 0], [2, -1, 0], [2, 1, 0]])
    assert f.urls == tuple(f"udpin:127.0.0.1:{14540 + i}" for i in range(4))
    assert f.sysids == (1, 2, 3, 4)
    assert f.autopilot is Autopilot.AUTO
    assert f.scheme is LinkScheme.PER_VEHICLE
    assert not f.spawn_ned_m.flags.writeable


def test_hello4_heights_become_ned_down(hello4):
    b = hello4.world.bounds
    np.testing.assert_array_equal(b.min_ned_m, [-4, -8, -10])  # ceiling 10 m → z = −10
    np.testing.assert_array_equal(b.max_ned_m, [20, 8, 0])
    boxes = [o for o in hello4.world.obstacles if isinstance(o, Box)]
    cyl = [o for o in hello4.world.obstacles if isinstance(o, Cylinder)]
    sph = [o for o in hello4.world.obstacles if isinstance(o, Sphere)]
    assert (len(boxes), len(cyl), len(sph)) == (1, 2, 1)
    np.testing.assert_array_equal(boxes[0].min_ned_m, [3.0, -6.5, -2.5])
    np.testing.assert_array_equal(boxes[0].max_ned_m, [5.0, -4.0, 0.0])
    assert (cyl[0].z_top_ned_m, cyl[0].z_bottom_ned_m) == (-12.0, 0.0)
    np.testing.assert_array_equal(sph[0].centre_ned_m, [14.0, 5.0, -4.0])
    (drone,) = hello4.world.moving
    np.testing.assert_array_equal(drone.waypoints_ned_m, [[9, -6, -7.5], [9, 6, -7.5]])
    np.testing.assert_allclose(drone.position_at(6.0), [9, 0, -7.5])


def test_hello4_formation_slots_in_the_plane(hello4):
    arch = hello4.formation("arch")
    np.testing.assert_array_equal(
        arch.slots_ned_m, [[6, -1.5, -3], [6, 1.5, -3], [6, -0.5, -4], [6, 0.5, -4]])
    wp = hello4.waypoint_set("beyond")
    np.testing.assert_array_equal(wp.positions_ned_m[3], [14, 1, -3])


def test_hello4_mission(hello4):
    kinds = [p.kind for p in hello4.mission.phases]
    assert kinds == [PhaseKind.TAKEOFF, PhaseKind.FORMATION, PhaseKind.WAYPOINTS, PhaseKind.LAND]
    takeoff = hello4.mission.phases[0]
    np.testing.assert_array_equal(takeoff.targets_ned_m[:, 2], [-2.0] * 4)
    np.testing.assert_array_equal(takeoff.targets_ned_m[:, :2], hello4.fleet.spawn_ned_m[:, :2])
    assert hello4.mission.phases[-1].targets_ned_m is None  # "below"
    assert hello4.separation.horizontal_m == 0.8
    assert hello4.planning.voxel_m == 0.25


def test_unknown_formation_or_waypoint_set_is_a_user_error(hello4):
    with pytest.raises(UserError, match=r"hello4\.toml: no formation named '18' \(have: arch\)"):
        hello4.formation("18")
    with pytest.raises(UserError, match=r"no waypoint set named 'x' \(have: beyond\)"):
        hello4.waypoint_set("x")
