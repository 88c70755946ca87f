"""Semantic checks before anything flies: separation (downwash), bounds, obstacles, ceiling,
counts, mission order; plus properties of formation placement (budget < 4 s)."""

from __future__ import annotations

import copy

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from test_config_errors import BASE, assert_names, doc_with, error_of, write

from gcs.config import load_scenario
from gcs.config.checks import check_separation
from gcs.config.placement import AXIS_NED, grid_ne, neh_to_ned, place_pattern
from gcs.model.separation import SeparationSpec


def pattern(points) -> str:
    return "x_m,z_m\n" + "".join(f"{x},{z}\n" for x, z in points)


# --- separation ------------------------------------------------------------------------------

def test_pattern_pair_violating_the_downwash_rule_is_named(tmp_path):
    # Points 1 and 2: 0.5 m apart horizontally (< 0.8) and only 1.0 m apart vertically (< 1.5).
    bad = pattern([(-3, 3), (0, 3), (0.5, 4), (3, 3)])
    err = error_of(tmp_path, BASE, bad)
    assert_names(err, "formations[0].pattern")
    text = str(err)
    assert "point 1 (x_m 0, z_m 3) and point 2 (x_m 0.5, z_m 4)" in text
    assert "0.500 m apart horizontally and 1.000 m vertically" in text
    assert "ratio 0.667 < 1" in text
    assert "point 0" not in text  # only the offending pair


def test_pattern_stacked_beyond_the_downwash_height_is_accepted(tmp_path):
    # Same horizontal spot, 1.6 m apart vertically: separated by the vertical rule.
    ok = pattern([(0, 2), (0, 3.6), (2, 2), (2, 3.6)])
    s = load_scenario(write(tmp_path, BASE, ok))
    np.testing.assert_allclose(s.formation("sq").slots_ned_m[1], [6, 0, -3.6])


def test_pattern_side_by_side_beyond_the_horizontal_distance_is_accepted(tmp_path):
    ok = pattern([(0, 3), (0.81, 3), (1.62, 3), (2.43, 3)])
    assert load_scenario(write(tmp_path, BASE, ok)).formations[0].slots_ned_m.shape == (4, 3)


def test_spawn_layout_violating_separation(tmp_path):
    err = error_of(tmp_path, doc_with(fleet__spawn__spacing_n_m=0.6))
    assert_names(err, "fleet.spawn")
    assert "spawn point 0 (N 0.000, E -1.000, height 0.000 m) and spawn point 2 " \
           "(N 0.600, E -1.000, height 0.000 m) are 0.600 m apart horizontally" in str(err)


def test_landing_grid_violating_separation(tmp_path):
    land = {"kind": "land", "spots": "grid", "rows": 1, "cols": 4, "spacing_m": 0.7,
            "origin_ne_m": [25.0, -3.0]}
    err = error_of(tmp_path, doc_with(mission__phases__3=land))
    assert_names(err, "mission.phases[3]")
    assert "landing spot 0" in str(err)
    assert "0.700 m apart horizontally" in str(err)


def test_waypoint_set_violating_separation(tmp_path):
    wp = [[8.0, -1.0, 3.0], [8.0, -0.5, 4.0], [9.0, 3.0, 5.0], [9.0, 5.0, 5.0]]
    err = error_of(tmp_path, doc_with(waypoints__0__positions_neh_m=wp))
    assert_names(err, "waypoints[0].positions_neh_m")
    assert "vehicle 0 (N 8.000, E -1.000, height 3.000 m) and vehicle 1" in str(err)


@settings(max_examples=150, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(-4, 4), st.floats(0, 6)), min_size=2, max_size=8))
def test_separation_check_agrees_with_the_spec(pts):
    """The loader's check rejects a pattern exactly when the spec's min ratio is below 1."""
    spec = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
    slots = place_pattern(np.array(pts), "+E", np.zeros(3))
    issues: list = []
    check_separation(slots, spec, "p", str, issues)
    ratio, _, _ = spec.pairwise_min_ratio(slots)
    assert (len(issues) > 0) == (ratio < 1.0 - 1e-9)


# --- counts, bounds, obstacles, ceiling -------------------------------------------------------

