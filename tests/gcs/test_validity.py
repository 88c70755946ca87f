"""Validity checker: exact points against the primitives, clear messages, and the
problem/param types. Segments against an exact geometric oracle: test_segment_oracle.py."""

import numpy as np
import pytest
from hypothesis import strategies as st

from gcs.global_planning.problem import (
    ConfigurablePlanner,
    ParamSpec,
    PlannerStatus,
    PlanningInputError,
    PlanningProblem,
    PlanResult,
    PlanStats,
)
from gcs.global_planning.validity import ValidityChecker, check_endpoints
from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.world import Bounds, World

WORLD = World(
    Bounds([-10.0, -10.0, -8.0], [10.0, 10.0, 0.0]),
    (
        Box([-1.0, -0.5, -3.0], [1.0, 0.5, 0.0]),
        Cylinder([4.0, -3.0], 0.6, z_top_ned_m=-5.0, z_bottom_ned_m=0.0),
        Sphere([-4.0, 4.0, -3.0], 1.2),
    ),
)
CLEAR = 0.3
coord = st.floats(-9.9, 9.9, allow_nan=False)
down = st.floats(-7.9, -0.1, allow_nan=False)
point = st.tuples(coord, coord, down).map(np.array)


def test_is_valid_matches_signed_distances_exactly():
    rng = np.random.default_rng(0)
    p = rng.uniform([-12, -12, -9], [12, 12, 1], size=(5000, 3))
    chk = ValidityChecker(WORLD, CLEAR)
    d = np.min([o.signed_distance(p) for o in WORLD.obstacles], axis=0)
    inside = WORLD.bounds.contains(p)
    np.testing.assert_array_equal(chk.is_valid(p), inside & (d >= CLEAR))
    np.testing.assert_allclose(chk.clearance(p), d)


def test_segment_through_a_thin_gap_is_rejected_even_with_valid_ends():
    chk = ValidityChecker(WORLD, CLEAR)
    a, b = np.array([0.0, -3.0, -1.0]), np.array([0.0, 3.0, -1.0])  # crosses the box
    assert chk.is_valid(np.stack([a, b])).all()
    assert not chk.segment_valid(a, b)
    # Over the box top (z = -3) with 0.35 m to spare it is valid; with 0.25 m it is not.
    assert chk.segment_valid([0.0, -3.0, -3.35], [0.0, 3.0, -3.35])
    assert not chk.segment_valid([0.0, -3.0, -3.25], [0.0, 3.0, -3.25])


