"""Multi-vehicle planning on small hand-made grids: crossings, swaps, waits, downwash, priority
raising, and the exactness of the conflict rule in continuous time (budget: ~10 s)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.global_planning.multi.cells import segment_conflict
from gcs.global_planning.multi.prioritized import MultiPlanner, MultiStatus, plan_prioritized
from gcs.global_planning.multi.reservations import ReservationTable
from gcs.global_planning.multi.sipp import sipp
from gcs.global_planning.multi.timing import Parametrisation
from gcs.global_planning.multi.verify import verify
from tests.gcs.multi_helpers import SPEC, open_grid, sep, trajs_of, world_of


def _independent(grid, starts, goals):
    """Each vehicle's own A* path on the static grid (an empty reservation table)."""
    empty = ReservationTable(grid, sep())
    return [sipp(grid, empty, s, g).cells for s, g in zip(starts, goals, strict=True)]


def test_crossing_paths_collide_alone_and_are_separated_by_the_multi_planner():
    # The paper's conflict experiment: two vehicles whose straight paths cross mid-way.
    grid = open_grid(21, 21, 3)
    starts, goals = [(0, 10, 1), (10, 0, 1)], [(20, 10, 1), (10, 20, 1)]
    alone = verify(trajs_of(grid, _independent(grid, starts, goals)), SPEC, world_of(grid))
    assert alone.conflicts
    assert alone.min_ratio < 0.1
    assert (alone.conflicts[0].i, alone.conflicts[0].j) == (0, 1)
    assert abs(alone.conflicts[0].t_s - 10 * 0.5) < 0.2  # they meet at tick 10
    plan = plan_prioritized(grid, sep(), starts, goals)
    assert plan.status is MultiStatus.SOLVED
    together = verify(trajs_of(grid, [p.cells for p in plan.paths]), SPEC, world_of(grid))
    assert together.ok
    assert together.min_ratio >= 1.0
    assert plan.sum_of_costs >= plan.lower_bound_sum == 40


def _corridor_with_niche():
    """One layer: a 1-wide corridor along x (y = 3) with a 2-deep niche at x = 10 (y = 4, 5)."""
    occ = np.ones((15, 7, 1), bool)
    occ[:, 3, 0] = False
    occ[10, 4:6, 0] = False
    return open_grid(15, 7, 1, occ)


def test_swap_in_a_corridor_uses_the_niche():
    grid = _corridor_with_niche()
    starts, goals = [(0, 3, 0), (14, 3, 0)], [(14, 3, 0), (0, 3, 0)]
    alone = verify(trajs_of(grid, _independent(grid, starts, goals)), SPEC, world_of(grid))
    assert alone.conflicts  # head-on in the corridor
    plan = plan_prioritized(grid, sep(), starts, goals)
    assert plan.status is MultiStatus.SOLVED
    paths = [p.cells for p in plan.paths]
    assert (10, 5, 0) in paths[1]  # the second vehicle steps fully into the niche
    assert verify(trajs_of(grid, paths), SPEC, world_of(grid)).ok


def test_a_vehicle_waits_when_its_only_route_is_taken():
    # A cross of 1-wide corridors: vehicle 0 runs west→east along y = 6 (planned first, the
    # longer path); vehicle 1 must cross northwards through the same junction at the same time.
    occ = np.ones((13, 13, 1), bool)
    occ[:, 6, 0] = False
    occ[6, :, 0] = False
    grid = open_grid(13, 13, 1, occ)
    starts, goals = [(0, 6, 0), (6, 1, 0)], [(12, 6, 0), (6, 12, 0)]
    plan = plan_prioritized(grid, sep(), starts, goals)
    assert plan.status is MultiStatus.SOLVED
    assert plan.order == (0, 1)
    p1 = plan.paths[1].cells
    waits = sum(1 for a, b in itertools.pairwise(p1) if a == b)
    assert waits >= 1
    assert plan.paths[1].arrival > plan.lower_bounds[1]
    assert verify(trajs_of(grid, [p.cells for p in plan.paths]), SPEC, world_of(grid)).ok