def test_pattern_point_count_must_match_the_fleet(tmp_path):
    err = error_of(tmp_path, BASE, pattern([(-3, 3), (0, 3), (3, 3)]))
    assert_names(err, "formations[0].pattern")
    assert "has 3 points but fleet.count is 4" in str(err)


def test_obstacle_outside_the_bounds(tmp_path):
    err = error_of(tmp_path, doc_with(obstacles__cylinders__2__centre_ne_m=[10.0, 9.9]))
    assert_names(err, "obstacles.cylinders[2]")
    assert "footprint N 9.7..10.3, E 9.6..10.2 is not inside" in str(err)


def test_obstacle_wholly_above_the_ceiling(tmp_path):
    err = error_of(tmp_path, doc_with(obstacles__spheres__0__centre_neh_m=[15.0, -6.0, 12.0]))
    assert_names(err, "obstacles.spheres[0]")
    assert "wholly above the ceiling" in str(err)


def test_trees_taller_than_the_ceiling_are_allowed(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    assert s.world.obstacles[1].z_top_ned_m == -12.0  # ceiling is 10 m
    assert s.ceiling_ned_m == -10.0


def test_spawn_point_inside_an_obstacle(tmp_path):
    err = error_of(tmp_path, doc_with(obstacles__cylinders__0__centre_ne_m=[2.0, 1.0]))
    assert_names(err, "fleet.spawn")
    assert "spawn point 3 (N 2.000, E 1.000, height 0.000 m) is inside or touching " \
           "obstacles.cylinders[0]" in str(err)


def test_spawn_point_closer_than_the_vehicle_radius(tmp_path):
    # Cylinder r 0.3 at 0.5 m from spawn point 0: 0.2 m clearance < 0.25 m vehicle radius.
    err = error_of(tmp_path, doc_with(obstacles__cylinders__0__centre_ne_m=[0.0, -1.5]))
    assert "spawn point 0 (N 0.000, E -1.000, height 0.000 m) is 0.200 m from " \
           "obstacles.cylinders[0]" in str(err)


def test_formation_slot_inside_an_obstacle(tmp_path):
    err = error_of(tmp_path, doc_with(obstacles__spheres__0__centre_neh_m=[6.0, 1.0, 5.0]))
    assert_names(err, "formations[0]")
    assert "slot 3 (N 6.000, E 1.000, height 5.000 m) is inside or touching " \
           "obstacles.spheres[0]" in str(err)


def test_formation_slot_above_the_ceiling(tmp_path):
    err = error_of(tmp_path, BASE, pattern([(-1, 3), (1, 3), (-1, 9.9), (1, 5)]))
    assert_names(err, "formations[0]")
    assert "slot 2 (N 6.000, E -1.000, height 9.900 m) is less than the vehicle radius " \
           "0.25 m below the ceiling (10 m)" in str(err)


def test_formation_slot_outside_the_bounds(tmp_path):
    err = error_of(tmp_path, doc_with(formations__0__origin_neh_m=[6.0, 9.5, 0.0]))
    assert "slot 1 (N 6.000, E 10.500, height 3.000 m) is outside world.north_m/east_m" in str(err)


def test_formation_slot_in_the_ground(tmp_path):
    err = error_of(tmp_path, BASE, pattern([(-1, 0.1), (1, 3), (-1, 5), (1, 5)]))
    assert "slot 0 (N 6.000, E -1.000, height 0.100 m) is less than the vehicle radius " \
           "0.25 m above ground" in str(err)


def test_moving_obstacle_waypoint_outside_the_bounds(tmp_path):
    err = error_of(tmp_path, doc_with(
        moving_obstacles__0__waypoints_neh_m=[[12.0, -8.0, 6.0], [12.0, 8.0, 6.0],
                                              [40.0, 0.0, 6.0]]))
    assert_names(err, "moving_obstacles[0].waypoints_neh_m[2]", "[40.0, 0.0, 6.0]")
    assert "outside the world bounds" in str(err)


def test_takeoff_climb_through_an_obstacle(tmp_path):
    boxes = [{"north_m": [-0.5, 0.5], "east_m": [0.5, 1.5], "height_m": [1.0, 1.5]}]
    err = error_of(tmp_path, doc_with(obstacles__boxes=boxes))
    assert_names(err, "mission.phases[0].height_m")
    assert "vehicle 1 (N 0.000, E 1.000, height 0.000 m) climbing to 2 m passes within" in str(err)


# --- mission -----------------------------------------------------------------------------------

def test_mission_refers_to_an_unknown_formation(tmp_path):
    err = error_of(tmp_path, doc_with(mission__phases__1__name="18"))
    assert_names(err, "mission.phases[1].name", '"18"')
    assert "no formation of this name (have: sq)" in str(err)


def test_mission_phase_before_takeoff(tmp_path):
    doc = copy.deepcopy(BASE)
    doc["mission"]["phases"] = doc["mission"]["phases"][1:]
    err = error_of(tmp_path, doc)
    assert_names(err, "mission.phases[0].kind", '"formation"')
    assert "on the ground" in str(err)


def test_takeoff_above_the_ceiling(tmp_path):
    err = error_of(tmp_path, doc_with(mission__phases__0__height_m=10.0))
    assert_names(err, "mission.phases[0].height_m", "10.0")
    assert "below the ceiling 10 m" in str(err)


def test_second_takeoff_while_airborne(tmp_path):
    doc = copy.deepcopy(BASE)
    doc["mission"]["phases"].insert(1, {"kind": "takeoff", "height_m": 3.0})
    err = error_of(tmp_path, doc)
    assert_names(err, "mission.phases[1].kind", '"takeoff"')


# --- conversions and placement ---------------------------------------------------------------

def test_heights_above_ground_become_ned_down(tmp_path):
    doc = doc_with(fleet__spawn={"layout": "list", "points_neh_m": [
        [0.0, -1.0, 0.5], [0.0, 1.0, 0.5], [2.0, -1.0, 0.5], [2.0, 1.0, 0.5]]})
    doc["obstacles"]["boxes"][0]["height_m"] = [1.0, 3.0]
    s = load_scenario(write(tmp_path, doc))
    np.testing.assert_array_equal(s.fleet.spawn_ned_m[:, 2], [-0.5] * 4)
    box = s.world.obstacles[0]
    assert (box.min_ned_m[2], box.max_ned_m[2]) == (-3.0, -1.0)
    np.testing.assert_array_equal(neh_to_ned([[1.0, 2.0, 3.0]]), [[1.0, 2.0, -3.0]])
    # The landing spots default to the spawn points, on the ground.
    np.testing.assert_array_equal(s.mission.phases[-1].targets_ned_m[:, 2], [0.0] * 4)


def test_grid_is_row_major_with_rows_along_north():
    cells = grid_ne(2, 3, 1.5, 2.0, np.array([10.0, -2.0]), 5)
    np.testing.assert_array_equal(cells, [[10, -2], [10, 0], [10, 2], [11.5, -2], [11.5, 0]])


def test_x_axis_choice_orients_the_plane(tmp_path):
    s = load_scenario(write(tmp_path, doc_with(formations__0__x_axis="-N",
                                               formations__0__origin_neh_m=[6.0, 0.0, 1.0])))
    # x_m = −1 → north +1 of the origin; z_m 3 plus the 1 m height offset.
    np.testing.assert_array_equal(s.formation("sq").slots_ned_m[0], [7.0, 0.0, -4.0])


xz = st.tuples(st.floats(-20, 20), st.floats(0, 20))


@settings(max_examples=200, deadline=None)
@given(pts=st.lists(xz, min_size=2, max_size=12), axis=st.sampled_from(sorted(AXIS_NED)),
       origin=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-5, 5)))
def test_formation_placement_preserves_pairwise_distances(pts, axis, origin):
    p = np.array(pts)
    slots = place_pattern(p, axis, neh_to_ned(origin))
    d_pattern = np.linalg.norm(p[:, None] - p[None], axis=-1)
    d_slots = np.linalg.norm(slots[:, None] - slots[None], axis=-1)
    np.testing.assert_allclose(d_slots, d_pattern, atol=1e-9)
    # The plane is vertical through the origin, perpendicular to the other horizontal axis.
    np.testing.assert_allclose(-slots[:, 2], p[:, 1] + origin[2], atol=1e-9)
    normal = np.cross(AXIS_NED[axis], [0.0, 0.0, 1.0])
    np.testing.assert_allclose((slots - neh_to_ned(origin)) @ normal, 0.0, atol=1e-9)