def test_batched_segments_agree_with_single_checks():
    rng = np.random.default_rng(3)
    a = rng.uniform([-9, -9, -7], [9, 9, -0.5], size=(60, 3))
    b = rng.uniform([-9, -9, -7], [9, 9, -0.5], size=(60, 3))
    chk = ValidityChecker(WORLD, CLEAR)
    batch = chk.segments_valid(a, b)
    single = np.array([chk.segment_valid(x, y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_array_equal(batch, single)
    assert batch.any()
    assert not batch.all()


def test_invalid_endpoints_give_status_and_reason():
    chk = ValidityChecker(WORLD, CLEAR)
    inside = PlanningProblem(WORLD, [0.0, 0.0, -1.0], [8.0, 8.0, -2.0], clearance_m=CLEAR)
    res = check_endpoints(inside, chk, 0.0)
    assert res.status is PlannerStatus.INVALID_START
    assert "inside obstacle #0 (Box" in res.message
    near = PlanningProblem(WORLD, [8.0, 8.0, -2.0], [4.0, -2.2, -1.0], clearance_m=CLEAR)
    res = check_endpoints(near, chk, 0.0)
    assert res.status is PlannerStatus.INVALID_GOAL
    assert "0.200 m from obstacle #1 (Cylinder" in res.message
    out = PlanningProblem(WORLD, [8.0, 8.0, -9.0], [1.0, 1.0, -1.0], clearance_m=CLEAR)
    res = check_endpoints(out, chk, 0.0)
    assert res.status is PlannerStatus.INVALID_START
    assert "down -9.000 m < min -8.000 m" in res.message
    ok = PlanningProblem(WORLD, [8.0, 8.0, -2.0], [-8.0, -8.0, -2.0], clearance_m=CLEAR)
    assert check_endpoints(ok, chk, 0.0) is None


def test_problem_rejects_bad_fields_by_name():
    with pytest.raises(PlanningInputError, match="start_ned_m must be finite"):
        PlanningProblem(WORLD, [np.nan, 0, 0], [1, 1, -1])
    with pytest.raises(PlanningInputError, match="goal_ned_m must be 3 numbers"):
        PlanningProblem(WORLD, [0, 0, -1], [1, 1])
    with pytest.raises(PlanningInputError, match="clearance_m must be"):
        PlanningProblem(WORLD, [0, 0, -1], [1, 1, -1], clearance_m=-0.1)
    with pytest.raises(PlanningInputError, match="time_limit_s must be"):
        PlanningProblem(WORLD, [0, 0, -1], [1, 1, -1], time_limit_s=0)


class _Toy(ConfigurablePlanner):
    name = "toy"
    PARAMS = (
        ParamSpec("step_m", float, 0.5, (0.01, 5.0), "steer step"),
        ParamSpec("iterations", int, 500, (1, None), "iterations"),
        ParamSpec("mode", str, "a", ("a", "b"), "mode"),
        ParamSpec("flag", bool, False, None, "flag"),
    )


def test_param_specs_validate_overrides():
    toy = _Toy(step_m=1, iterations=20)
    assert toy.config == {"step_m": 1.0, "iterations": 20, "mode": "a", "flag": False}
    assert [s.name for s in _Toy.params()] == ["step_m", "iterations", "mode", "flag"]
    with pytest.raises(PlanningInputError, match=r"unknown parameter\(s\) \['stepm'\]"):
        _Toy(stepm=1.0)
    with pytest.raises(PlanningInputError, match=r"step_m must be in \[0.01, 5.0\]"):
        _Toy(step_m=9.0)
    with pytest.raises(PlanningInputError, match="iterations must be an integer"):
        _Toy(iterations=2.5)
    with pytest.raises(PlanningInputError, match="must be one of"):
        _Toy(mode="c")
    with pytest.raises(PlanningInputError, match="true/false"):
        _Toy(flag=1)


def test_results_keep_status_and_path_invariants():
    stats = PlanStats(time_s=0.1)
    r = PlanResult.success(PlannerStatus.EXACT, [[0, 0, 0], [3, 4, 0]], stats)
    assert r.cost_m == pytest.approx(5.0)
    assert r.solved
    f = PlanResult.failure(PlannerStatus.NO_PATH, "walled in", stats)
    assert f.path_ned_m.shape == (0, 3)
    assert f.cost_m == np.inf
    assert not f.solved
    with pytest.raises(ValueError, match="non-solved"):
        PlanResult.failure(PlannerStatus.EXACT, "x", stats)


def _crowded_world(seed: int) -> World:
    rng = np.random.default_rng(seed)
    shapes = []
    for _ in range(30):
        c = rng.uniform([-9, -9, -7], [9, 9, -1])
        kind = rng.integers(3)
        if kind == 0:
            half = rng.uniform(0.1, 1.0, 3)
            shapes.append(Box(c - half, c + half))
        elif kind == 1:
            shapes.append(Cylinder(c[:2], rng.uniform(0.1, 0.8), z_top_ned_m=c[2] - 1.0,
                                   z_bottom_ned_m=c[2] + 1.0))
        else:
            shapes.append(Sphere(c, rng.uniform(0.1, 1.0)))
    return World(WORLD.bounds, tuple(shapes))


@pytest.mark.parametrize("cap", [0.05, 0.5, 3.0, 50.0])
def test_capped_margin_of_big_batches_equals_brute_force(cap):
    """Big batches take the spatially chunked path; the capped value must not change."""
    world = _crowded_world(5)
    chk = ValidityChecker(world, CLEAR)
    rng = np.random.default_rng(1)
    p = rng.uniform([-10, -10, -8], [10, 10, 0], size=(3000, 3))
    d = np.min([o.signed_distance(p) for o in world.obstacles], axis=0) - CLEAR
    expected = np.minimum(np.minimum(d, world.bounds.distance_inside(p)), cap)
    np.testing.assert_allclose(chk.margin(p, cap), expected, rtol=0, atol=1e-12)
