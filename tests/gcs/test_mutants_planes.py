"""Tests that kill mutmut's surviving mutants of gcs/local_planning/planes.py
(docs/mutation.md): observations, the empty plane set and its margins, tie signs, obstacle
prediction, the shortlist, slot keeping, selection, neighbour planes and build_planes' paths.
Expected values are worked out by hand from the documented rules."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.local_planning.planes import (
    FALLBACK_NORMAL,
    NEIGHBOUR_KEY_BASE,
    NO_KEY,
    NeighbourTable,
    ObstacleObservation,
    PlaneSet,
    build_planes,
    neighbour_planes,
    obstacle_planes,
    predict_obstacles,
    tie_signs,
)
from gcs.model.separation import SeparationSpec
from gcs.model.world import MovingObstacle, PathMode
from tests.gcs.test_mutants_planes_selection import _nb

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def test_observation_of_a_moving_obstacle():
    ob = MovingObstacle("c", 0.7, np.array([[0.0, 0, 0], [10.0, 0, 0]]), 2.0, PathMode.STOP,
                        height_m=3.0)
    o = ObstacleObservation.of(ob, 1.5)
    assert o.pos_ned_m == pytest.approx([3.0, 0, 0])
    assert o.vel_ned_m_s == pytest.approx([2.0, 0, 0], abs=1e-6)
    assert (o.radius_m, o.height_m) == (0.7, 3.0)
    sphere = ObstacleObservation.of(MovingObstacle("s", 0.4, np.zeros((1, 3)), 0.0), 0.0)
    assert sphere.height_m is None
    assert ObstacleObservation(np.zeros(3), np.zeros(3), 1.0).height_m is None


def test_empty_plane_set_is_inactive_writable_and_unshared():
    ps = PlaneSet.empty(3, 2)
    assert ps.normals.shape == (3, 2, 3)
    assert np.array_equal(ps.normals, np.broadcast_to(FALLBACK_NORMAL, (3, 2, 3)))
    for name in ("offsets", "clearances"):
        assert getattr(ps, name).shape == (3, 2)
        assert not getattr(ps, name).any()
    assert ps.anchors.shape == (3, 2, 3)
    assert not ps.anchors.any()
    for name in ("active", "reusable"):
        flag = getattr(ps, name)
        assert flag.dtype == bool
        assert flag.shape == (3, 2)
        assert not flag.any()
    assert ps.keys.dtype == np.int64
    assert ps.keys.tolist() == [NO_KEY, NO_KEY]
    ps.normals[0, 0] = [0.0, 1.0, 0.0]  # writable, and not FALLBACK_NORMAL itself
    assert FALLBACK_NORMAL.tolist() == [1.0, 0.0, 0.0]
    ps.offsets[0, 0] = 5.0
    ps.active[0, 0] = True
    assert ps.clearances[0, 0] == 0.0  # offsets and clearances are separate arrays
    assert not ps.reusable[0, 0]  # so are active and reusable


def test_margins_are_n_dot_p_minus_b_on_active_slots_and_inf_elsewhere():
    ps = PlaneSet.empty(2, 2)
    ps.normals[:, 0] = [0.0, 1.0, 0.0]
    ps.offsets[:, 0] = [1.0, 2.0]
    ps.active[:, 0] = True
    pos = np.array([[0.0, 3.0, 0.0], [5.0, 1.0, 0.0]])
    m = ps.margins(pos)
    assert m.tolist() == [[2.0, np.inf], [-1.0, np.inf]]


def test_tie_signs_are_antisymmetric_by_id():
    assert tie_signs(5, np.array([3, 5, 8])).tolist() == [-1.0, -1.0, 1.0]
    assert tie_signs(None, np.array([0, 2])).tolist() == [1.0, 1.0]
    assert tie_signs(-1, np.array([-1, 0])).tolist() == [-1.0, 1.0]


def test_predict_obstacles_at_constant_velocity():
    obs = [ObstacleObservation(np.array([1.0, 2, -3]), np.array([1.0, 0, -0.5]), 0.5),
           ObstacleObservation(np.array([0.0, 0, 0]), np.array([0.0, 2, 0]), 1.5, 4.0)]
    centre, radius, height = predict_obstacles(obs, np.array([0.5, 1.0, 2.0]))
    assert centre.shape == (2, 3, 3)
    assert centre[0].tolist() == [[1.5, 2, -3.25], [2.0, 2, -3.5], [3.0, 2, -4.0]]
    assert centre[1].tolist() == [[0, 1.0, 0], [0, 2.0, 0], [0, 4.0, 0]]
    assert radius.tolist() == [0.5, 1.5]
    assert np.isnan(height[0])
    assert height[1] == 4.0
    c0, r0, h0 = predict_obstacles([], np.array([0.5, 1.0]))
    assert (c0.shape, r0.shape, h0.shape) == ((0, 2, 3), (0,), (0,))














def test_neighbour_planes_side_stacked_and_coincident():
    p = np.array([[0.0, 0.0, -5.0]])
    q = np.array([[[0.6, 0.8, -5.0]], [[0.0, 0.0, -3.0]], [[0.0, 0.0, -7.0]],
                  [[0.0, 0.0, -5.0]], [[0.0, 0.0, -5.0]]])
    n, b = neighbour_planes(p, q, SPEC, 0.1, np.array([1.0, 1.0, 1.0, 1.0, -1.0]))
    # side by side (1 m, 0 m): normal −(0.6, 0.8, 0), s = 0.8 + 0.1
    assert n[0, 0] == pytest.approx([-0.6, -0.8, 0.0])
    assert b[0, 0] == pytest.approx(n[0, 0] @ (0.5 * (p[0] + q[0, 0])) + 0.45)
    # stacked, the neighbour 2 m lower (p − q = (0, 0, −2)): normal up (−z), s = 1.5 + 0.1
    assert n[1, 0].tolist() == [0.0, 0.0, -1.0]
    assert b[1, 0] == pytest.approx(4.0 + 0.8)  # −(−4) + (1.5 + 0.1)/2
    assert n[2, 0].tolist() == [0.0, 0.0, 1.0]  # p − q = (0, 0, +2)
    assert b[2, 0] == pytest.approx(-6.0 + 0.8)
    # coincident: ±north by the tie sign, half the horizontal separation
    assert n[3, 0].tolist() == [1.0, 0.0, 0.0]
    assert n[4, 0].tolist() == [-1.0, 0.0, 0.0]
    assert b[3, 0] == pytest.approx(0.45)
    assert b[4, 0] == pytest.approx(0.45)
    default_sign, _ = neighbour_planes(p, q[3:4], SPEC, 0.1)
    assert default_sign[0, 0].tolist() == [1.0, 0.0, 0.0]


def test_neighbour_plane_at_an_exact_tie_is_side_by_side():
    """d_h/0.8 = |d_z|/1.6 (spec 0.8/1.6): not stacked, a vertical plane."""
    spec = SeparationSpec(0.25, 0.8, 1.6)
    n, _ = neighbour_planes(np.array([[0.0, 0, 0]]), np.array([[[0.4, 0.0, 0.8]]]), spec, 0.0)
    assert n[0, 0].tolist() == [-1.0, 0.0, 0.0]


def test_obstacle_planes_from_inside_a_cylinder_use_the_nearest_face():
    """Cylinder r = 1, base at down 0, 4 m tall (top at −4); vehicles inside it."""
    centre = np.zeros((1, 3, 3))
    p = np.array([[0.9, 0.0, -2.0],  # nearest the side (0.1) → +north
                  [0.0, 0.0, -3.95],  # nearest the top (0.05) → up (−z)
                  [0.2, 0.0, -0.05]])  # nearest the base (0.05) → down (+z)
    n, b = obstacle_planes(p, centre, np.array([1.0]), np.array([4.0]), 0.3)
    assert n[0].tolist() == [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
    assert b[0] == pytest.approx([1.3, 4.3, 0.3])
    # outside, beside and above: the clamped closest point
    out = np.array([[3.0, 0.0, -2.0], [0.0, 0.0, -6.0], [0.0, 0.0, 1.0]])
    n2, b2 = obstacle_planes(out, centre, np.array([1.0]), np.array([4.0]), 0.3)
    assert n2[0].tolist() == [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
    assert b2[0] == pytest.approx([1.3, 4.3, 0.3])


def test_sphere_plane_with_the_vehicle_at_the_centre_falls_back_to_north():
    n, b = obstacle_planes(np.zeros((1, 3)), np.zeros((1, 1, 3)), np.array([0.5]),
                           np.array([np.nan]), 0.25)
    assert n[0, 0].tolist() == FALLBACK_NORMAL.tolist()
    assert b[0, 0] == pytest.approx(0.75)










def test_build_planes_refuses_a_table_for_other_times_or_steps():
    table = NeighbourTable.build([_nb(1, [1, 0, -2])], 0.0, 0.1, 3)
    p = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"neighbour table for t=0\.0, 3 steps does not match "
                                         r"t=0\.5, 3 steps"):
        build_planes(p, 0.5, 0.1, [], table, SPEC, 0.3, 0.1, 2, 6.0)
    with pytest.raises(ValueError, match="does not match"):
        build_planes(np.zeros((4, 3)), 0.0, 0.1, [], table, SPEC, 0.3, 0.1, 2, 6.0)
    assert build_planes(p, 1e-10, 0.1, [], table, SPEC, 0.3, 0.1, 2, 6.0).keys.tolist()[0] \
        == NEIGHBOUR_KEY_BASE + 1  # within 1e-9 s: the same time


def test_build_planes_skips_its_own_id_and_keys_neighbours_and_obstacles():
    p = np.tile([0.0, 0.0, -2.0], (3, 1))
    nbs = [_nb(1, [1.0, 0, -2]), _nb(2, [0, 1.5, -2])]
    mine = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 4, 6.0, own_id=1)
    assert sorted(k for k in mine.keys.tolist() if k != NO_KEY) == [NEIGHBOUR_KEY_BASE + 2]
    obs = [ObstacleObservation(np.array([0.0, -2.0, -2.0]), np.zeros(3), 0.5)]
    both = build_planes(p, 0.0, 0.1, obs, nbs, SPEC, 0.3, 0.1, 4, 6.0, own_id=7)
    assert sorted(k for k in both.keys.tolist() if k != NO_KEY) == [
        0, NEIGHBOUR_KEY_BASE + 1, NEIGHBOUR_KEY_BASE + 2]
    slot = both.keys.tolist().index(0)
    # the obstacle's plane: n = +east (away from it), b = n·closest + 0.25 + 0.3
    assert both.normals[0, slot] == pytest.approx([0.0, 1.0, 0.0])
    assert both.offsets[0, slot] == pytest.approx(-1.5 + 0.55)
    assert both.clearances[0, slot] == pytest.approx(0.5 + 0.55)
    assert both.reusable[0, slot]  # spheres are reusable
    nb_slot = both.keys.tolist().index(NEIGHBOUR_KEY_BASE + 1)
    assert both.clearances[0, nb_slot] == pytest.approx(0.45)  # half of 0.8 + 0.1
    assert both.anchors[0, nb_slot] == pytest.approx([0.5, 0.0, -2.0])
    none = build_planes(p, 0.0, 0.1, [], [], SPEC, 0.3, 0.1, 4, 6.0)
    assert none.keys.tolist() == [NO_KEY] * 4


def test_obstacle_range_is_measured_from_the_solid_surface():
    """A 3 m sphere 8 m away: its surface is 5 m away, within a 6 m range."""
    p = np.tile([0.0, 0.0, -2.0], (2, 1))
    obs = [ObstacleObservation(np.array([8.0, 0.0, -2.0]), np.zeros(3), 3.0)]
    assert build_planes(p, 0.0, 0.1, obs, [], SPEC, 0.3, 0.1, 2, 6.0).keys.tolist()[0] == 0
    assert build_planes(p, 0.0, 0.1, obs, [], SPEC, 0.3, 0.1, 2, 4.9).keys.tolist()[0] == NO_KEY




# -- second round: the survivors of the first mutation run ---------------------------------------

def test_a_sphere_among_cylinders_gets_the_sphere_rule_even_at_its_centre():
    """One call with a sphere and a cylinder: the sphere's rows equal sphere-only planes,
    also for a vehicle exactly at its centre (a plane r + d beyond it, along FALLBACK)."""
    p = np.array([[3.0, 0.0, -2.0], [0.0, 0.0, -2.0], [0.5, 0.5, -2.5]])
    centre = np.stack([np.tile([0.0, 0.0, -2.0], (3, 1)), np.tile([9.0, 9.0, 0.0], (3, 1))])
    radius, height = np.array([1.0, 0.5]), np.array([np.nan, 4.0])
    n, b = obstacle_planes(p, centre, radius, height, 0.3)
    n_s, b_s = obstacle_planes(p, centre[:1], radius[:1], height[:1], 0.3)  # sphere path
    assert np.allclose(n[0], n_s[0], rtol=0, atol=1e-15)
    assert np.allclose(b[0], b_s[0], rtol=0, atol=1e-15)
    assert n[0, 1].tolist() == FALLBACK_NORMAL.tolist()
    assert b[0, 1] == pytest.approx(1.3)  # n·c + r + d, c = (0, 0, −2), n = +north
    assert b[0, 0] == pytest.approx(1.3)


def test_cylinder_inside_and_corner_cases_with_a_raised_base():
    """r = 2, base at down −1, 4 m tall (top −5)."""
    centre = np.tile([0.0, 0.0, -1.0], (1, 6, 1))
    p = np.array([[1.9, 0.0, -2.0],  # inside, side 0.1 away (base 1.0): side
                  [0.0, 1.9, -4.5],  # inside, side 0.1, top 0.5: side (+east)
                  [0.5, 0.0, -4.9],  # inside, top 0.1 away: up
                  [3.0, 0.0, -6.0],  # above the top, outside radially: the rim
                  [3.0, 0.0, 0.0],  # below the base, outside radially: the rim
                  [0.5, 0.0, -1.2]])  # inside, 0.2 above the base: down
    n, b = obstacle_planes(p, centre, np.array([2.0]), np.array([4.0]), 0.3)
    s = np.sqrt(0.5)
    want_n = [[1, 0, 0], [0, 1, 0], [0, 0, -1], [s, 0, -s], [s, 0, s], [0, 0, 1]]
    assert np.allclose(n[0], want_n, rtol=0, atol=1e-12)
    # offsets n·closest + 0.3: closest (2, 0, ·), (0, 2, ·), z = −5, rim (2, 0, −5),
    # rim (2, 0, −1), z = −1
    want_b = [2.3, 2.3, 5.3, s * 2 + s * 5 + 0.3, s * 2 - s + 0.3, -1.0 + 0.3]
    assert b[0] == pytest.approx(want_b)


def test_unit_vector_threshold_is_strictly_below_eps():
    """An offset of exactly 1e-9 m (the threshold) is still a direction."""
    n, b = obstacle_planes(np.array([[0.0, 1e-9, 0.0]]), np.zeros((1, 1, 3)), np.array([0.5]),
                           np.array([np.nan]), 0.25)
    assert n[0, 0].tolist() == [0.0, 1.0, 0.0]
    assert b[0, 0] == pytest.approx(0.75)


def test_neighbour_plane_details():
    p = np.array([[0.0, 0.0, -5.0]] * 3)
    q = np.array([[[0.9, 1.2, -5.0]] * 3,  # side by side, 1.5 m: normal −(0.6, 0.8, 0)
                  [[0.3, 0.4, -3.0]] * 3,  # stacked 2 m, 0.5 m aside: normal up, e = 0
                  [[0.0, 0.0, -5.5]] * 3])  # stacked 0.5 m (d_z = +0.5 < 1): normal down
    n, b = neighbour_planes(p, q, SPEC, 0.1)  # default tie signs: (M,) = 3 ones
    assert n[0, 0] == pytest.approx([-0.6, -0.8, 0.0])
    assert n[1, 0].tolist() == [0.0, 0.0, -1.0]
    assert n[2, 0].tolist() == [0.0, 0.0, 1.0]
    assert b[0, 0] == pytest.approx(-0.6 * 0.45 - 0.8 * 0.6 + 0.45)
    n2, _ = neighbour_planes(p[:2], q[:2, :2], SPEC, 0.1)  # M = 2 neighbours, N = 2 steps
    assert n2.shape == (2, 2, 3)
    # 1e-9 m apart horizontally is the threshold: still a direction, not the tie sign
    n3, _ = neighbour_planes(np.array([[1e-9, 0.0, 0.0]]), np.zeros((1, 1, 3)), SPEC, 0.0,
                             np.array([-1.0]))
    assert n3[0, 0].tolist() == [1.0, 0.0, 0.0]






def test_build_planes_time_check_is_a_difference_with_a_strict_bound():
    table = NeighbourTable.build([_nb(1, [1, 0, -2])], 5.0, 0.1, 4)
    p = np.zeros((4, 3))
    assert build_planes(p, 5.0, 0.1, [], table, SPEC, 0.3, 0.1, 2, 6.0).keys[0] != NO_KEY
    t0 = NeighbourTable.build([_nb(1, [1, 0, -2])], 0.0, 0.1, 4)
    assert build_planes(p, 1e-9, 0.1, [], t0, SPEC, 0.3, 0.1, 2, 6.0).keys[0] != NO_KEY
    with pytest.raises(ValueError, match=r"t=0\.0, 4 steps does not match t=0\.5, 4 steps"):
        build_planes(p, 0.5, 0.1, [], t0, SPEC, 0.3, 0.1, 2, 6.0)


def test_neighbour_range_is_the_distance_between_the_two():
    p = np.tile([-3.5, 0.0, -2.0], (2, 1))
    far = [_nb(1, [3.5, 0.0, -2.0])]  # 7 m away
    assert build_planes(p, 0.0, 0.1, [], far, SPEC, 0.3, 0.1, 2, 6.0).keys.tolist() == [
        NO_KEY, NO_KEY]
    assert build_planes(p, 0.0, 0.1, [], far, SPEC, 0.3, 0.1, 2, 7.0).keys[0] == (
        NEIGHBOUR_KEY_BASE + 1)




def test_build_planes_orients_coincident_neighbours_by_own_id():
    p = np.tile([0.0, 0.0, -2.0], (2, 1))
    nbs = [_nb(3, [0.0, 0.0, -2.0])]
    lower = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 1, 6.0, own_id=5)
    higher = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 1, 6.0, own_id=1)
    assert lower.normals[0, 0].tolist() == [-1.0, 0.0, 0.0]
    assert higher.normals[0, 0].tolist() == [1.0, 0.0, 0.0]


def test_build_planes_passes_previous_keys_on():
    p = np.tile([0.0, 0.0, -2.0], (2, 1))
    nbs = [_nb(1, [1.0, 0, -2]), _nb(2, [0, 1.2, -2])]
    first = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 2, 6.0)
    assert first.keys.tolist() == [NEIGHBOUR_KEY_BASE + 1, NEIGHBOUR_KEY_BASE + 2]
    swapped = np.array(first.keys[::-1])
    again = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 2, 6.0, previous_keys=swapped)
    assert again.keys.tolist() == swapped.tolist()
    obs = [ObstacleObservation(np.array([0.0, -3.0, -2.0]), np.zeros(3), 0.5)]
    mixed = build_planes(p, 0.0, 0.1, obs, nbs, SPEC, 0.3, 0.1, 3, 6.0)
    keep = np.array(mixed.keys[::-1])
    mixed2 = build_planes(p, 0.0, 0.1, obs, nbs, SPEC, 0.3, 0.1, 3, 6.0, previous_keys=keep)
    assert mixed2.keys.tolist() == keep.tolist()


def test_default_tie_signs_have_one_per_neighbour():
    """M = 2 neighbours over N = 3 steps, both coincident: +north for each."""
    n, _ = neighbour_planes(np.zeros((3, 3)), np.zeros((2, 3, 3)), SPEC, 0.1)
    assert n.shape == (2, 3, 3)
    assert np.array_equal(n, np.broadcast_to(FALLBACK_NORMAL, (2, 3, 3)))
