"""Mutation-killing tests of gcs/local_planning/planes.py, part 2: the neighbour table and
the choice of planes (shortlist, slots, selection, incumbents, ties); see docs/mutation.md."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.local_planning.planes import (
    INCUMBENT_BONUS_M,
    NEIGHBOUR_KEY_BASE,
    NO_KEY,
    Candidates,
    NeighbourObservation,
    NeighbourTable,
    ObstacleObservation,
    assign_slots,
    build_planes,
    predict_neighbours,
    predict_obstacles,
    select_planes,
    shortlist,
    slots_for,
)
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)




def test_shortlist_keeps_the_smallest_in_order_ties_to_the_lower_index():
    assert shortlist(np.array([5.0, 1, 3, 1, 0]), 3).tolist() == [1, 3, 4]
    assert shortlist(np.array([2.0, 2, 2, 2]), 2).tolist() == [0, 1]
    assert shortlist(np.array([[4.0, 3, 2, 1], [1.0, 2, 3, 4]]), 2).tolist() == [[2, 3], [0, 1]]



def test_slots_keep_incumbents_and_fill_the_first_free():
    prev = [7, NO_KEY, 9, NO_KEY]
    assert slots_for([9, 3, 5], prev) == [2, 0, 1]
    assert slots_for([7, 9], prev) == [0, 2]
    assert slots_for([], prev) == []
    assert slots_for([4, 5, 6, 7], prev) == [1, 2, 3, 0]
    got = assign_slots(np.array([9, 3, 5]), np.array(prev))
    assert got.dtype == np.int64
    assert got.tolist() == [2, 0, 1]



def _candidates(margins_m: list[float], distance_m: list[float], keys: list[int]) -> Candidates:
    """M candidates over 2 steps, planes n = +x, b = −margin (vehicle at the origin)."""
    m = len(margins_m)
    normals = np.tile([1.0, 0, 0], (m, 2, 1))
    offsets = -np.array(margins_m, float)[:, None] * np.ones((1, 2))
    offsets[:, 1] += 0.5  # step 2 is 0.5 m tighter: the worst step
    dist = np.array(distance_m, float)[:, None] * np.ones((1, 2))
    dist[:, 0] += 1.0  # step 1 farther: the range test uses the minimum over steps
    anchors = np.arange(m * 2 * 3, dtype=float).reshape(m, 2, 3)
    clear = np.arange(m * 2, dtype=float).reshape(m, 2) + 10
    reusable = np.array([k % 2 == 0 for k in range(m)])
    return Candidates(normals, offsets, dist, anchors, clear, reusable,
                      np.array(keys, dtype=np.int64))



def test_select_keeps_the_smallest_worst_margins_within_range_and_copies_fields():
    cand = _candidates([3.0, 1.0, 2.0, 0.5], [1.0, 2.0, 3.0, 7.0], [10, 11, 12, 13])
    p = np.zeros((2, 3))
    ps = select_planes(cand, p, max_planes=2, range_m=6.0)
    # 13 is out of range (6 < 7); worst margins: 10 → 2.5, 11 → 0.5, 12 → 1.5: keep 11, 12
    assert ps.keys.tolist() == [11, 12]
    assert ps.active.all()
    assert ps.offsets[:, 0].tolist() == [-1.0, -0.5]
    assert ps.offsets[:, 1].tolist() == [-2.0, -1.5]
    assert np.array_equal(ps.anchors[:, 0], cand.anchors[1])
    assert np.array_equal(ps.anchors[:, 1], cand.anchors[2])
    assert ps.clearances[:, 0].tolist() == cand.clearances[1].tolist()
    assert ps.reusable[:, 0].tolist() == [False, False]
    assert ps.reusable[:, 1].tolist() == [True, True]
    assert np.array_equal(ps.normals[:, :2], np.swapaxes(cand.normals[[1, 2]], 0, 1))
    # Range is inclusive and uses the nearest step: 7 → in range at range_m = 7.
    assert 13 in select_planes(cand, p, 4, 7.0).keys.tolist()
    assert 13 not in select_planes(cand, p, 4, 6.999).keys.tolist()



def test_fewer_candidates_than_slots_leave_the_rest_empty():
    cand = _candidates([1.0], [1.0], [42])
    ps = select_planes(cand, np.zeros((2, 3)), max_planes=3, range_m=6.0)
    assert ps.keys.tolist() == [42, NO_KEY, NO_KEY]
    assert ps.active.tolist() == [[True, False, False]] * 2
    none = select_planes(_candidates([1.0], [9.0], [42]), np.zeros((2, 3)), 3, 6.0)
    assert none.keys.tolist() == [NO_KEY] * 3
    assert not none.active.any()
    empty = Candidates(np.zeros((0, 2, 3)), np.zeros((0, 2)), np.zeros((0, 2)),
                       np.zeros((0, 2, 3)), np.zeros((0, 2)), np.zeros(0, bool),
                       np.zeros(0, np.int64))
    assert select_planes(empty, np.zeros((2, 3)), 3, 6.0).keys.tolist() == [NO_KEY] * 3



def test_incumbent_keeps_its_slot_and_wins_near_ties_only():
    p = np.zeros((2, 3))
    near_tie = _candidates([1.0, 1.0 - INCUMBENT_BONUS_M / 2], [1.0, 1.0], [20, 21])
    fresh = select_planes(near_tie, p, 1, 6.0)
    assert fresh.keys.tolist() == [21]  # the closer one, without history
    kept = select_planes(near_tie, p, 1, 6.0, previous_keys=np.array([20]))
    assert kept.keys.tolist() == [20]  # the incumbent wins a near tie
    clear_win = _candidates([1.0, 1.0 - 2 * INCUMBENT_BONUS_M], [1.0, 1.0], [20, 21])
    assert select_planes(clear_win, p, 1, 6.0, previous_keys=np.array([20])).keys.tolist() == [21]
    both = select_planes(near_tie, p, 2, 6.0, previous_keys=np.array([21, 20]))
    assert both.keys.tolist() == [21, 20]  # each keeps its previous slot



def _nb(i: int, pos, vel=(0.0, 0.0, 0.0), traj: Trajectory | None = None):
    return NeighbourObservation(i, np.array(pos, float), np.array(vel, float), traj)



def test_neighbour_table_filters_non_finite_and_removes_by_id():
    nbs = [_nb(1, [1, 0, -2], [1, 0, 0]), _nb(2, [np.nan, 0, -2]),
           _nb(3, [0, 5, -2], [0, np.inf, 0]), _nb(4, [0, -3, -2])]
    table = NeighbourTable.build(nbs, 10.0, 0.5, 3)
    assert table.ids.dtype == np.int64
    assert table.ids.tolist() == [1, 4]
    assert table.t_s == 10.0
    assert table.pos_ned_m.tolist() == [[1, 0, -2], [0, -3, -2]]
    assert table.vel_ned_m_s.tolist() == [[1, 0, 0], [0, 0, 0]]
    assert table.predicted_ned_m[0, :, 0].tolist() == [1.5, 2.0, 2.5]
    assert table.without(None) is table
    assert table.without(9) is table
    rest = table.without(1)
    assert rest.ids.tolist() == [4]
    assert rest.pos_ned_m.tolist() == [[0, -3, -2]]
    assert rest.vel_ned_m_s.tolist() == [[0, 0, 0]]
    assert rest.predicted_ned_m.shape == (1, 3, 3)
    assert rest.t_s == 10.0
    empty = NeighbourTable.build([], 0.0, 0.5, 3)
    assert empty.ids.shape == (0,)
    assert empty.predicted_ned_m.shape == (0, 3, 3)



def test_expired_trajectory_falls_back_to_constant_velocity():
    t = np.array([0.0, 1.0])
    traj = Trajectory(t, np.array([[0.0, 0, -2], [1.0, 0, -2]]), np.tile([1.0, 0, 0], (2, 1)),
                      np.zeros((2, 3)))
    live = predict_neighbours([_nb(1, [0, 0, -2], [0, 1, 0], traj)], np.array([0.5]), 0.0)
    assert live[0, 0] == pytest.approx([0.5, 0, -2])
    dead = predict_neighbours([_nb(1, [5, 0, -2], [0, 1, 0], traj)], np.array([2.5]), 2.0)
    assert dead[0, 0].tolist() == [5.0, 0.5, -2.0]  # t_now 2 > t_end 1: constant velocity
    at_end = predict_neighbours([_nb(1, [5, 0, -2], [0, 1, 0], traj)], np.array([1.0]), 1.0)
    assert at_end[0, 0] == pytest.approx([1.0, 0, -2])  # not expired at its end time



def test_trajectories_of_different_lengths_are_each_sampled():
    t2, t3 = np.array([0.0, 2.0]), np.array([0.0, 1.0, 2.0])
    a = Trajectory(t2, np.array([[0.0, 0, -2], [2.0, 0, -2]]), np.tile([1.0, 0, 0], (2, 1)),
                   np.zeros((2, 3)))
    b = Trajectory(t3, np.array([[0.0, 5, -2], [0.0, 6, -2], [0.0, 7, -2]]),
                   np.tile([0.0, 1, 0], (3, 1)), np.zeros((3, 3)))
    out = predict_neighbours([_nb(1, [9, 9, -9], traj=a), _nb(2, [9, 9, -9], traj=b),
                              _nb(3, [1, 1, -1], [1, 0, 0])], np.array([1.0, 1.5]), 0.0)
    assert np.allclose(out[0], [[1.0, 0, -2], [1.5, 0, -2]], rtol=0, atol=1e-12)
    assert np.allclose(out[1], [[0.0, 6, -2], [0.0, 6.5, -2]], rtol=0, atol=1e-12)
    assert out[2].tolist() == [[2.0, 1, -1], [2.5, 1, -1]]



def test_many_neighbours_shortlist_picks_what_all_of_them_would():
    rng = np.random.default_rng(5)
    p = np.tile([0.0, 0.0, -5.0], (4, 1))
    nbs = [_nb(10 + k, np.array([0.0, 0, -5]) + rng.uniform(-4, 4, 3)) for k in range(12)]
    few = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 2, 6.0)  # keep 4 of 12
    nearest = sorted(nbs, key=lambda nb: np.linalg.norm(nb.pos_ned_m - p[0]))[:4]
    again = build_planes(p, 0.0, 0.1, [], nearest, SPEC, 0.3, 0.1, 2, 6.0)
    assert sorted(few.keys.tolist()) == sorted(again.keys.tolist())
    assert np.allclose(np.sort(few.offsets, axis=1), np.sort(again.offsets, axis=1))



def test_table_arrays_are_float_and_ids_int64_even_for_integer_or_no_input():
    table = NeighbourTable.build([_nb(1, [1, 0, -2])], 0.0, 0.5, 2)
    int_table = NeighbourTable.build(
        [NeighbourObservation(1, np.array([1, 0, -2]), np.array([1, 0, 0]))], 0.0, 0.5, 2)
    assert int_table.pos_ned_m.dtype == np.float64
    assert int_table.vel_ned_m_s.dtype == np.float64
    assert table.ids.dtype == np.int64
    assert NeighbourTable.build([], 0.0, 0.5, 2).ids.dtype == np.int64
    _, radius, height = predict_obstacles(
        [ObstacleObservation(np.zeros(3), np.zeros(3), 1, 2)], np.array([0.5]))
    assert radius.dtype == np.float64
    assert height.dtype == np.float64



def test_shortlist_and_selection_break_ties_by_index_on_long_arrays():
    """Beyond 16 entries NumPy's default sort is not stable; the rule is 'ties to the lower
    index' (checked against sorting (value, index) pairs)."""
    rng = np.random.default_rng(2)
    for _ in range(5):
        d = rng.integers(0, 3, 30).astype(float)
        want = sorted(sorted(range(30), key=lambda i: (d[i], i))[:7])
        assert shortlist(d, 7).tolist() == want
    margins = [float(x) for x in rng.integers(1, 4, 24)]
    cand = _candidates(margins, [1.0] * 24, list(range(100, 124)))
    ps = select_planes(cand, np.zeros((2, 3)), max_planes=5, range_m=6.0)
    order = sorted(range(24), key=lambda i: (margins[i], i))[:5]
    assert ps.keys.tolist() == [100 + i for i in order]



def test_only_the_nearest_neighbours_compete_for_slots():
    """max_planes 1 → the 2 nearest are built: a stacked neighbour with the smallest plane
    margin but third by distance gets no plane."""
    p = np.tile([0.0, 0.0, -5.0], (2, 1))
    nbs = [_nb(1, [0.9, 0.0, -5.0]),  # dist 0.9, margin 0.9 − 0.45 = 0.45
           _nb(2, [0.0, 0.95, -5.0]),  # dist 0.95, margin 0.5
           _nb(3, [0.0, 0.0, -6.0])]  # dist 1.0, stacked: margin 1.0 − 0.8 = 0.2
    ps = build_planes(p, 0.0, 0.1, [], nbs, SPEC, 0.3, 0.1, 1, 6.0)
    assert ps.keys.tolist() == [NEIGHBOUR_KEY_BASE + 1]
    alone = build_planes(p, 0.0, 0.1, [], nbs[2:], SPEC, 0.3, 0.1, 1, 6.0)
    assert alone.keys.tolist() == [NEIGHBOUR_KEY_BASE + 3]
