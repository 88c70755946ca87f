"""Any-angle smoothing: never longer, clearance kept against the exact primitives, grid
corners removed (straight line when it is free), and the smoothed A* planner."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.global_planning.astar import AStarPlanner
from gcs.global_planning.problem import (
    PlannerStatus,
    PlanningProblem,
    drop_collinear,
    path_length_m,
)
from gcs.global_planning.smoothing import SmoothedAStarPlanner, smooth_path
from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import Box, Cylinder
from gcs.model.world import Bounds, World

BOUNDS = Bounds([0.0, 0.0, -6.0], [20.0, 12.0, 0.0])


def _forest(seed: int) -> World:
    rng = np.random.default_rng(seed)
    trees = [Cylinder(rng.uniform([3, 1], [17, 11]), rng.uniform(0.3, 0.8),
                      z_top_ned_m=-5.5, z_bottom_ned_m=0.0) for _ in range(10)]
    return World(BOUNDS, tuple(trees))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_smoothing_is_shorter_and_keeps_exact_clearance(seed):
    world = _forest(seed)
    problem = PlanningProblem(world, [0.6, 0.6, -2.0], [19.4, 11.4, -2.5], clearance_m=0.3)
    raw = AStarPlanner(resolution_m=0.3).solve(problem)
    if not raw.solved:
        assert raw.status in (PlannerStatus.INVALID_START, PlannerStatus.INVALID_GOAL,
                              PlannerStatus.NO_PATH)
        return
    chk = ValidityChecker(world, 0.3)
    smooth = smooth_path(raw.path_ned_m, chk)
    np.testing.assert_allclose(smooth[0], raw.path_ned_m[0])
    np.testing.assert_allclose(smooth[-1], raw.path_ned_m[-1])
    assert path_length_m(smooth) <= raw.cost_m + 1e-9
    assert path_length_m(smooth) >= problem.straight_line_m - 1e-9
    assert len(smooth) < len(raw.path_ned_m)
    # Oracle: exact margins at 0.5 mm spacing along every smoothed segment are all ≥ 0.
    for a, b in itertools.pairwise(smooth):
        n = int(np.linalg.norm(b - a) / 5e-4) + 2
        assert chk.margin(a + np.linspace(0, 1, n)[:, None] * (b - a)).min() >= 0.0


def test_free_straight_line_is_recovered_exactly():
    world = World(BOUNDS, (Cylinder([10.0, 2.0], 0.5, z_top_ned_m=-5.0, z_bottom_ned_m=0.0),))
    problem = PlanningProblem(world, [1.0, 9.0, -2.0], [18.7, 7.3, -3.1], clearance_m=0.3)
    res = SmoothedAStarPlanner(resolution_m=0.25).solve(problem)
    assert res.status is PlannerStatus.EXACT
    assert res.cost_m == pytest.approx(problem.straight_line_m, rel=1e-12)
    assert len(res.path_ned_m) == 2
    assert res.stats.extra["grid_path_m"] > res.cost_m


def _taut_length_round_wall_end(s, g, c1, c2, r):
    """Shortest planar path s → g round the far side of the segment c1–c2 inflated by r:
    tangent to the circle at c1, arc, straight c1→c2 offset by r, arc, tangent to g."""
    def tangent_and_angle(p, c):
        dist = np.linalg.norm(p - c)
        return np.sqrt(dist**2 - r**2), np.arccos(r / dist)

    t1, beta1 = tangent_and_angle(s, c1)
    t2, beta2 = tangent_and_angle(g, c2)
    up = np.array([0.0, 1.0])  # the wall end points towards +east (index 1)
    ang1 = np.arccos((s - c1) @ up / np.linalg.norm(s - c1))
    ang2 = np.arccos((g - c2) @ up / np.linalg.norm(g - c2))
    arcs = r * ((ang1 - beta1) + (ang2 - beta2))
    return t1 + t2 + arcs + np.linalg.norm(c2 - c1)


def test_corner_around_a_wall_is_within_a_percent_of_the_taut_path():
    wall = Box([9.0, 0.0, -6.0], [10.0, 8.0, 0.0])
    world = World(BOUNDS, (wall,))
    problem = PlanningProblem(world, [2.0, 2.0, -3.0], [18.0, 2.0, -3.0], clearance_m=0.4)
    res = SmoothedAStarPlanner(resolution_m=0.25).solve(problem)
    assert res.solved
    taut = _taut_length_round_wall_end(np.array([2.0, 2.0]), np.array([18.0, 2.0]),
                                       np.array([9.0, 8.0]), np.array([10.0, 8.0]), 0.4)
    assert taut - 1e-6 <= res.cost_m <= 1.01 * taut
    assert res.cost_m < 0.98 * res.stats.extra["grid_path_m"]
    chk = ValidityChecker(world, 0.4)
    assert chk.path_valid(res.path_ned_m)


def test_drop_collinear_and_invalid_input():
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [2, 0.5, 0]], float)
    np.testing.assert_array_equal(drop_collinear(p), p[[0, 3, 4, 5]])
    world = World(BOUNDS, (Box([9.0, 0.0, -6.0], [10.0, 12.0, 0.0]),))
    with pytest.raises(ValueError, match="input segment 0"):
        smooth_path(np.array([[2.0, 2, -3], [18.0, 2, -3]]), ValidityChecker(world, 0.3))


def test_smoothing_keeps_clearance_where_a_pulled_corner_touches_the_boundary():
    """Seed 654 (found by hypothesis in CI): in the third round a segment left touching the
    clearance boundary split into pieces the checker refused. The result stays valid, shorter
    than the grid path, and keeps its clearance (0.5 mm oracle)."""
    world = _forest(654)
    problem = PlanningProblem(world, [0.6, 0.6, -2.0], [19.4, 11.4, -2.5], clearance_m=0.3)
    raw = AStarPlanner(resolution_m=0.3).solve(problem)
    assert raw.solved
    chk = ValidityChecker(world, 0.3)
    smooth = smooth_path(raw.path_ned_m, chk)
    assert chk.segments_valid(smooth[:-1], smooth[1:]).all()
    assert path_length_m(smooth) < raw.cost_m
    for a, b in itertools.pairwise(smooth):
        n = int(np.linalg.norm(b - a) / 5e-4) + 2
        assert chk.margin(a + np.linspace(0, 1, n)[:, None] * (b - a)).min() >= 0.0
