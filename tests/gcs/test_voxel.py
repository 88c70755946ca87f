"""Voxel grid: occupancy equals the brute-force centre-clearance rule, index round trips."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.global_planning.voxel import build_voxel_grid, grid_layout
from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.world import Bounds, World


def _random_world(seed: int) -> World:
    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(6):
        kind = rng.integers(3)
        c = rng.uniform([-4, -4, -5], [4, 4, -1])
        if kind == 0:
            half = rng.uniform(0.2, 1.5, 3)
            obstacles.append(Box(c - half, c + half))
        elif kind == 1:
            obstacles.append(Cylinder(c[:2], rng.uniform(0.2, 1.0), z_top_ned_m=c[2] - 2,
                                      z_bottom_ned_m=0.0))
        else:
            obstacles.append(Sphere(c, rng.uniform(0.3, 1.2)))
    return World(Bounds([-5.0, -5.0, -6.0], [5.0, 5.2, 0.0]), tuple(obstacles))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), res=st.sampled_from([0.2, 0.25, 0.37, 0.5]),
       infl=st.floats(0.0, 0.8))
def test_occupancy_is_exactly_centre_clearance_below_inflation(seed, res, infl):
    world = _random_world(seed)
    grid = build_voxel_grid(world, res, infl)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"),
                   axis=-1).reshape(-1, 3)
    centres = grid.centres(idx)
    expected = (world.static_distance(centres) < infl).reshape(grid.shape)
    np.testing.assert_array_equal(grid.occupied, expected)
    assert world.bounds.contains(centres).all()
    assert grid.occupied.any()


def test_index_round_trip_and_layout():
    world = _random_world(1)
    grid = build_voxel_grid(world, 0.3, 0.25)
    origin, shape = grid_layout(world, 0.3)
    assert shape == (33, 34, 20)  # floor(10/0.3), floor(10.2/0.3), floor(6/0.3)
    # Centred: the uncovered slab is split evenly between the two sides.
    np.testing.assert_allclose(origin, world.bounds.min_ned_m + 0.5 * (
        world.bounds.max_ned_m - world.bounds.min_ned_m - 0.3 * np.array(shape)))
    np.testing.assert_allclose(grid.origin_ned_m, origin)
    rng = np.random.default_rng(0)
    idx = np.column_stack([rng.integers(0, n, 200) for n in grid.shape])
    np.testing.assert_array_equal(grid.index_of(grid.centres(idx)), idx)
    np.testing.assert_array_equal(grid.unflat(grid.flat(idx)), idx)
    # A point near a voxel's face lands in that voxel.
    p = grid.centres(idx[:1]) + 0.49 * 0.3
    np.testing.assert_array_equal(grid.index_of(p), idx[:1])
    assert not grid.is_free(np.array([[-1, 0, 0], [0, 0, shape[2]]])).any()


def test_bad_resolution_and_inflation_are_refused():
    world = _random_world(2)
    with pytest.raises(ValueError, match=r"resolution_m must be in \(0, 0.5\]"):
        build_voxel_grid(world, 0.8, 0.1)
    with pytest.raises(ValueError, match="inflation_m must be"):
        build_voxel_grid(world, 0.25, -1.0)