def test_vertical_neighbours_keep_the_downwash_distance():
    # Opposite directions in a vertical slot one cell wide (no sideways dodge), 1.0 m apart
    # vertically (< 1.5 m): passing straight over each other would break the downwash rule.
    grid = open_grid(17, 1, 10)
    starts, goals = [(0, 0, 4), (16, 0, 6)], [(16, 0, 4), (0, 0, 6)]
    plan = plan_prioritized(grid, sep(), starts, goals)
    assert plan.status is MultiStatus.SOLVED
    trajs = trajs_of(grid, [p.cells for p in plan.paths])
    t = np.linspace(0, trajs[0].t_end_s, 2000)
    a, b = trajs[0].positions_at(t), trajs[1].positions_at(t)
    horiz = np.hypot(*(a - b)[:, :2].T)
    close = horiz < SPEC.horizontal_m
    assert close.any()  # they do pass over each other …
    assert np.all(np.abs(a - b)[close, 2] >= SPEC.vertical_m - 1e-9)  # … ≥ 1.5 m apart
    assert verify(trajs, SPEC, world_of(grid)).ok


def test_priority_raising_rescues_a_vehicle_the_fixed_order_loses():
    # Vehicle 1 sits in a dead-end corridor and must get out west; vehicle 0 (longer path, so
    # first in the longest-first order) drives to the corridor's end and would trap it.
    occ = np.ones((20, 11, 1), bool)
    occ[0:5, :, 0] = False
    occ[5:, 5, 0] = False
    grid = open_grid(20, 11, 1, occ)
    starts, goals = [(1, 5, 0), (10, 5, 0)], [(19, 5, 0), (2, 1, 0)]
    fixed = plan_prioritized(grid, sep(), starts, goals, planner=MultiPlanner.SPACETIME_ASTAR)
    assert fixed.status is MultiStatus.PARTIAL
    assert fixed.failed == (1,)
    assert fixed.paths[1] is None  # reported, not a colliding path
    raised = plan_prioritized(grid, sep(), starts, goals)
    assert raised.status is MultiStatus.SOLVED
    assert raised.rounds >= 2
    assert raised.order[0] == 1
    assert verify(trajs_of(grid, [p.cells for p in raised.paths]), SPEC, world_of(grid)).ok


def test_unreachable_goal_is_reported_not_planned():
    occ = np.zeros((8, 8, 1), bool)
    occ[4, :, 0] = True  # a wall
    grid = open_grid(8, 8, 1, occ)
    plan = plan_prioritized(grid, sep(), [(0, 0, 0), (0, 7, 0)], [(7, 0, 0), (2, 7, 0)])
    assert plan.failed == (0,)
    assert plan.paths[0] is None
    assert plan.paths[1] is not None


# ---- the conflict rule is exact in continuous time ------------------------------------------

def test_segment_conflict_matches_dense_sampling():
    rng = np.random.default_rng(3)
    d0 = rng.integers(-5, 6, (1500, 3)).astype(float)
    delta = rng.integers(-2, 3, (1500, 3)).astype(float)
    got = segment_conflict(d0, delta, 1.6, 3.0)
    s = np.linspace(0, 1, 1001)
    p = d0[:, None, :] + s[None, :, None] * delta[:, None, :]
    inside = (np.hypot(p[..., 0], p[..., 1]) < 1.6) & (np.abs(p[..., 2]) < 3.0)
    sampled = inside.any(axis=1)
    # Sampling can only miss grazing hits, never invent them.
    assert not np.any(sampled & ~got)
    assert np.mean(got != sampled) < 0.005


# deadline=None: the first example JIT-compiles numba kernels (heuristic BFS, move check) when
# their cache is cold: 4.7 s measured; the others plan up to 6 vehicles in 0.3-0.7 s each.
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(3, 6))
def test_planned_paths_are_separated_in_continuous_time(seed, n):
    # Random starts/goals on a crowded open grid; zero planning margin, so only the exactness
    # of the rule keeps the (EXACT-parametrised) trajectories separated.
    rng = np.random.default_rng(seed)
    grid = open_grid(12, 12, 8)
    cells = [(int(x), int(y), int(z)) for x in range(0, 12, 2) for y in range(0, 12, 2)
             for z in (0, 4)]
    pick = rng.choice(len(cells), 2 * n, replace=False)
    starts, goals = [cells[i] for i in pick[:n]], [cells[i] for i in pick[n:]]
    plan = plan_prioritized(grid, sep(0.0), starts, goals, time_budget_s=10)
    # An open grid with distinct start and goal cells: every vehicle gets a path.
    assert plan.status is MultiStatus.SOLVED, plan.failed
    assert plan.failed == ()
    paths = [p.cells for p in plan.paths]
    assert [(c[0], c[-1]) for c in paths] == list(zip(starts, goals, strict=True))
    v = verify(trajs_of(grid, paths, Parametrisation.EXACT), SPEC, world_of(grid),
               sample_dt_s=0.01)
    assert v.min_ratio >= 1.0 - 1e-9, v.conflicts[:3]
