"""Baseline RRT* and the paper's M-RRT*: tree invariants, status codes, clearance, determinism.

Budget: about 8 s on the 2-core machine.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs.global_planning.mrrt_star import MRRTStar
from gcs.global_planning.problem import PlannerStatus, PlanningInputError, PlanningProblem
from gcs.global_planning.rrt_star import PointIndex, RRTStar, TreeSearch, near_radius_m
from gcs.model.geometry import Box, Cylinder, Sphere, segment_min_distance
from gcs.model.world import Bounds, World

CLEARANCE_M = 0.3
TREES_NE = [(2.0, 0.2), (3.5, -0.5), (5.0, 0.3), (3.3, 1.5), (1.6, -1.7)]


def forest() -> World:
    obstacles = [Cylinder(np.array(c), 0.3, z_top_ned_m=-3.5) for c in TREES_NE]
    obstacles.append(Box(np.array([4.0, 1.0, -3.0]), np.array([4.6, 2.5, -2.2])))
    obstacles.append(Sphere(np.array([6.0, -1.0, -2.0]), 0.5))
    return World(Bounds(np.array([-1.0, -3.0, -4.0]), np.array([8.0, 3.0, 0.0])),
                 tuple(obstacles))


def problem(**kw) -> PlanningProblem:
    args = dict(world=forest(), start_ned_m=[0.0, 0.0, -1.5], goal_ned_m=[7.0, 0.0, -1.5],
                clearance_m=CLEARANCE_M, time_limit_s=60.0)
    args.update(kw)
    return PlanningProblem(**args)


def grow(planner: RRTStar, pb: PlanningProblem, seed: int) -> TreeSearch:
    search = planner.start(pb, seed)
    assert isinstance(search, TreeSearch)
    return search


def assert_tree_consistent(search: TreeSearch) -> None:
    t = search.tree
    n = t.size
    kids = np.arange(1, n)
    par = t.parent[1:n]
    assert t.parent[0] == -1
    assert np.all((par >= 0) & (par < n))
    # Edges are real lengths, strictly positive (so parent cost < child cost: no cycles).
    np.testing.assert_allclose(t.edge_m[1:n], np.linalg.norm(t.points[kids] - t.points[par],
                                                             axis=1), rtol=0, atol=1e-12)
    assert np.all(t.edge_m[1:n] > 0)
    # After propagation every cost is exactly parent cost + edge length.
    assert np.array_equal(t.cost_m[1:n], t.cost_m[par] + t.edge_m[1:n])
    # Child lists mirror the parent array.
    for i in range(n):
        assert sorted(t.children[i]) == sorted(np.flatnonzero(t.parent[:n] == i).tolist())


def test_mrrt_rewiring_never_increases_a_cost_and_keeps_costs_consistent():
    search = grow(MRRTStar(iterations=400), problem(), seed=3)
    for _ in range(400):
        before = search.tree.cost_m[: search.tree.size].copy()
        search.iterate()
        after = search.tree.cost_m[: len(before)]
        assert np.all(after <= before + 1e-12)
        assert_tree_consistent(search)
    assert search.rewires > 20  # the property above was exercised, not vacuous
    assert search.propagated > 0


def test_baseline_never_rewires():
    search = grow(RRTStar(iterations=400), problem(), seed=3)
    for _ in range(400):
        parents = search.tree.parent[: search.tree.size].copy()
        costs = search.tree.cost_m[: search.tree.size].copy()
        search.iterate()
        assert np.array_equal(search.tree.parent[: len(parents)], parents)
        assert np.array_equal(search.tree.cost_m[: len(costs)], costs)
    assert search.rewires == 0
    assert_tree_consistent(search)


def test_same_seed_same_vertices_and_mrrt_costs_never_higher_node_by_node():
    # The sample sequence and the vertex set do not depend on the edges, so the two planners
    # grow the same vertices; by induction M-RRT*'s cost of each vertex is ≤ the baseline's.
    for seed in range(3):
        base = grow(RRTStar(iterations=250), problem(), seed)
        mod = grow(MRRTStar(iterations=250), problem(), seed)
        for _ in range(250):
            base.iterate()
            mod.iterate()
        assert np.array_equal(base.tree.points, mod.tree.points)
        assert np.all(mod.tree.cost_m[: mod.tree.size] <= base.tree.cost_m[: base.tree.size]
                      + 1e-9)


def test_mrrt_path_is_not_longer_than_baseline_over_seeds():
    # What it is: on the same seeds, per seed and on average, M-RRT*'s path ≤ RRT*'s.
    base, mod = [], []
    for seed in range(5):
        b = RRTStar(iterations=200).solve(problem(), seed)
        m = MRRTStar(iterations=200).solve(problem(), seed)
        assert b.status is m.status is PlannerStatus.EXACT
        base.append(b.cost_m)
        mod.append(m.cost_m)
        assert m.cost_m <= b.cost_m + 1e-9
    assert np.mean(mod) < np.mean(base)


@pytest.mark.parametrize("planner_cls", [RRTStar, MRRTStar])
def test_returned_segments_keep_the_clearance_from_the_exact_primitives(planner_cls):
    pb = problem()
    for seed in range(3):
        res = planner_cls(iterations=300).solve(pb, seed)
        assert res.status is PlannerStatus.EXACT
        p = res.path_ned_m
        np.testing.assert_array_equal(p[0], pb.start_ned_m)
        np.testing.assert_array_equal(p[-1], pb.goal_ned_m)
        assert res.cost_m == pytest.approx(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        assert res.cost_m >= pb.straight_line_m
        assert np.all(np.linalg.norm(np.diff(p, axis=0), axis=1) > 0)  # no repeated points
        tol = 1e-3
        for a, b in itertools.pairwise(p):
            assert np.linalg.norm(b - a) <= planner_cls().config["step_m"] + 1e-9
            for shape in pb.world.obstacles:
                # segment_min_distance is at most tol below the true minimum.
                assert segment_min_distance(shape, a, b, tol_m=tol) >= CLEARANCE_M - tol
            assert np.all(pb.world.bounds.contains(np.stack([a, b])))


@pytest.mark.parametrize("planner_cls", [RRTStar, MRRTStar])
def test_fixed_seed_is_deterministic(planner_cls):
    a = planner_cls(iterations=200).solve(problem(), 11)
    b = planner_cls(iterations=200).solve(problem(), 11)
    c = planner_cls(iterations=200).solve(problem(), 12)
    np.testing.assert_array_equal(a.path_ned_m, b.path_ned_m)
    assert a.stats.nodes == b.stats.nodes
    assert a.path_ned_m.shape != c.path_ned_m.shape or not np.array_equal(a.path_ned_m,
                                                                          c.path_ned_m)


def test_invalid_start_and_goal():
    inside_tree = [2.0, 0.2, -1.0]
    res = MRRTStar().solve(problem(start_ned_m=inside_tree), 0)
    assert res.status is PlannerStatus.INVALID_START
    assert "start" in res.message
    assert res.path_ned_m.shape == (0, 3)
    res = RRTStar().solve(problem(goal_ned_m=[9.5, 0.0, -1.5]), 0)
    assert res.status is PlannerStatus.INVALID_GOAL
    assert "north" in res.message
    assert np.isinf(res.cost_m)
    # Too close to a tree (inside the clearance, outside the trunk).
    res = RRTStar().solve(problem(goal_ned_m=[2.0, 0.2 + 0.3 + 0.1, -1.0]), 0)
    assert res.status is PlannerStatus.INVALID_GOAL


def test_approximate_when_the_goal_is_not_reached_within_the_iterations():
    res = MRRTStar(iterations=5, goal_bias=0.0).solve(problem(goal_tolerance_m=20.0), 0)
    assert res.status is PlannerStatus.APPROXIMATE
    assert res.stats.iterations == 5
    end_gap = np.linalg.norm(res.path_ned_m[-1] - np.array([7.0, 0.0, -1.5]))
    assert 0 < end_gap <= 20.0
    assert end_gap > 7.0 - 5 * 1.0 - 1e-9  # five unit steps cannot cover 7 m


def test_timeout_when_no_acceptable_path():
    res = RRTStar(iterations=5, goal_bias=0.0).solve(problem(goal_tolerance_m=0.0), 0)
    assert res.status is PlannerStatus.TIMEOUT
    assert "iteration budget" in res.message
    assert res.stats.extra["stop_reason"] == "iterations"
    res = MRRTStar(iterations=10**6).solve(problem(time_limit_s=1e-3), 0)
    assert res.status is PlannerStatus.TIMEOUT
    assert res.stats.extra["stop_reason"] == "time_limit"
    assert res.stats.iterations < 10**6


def test_parameters_are_declared_and_validated():
    names = {s.name for s in MRRTStar.params()}
    assert {"iterations", "step_m", "goal_bias", "gamma_factor", "goal_connect_m"} <= names
    with pytest.raises(PlanningInputError, match="unknown"):
        RRTStar(steps=3)
    with pytest.raises(PlanningInputError, match="goal_bias"):
        RRTStar(goal_bias=1.5)


def test_near_radius_follows_karaman_frazzoli_capped_by_the_step():
    assert near_radius_m(1, 10.0, 1.0) == 0.0
    assert near_radius_m(100, 1.0, 5.0) == pytest.approx((np.log(100) / 100) ** (1 / 3))
    assert near_radius_m(100, 100.0, 0.7) == 0.7


@pytest.mark.parametrize("batch", [1, 7, 1000])
def test_point_index_matches_brute_force(batch):
    rng = np.random.default_rng(batch)
    pts = rng.uniform(-5, 5, size=(300, 3))
    idx = PointIndex(300, batch)
    for k, p in enumerate(pts):
        idx.add(p)
        q = rng.uniform(-5, 5, 3)
        d = np.linalg.norm(pts[: k + 1] - q, axis=1)
        i, dist = idx.nearest(q)
        assert dist == pytest.approx(d.min())
        assert d[i] == pytest.approx(d.min())
        np.testing.assert_array_equal(idx.within(q, 2.0), np.flatnonzero(d <= 2.0))


def test_solve_with_tree_returns_the_same_result_and_its_tree():
    res, tree = MRRTStar(iterations=150).solve_with_tree(problem(), 4)
    np.testing.assert_array_equal(res.path_ned_m, MRRTStar(iterations=150).solve(
        problem(), 4).path_ned_m)
    assert tree.size == res.stats.nodes
    edges = tree.edges_ned_m()
    assert edges.shape == (tree.size - 1, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1),
                               tree.edge_m[1:tree.size])
    assert RRTStar().solve_with_tree(problem(start_ned_m=[2.0, 0.2, -1.0]), 0)[1] is None
