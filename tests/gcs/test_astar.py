"""Grid A*: optimal against an independent Dijkstra (scipy csgraph on the same 26-connected
graph and corner rule), numba and reference agree, deterministic; the planner's statuses
and the exact clearance of every returned segment."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gcs.global_planning.astar import AStarPlanner, grid_astar, octile_m
from gcs.global_planning.problem import PlannerStatus, PlanningProblem
from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import Box, Cylinder
from gcs.model.world import Bounds, World


def _allowed_moves(free: np.ndarray):
    """Yield (from_flat, to_flat, length) for every move allowed by the corner rule, written
    from the definition: c → c+d needs every voxel of the box spanned by c and c+d free."""
    shape = np.array(free.shape)
    flat = np.arange(free.size).reshape(free.shape)
    for d in itertools.product((-1, 0, 1), repeat=3):
        if not any(d):
            continue
        lo = np.maximum(0, -np.array(d))
        hi = shape - np.maximum(0, np.array(d))
        src = tuple(slice(lo[a], hi[a]) for a in range(3))
        ok = np.ones(tuple(hi - lo), bool)
        for e in itertools.product(*[(0, x) if x else (0,) for x in d]):
            ok &= free[tuple(slice(lo[a] + e[a], hi[a] + e[a]) for a in range(3))]
        dst = tuple(slice(lo[a] + d[a], hi[a] + d[a]) for a in range(3))
        yield flat[src][ok], flat[dst][ok], float(np.sqrt(np.abs(d).sum()))


def _dijkstra_cost(free: np.ndarray, start, goal) -> float:
    rows, cols, w = [], [], []
    for a, b, length in _allowed_moves(free):
        rows.append(a)
        cols.append(b)
        w.append(np.full(len(a), length))
    n = free.size
    graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n, n)).tocsr()
    s = np.ravel_multi_index(tuple(start), free.shape)
    g = np.ravel_multi_index(tuple(goal), free.shape)
    return float(dijkstra(graph, indices=s)[g])


def _move_ok(free: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    d = b - a
    if np.abs(d).max() != 1:
        return False
    return all(free[tuple(a + np.array(e))]
               for e in itertools.product(*[(0, x) if x else (0,) for x in d]))


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 100_000), density=st.floats(0.05, 0.45),
       nx=st.integers(3, 14), ny=st.integers(3, 14), nz=st.integers(1, 6))
def test_astar_cost_equals_dijkstra_on_random_grids(seed, density, nx, ny, nz):
    rng = np.random.default_rng(seed)
    occ = rng.random((nx, ny, nz)) < density
    free_cells = np.argwhere(~occ)
    if len(free_cells) < 2:
        return
    start, goal = free_cells[rng.choice(len(free_cells), 2, replace=False)]
    expected = _dijkstra_cost(~occ, start, goal)
    got = grid_astar(occ, start, goal)
    if np.isinf(expected):
        assert got.status is PlannerStatus.NO_PATH
        return
    assert got.status is PlannerStatus.EXACT
    assert got.cost_cells == pytest.approx(expected, abs=1e-9)
    cells = got.cells
    np.testing.assert_array_equal(cells[0], start)
    np.testing.assert_array_equal(cells[-1], goal)
    assert all(_move_ok(~occ, a, b) for a, b in itertools.pairwise(cells))
    steps = np.linalg.norm(np.diff(cells, axis=0), axis=1).sum()
    assert steps == pytest.approx(got.cost_cells, abs=1e-9)
    # The reference implementation expands the same nodes in the same order.
    ref = grid_astar(occ, start, goal, backend="python")
    np.testing.assert_array_equal(ref.cells, cells)
    assert ref.expansions == got.expansions


def test_no_corner_cutting_between_two_diagonal_blocks():
    occ = np.zeros((2, 2, 1), bool)
    occ[1, 0, 0] = True  # one face neighbour of the diagonal move (0,0)->(1,1) is blocked
    res = grid_astar(occ, [0, 0, 0], [1, 1, 0])
    assert res.status is PlannerStatus.EXACT
    assert res.cost_cells == pytest.approx(2.0)  # around, not √2 through the corner
    occ[0, 1, 0] = True
    assert grid_astar(occ, [0, 0, 0], [1, 1, 0]).status is PlannerStatus.NO_PATH


def test_octile_is_the_free_grid_distance():
    occ = np.zeros((9, 7, 5), bool)
    rng = np.random.default_rng(4)
    for _ in range(10):
        a, b = (np.array([rng.integers(n) for n in occ.shape]) for _ in range(2))
        got = grid_astar(occ, a, b)
        assert got.cost_cells == pytest.approx(octile_m(a, b)[0])


def test_astar_is_deterministic_with_many_equal_cost_paths():
    occ = np.zeros((12, 12, 4), bool)
    occ[4:8, 2:10, :3] = True
    runs = [grid_astar(occ, [0, 0, 0], [11, 11, 0]) for _ in range(3)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.cells, runs[0].cells)


# ----------------------------------------------------------------------------- planner

FOREST = World(
    Bounds([0.0, 0.0, -6.0], [20.0, 12.0, 0.0]),
    (
        *(Cylinder([x, y], 0.5, z_top_ned_m=-5.0, z_bottom_ned_m=0.0)
          for x, y in [(4, 3), (6, 8), (9, 5), (12, 2), (12, 9), (15, 6), (17, 3)]),
        Box([7.0, 0.0, -6.0], [7.6, 10.0, -2.5]),
    ),
)


def test_planner_path_keeps_exact_clearance_on_every_segment():
    planner = AStarPlanner(resolution_m=0.25)
    problem = PlanningProblem(FOREST, [1.0, 1.0, -1.5], [19.0, 11.0, -1.5], clearance_m=0.35)
    res = planner.solve(problem)
    assert res.status is PlannerStatus.EXACT
    np.testing.assert_allclose(res.path_ned_m[0], problem.start_ned_m)
    np.testing.assert_allclose(res.path_ned_m[-1], problem.goal_ned_m)
    chk = ValidityChecker(FOREST, 0.35)
    assert chk.segments_valid(res.path_ned_m[:-1], res.path_ned_m[1:]).all()
    for a, b in zip(res.path_ned_m[:-1], res.path_ned_m[1:], strict=True):
        n = int(np.linalg.norm(b - a) / 5e-4) + 2  # exact margins at 0.5 mm spacing
        assert chk.margin(a + np.linspace(0, 1, n)[:, None] * (b - a)).min() >= 0.0
    assert res.cost_m >= problem.straight_line_m
    assert res.stats.expansions > 0
    again = planner.solve(problem)
    np.testing.assert_array_equal(again.path_ned_m, res.path_ned_m)


def test_planner_status_codes_for_impossible_problems():
    planner = AStarPlanner(resolution_m=0.25)
    in_tree = PlanningProblem(FOREST, [4.1, 3.0, -1.0], [19.0, 11.0, -1.5], clearance_m=0.35)
    res = planner.solve(in_tree)
    assert res.status is PlannerStatus.INVALID_START
    assert "Cylinder" in res.message
    outside = PlanningProblem(FOREST, [1.0, 1.0, -1.5], [19.0, 13.0, -1.5], clearance_m=0.35)
    res = planner.solve(outside)
    assert res.status is PlannerStatus.INVALID_GOAL
    assert "east 13.000 m > max 12.000 m" in res.message
    # A goal inside a closed hollow box: valid point, no path.
    lo, hi, t = np.array([14.0, 6.0, -4.0]), np.array([18.0, 10.0, -0.5]), 0.3
    walls = [Box(lo, [hi[0], hi[1], lo[2] + t]), Box([lo[0], lo[1], hi[2] - t], hi),
             Box(lo, [lo[0] + t, hi[1], hi[2]]), Box([hi[0] - t, lo[1], lo[2]], hi),
             Box(lo, [hi[0], lo[1] + t, hi[2]]), Box([lo[0], hi[1] - t, lo[2]], hi)]
    cage = World(Bounds([0.0, 0.0, -6.0], [20.0, 12.0, 0.0]), tuple(walls))
    enclosed = PlanningProblem(cage, [1.0, 1.0, -1.5], [16.0, 8.0, -2.2], clearance_m=0.3)
    res = planner.solve(enclosed)
    assert res.status is PlannerStatus.NO_PATH
    assert "not connected" in res.message


def test_planner_times_out_on_a_tiny_budget():
    walls = tuple(Box([x, 0.0 if k % 2 else 1.0, -6.0], [x + 0.3, 11.0 if k % 2 else 12.0, 0.0])
                  for k, x in enumerate(np.arange(2.0, 19.0, 1.5)))
    maze = World(Bounds([0.0, 0.0, -6.0], [20.0, 12.0, 0.0]), walls)
    problem = PlanningProblem(maze, [0.5, 6.0, -3.0], [19.8, 6.0, -3.0], clearance_m=0.2,
                              time_limit_s=1e-4)
    res = AStarPlanner(resolution_m=0.2, backend="python").solve(problem)
    assert res.status is PlannerStatus.TIMEOUT
    assert res.stats.expansions >= 4096


def test_planner_parameters_are_declared_and_validated():
    names = [p.name for p in AStarPlanner.params()]
    assert names == ["resolution_m", "extra_margin_m", "connect_radius_cells", "backend"]
    with pytest.raises(ValueError, match=r"resolution_m must be in \[0.02, 0.5\]"):
        AStarPlanner(resolution_m=0.8)
    with pytest.raises(ValueError, match="backend must be one of"):
        AStarPlanner(backend="cuda")
    planner = AStarPlanner(resolution_m=0.5, extra_margin_m=0.1)
    assert planner.inflation_m(0.3) == pytest.approx(0.3 + 0.1 + 0.5 * np.sqrt(3) / 2)
