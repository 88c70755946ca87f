"""The multi-vehicle verifier catches deliberately bad plans: a mid-air collision, a vertical
stack inside the downwash zone, a tree strike and a moving-obstacle strike (budget: < 2 s)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.global_planning.multi.timing import Parametrisation, trajectories
from gcs.global_planning.multi.verify import verify
from gcs.model.geometry import Cylinder
from gcs.model.separation import SeparationSpec
from gcs.model.world import Bounds, MovingObstacle, PathMode, World

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
WORLD = World(Bounds(np.array([-20.0, -20, -10]), np.array([20.0, 20, 0])))


def _lines(a, b, steps=20, tick_s=0.5):
    a, b = np.asarray(a, float), np.asarray(b, float)
    s = np.linspace(0, 1, steps + 1)
    knots = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]
    return trajectories(0.0, tick_s, knots, Parametrisation.SMOOTH)


def test_crossing_collision_is_found_with_pair_and_time():
    trajs = _lines([[-5, 0, -3], [0, -5, -3], [5, 5, -3]], [[5, 0, -3], [0, 5, -3], [5, 6, -3]])
    v = verify(trajs, SPEC, WORLD)
    assert not v.ok
    assert [(c.i, c.j) for c in v.conflicts] == [(0, 1)]
    assert v.conflicts[0].t_s == pytest.approx(5.0, abs=0.03)  # both at the origin at t = 5 s
    assert v.min_ratio < 0.05
    assert v.min_ratio_pair == (0, 1)


def test_vertical_stack_inside_downwash_is_a_conflict_and_outside_is_not():
    near = _lines([[0, 0, -2], [0, 0, -3.4]], [[5, 0, -2], [5, 0, -3.4]])
    far = _lines([[0, 0, -2], [0, 0, -3.6]], [[5, 0, -2], [5, 0, -3.6]])
    vn, vf = verify(near, SPEC, WORLD), verify(far, SPEC, WORLD)
    assert not vn.ok
    assert vn.min_ratio == pytest.approx(1.4 / 1.5)
    assert vf.ok
    assert vf.min_ratio == pytest.approx(1.6 / 1.5)


def test_static_and_moving_obstacle_strikes_are_reported():
    tree = Cylinder(np.array([0.0, 0.0]), 0.5, z_top_ned_m=-12.0)
    ball = MovingObstacle("ball", 0.5, np.array([[10.0, -5, -3], [10.0, 5, -3]]), 1.0,
                          PathMode.STOP)
    world = World(WORLD.bounds, (tree,), (ball,))
    # Vehicle 0 flies through the tree; vehicle 1 meets the ball at (10, 0) at t = 5 s.
    trajs = _lines([[-5, 0, -3], [10, -10, -3]], [[5, 0, -3], [10, 10, -3]])
    v = verify(trajs, SPEC, world)
    assert not v.ok
    assert not v.conflicts
    hits = {(c.vehicle, c.obstacle) for c in v.clearance_violations}
    assert hits == {(0, "static"), (1, "ball")}
    ball_hit = next(c for c in v.clearance_violations if c.obstacle == "ball")
    assert ball_hit.t_s == pytest.approx(5.0, abs=0.05)
    assert ball_hit.clearance_m < 0
    assert v.min_static_clearance_m == pytest.approx(-0.5, abs=1e-6)


def test_leaving_the_bounds_is_reported():
    trajs = _lines([[0, 0, -3]], [[25, 0, -3]])
    assert verify(trajs, SPEC, WORLD).out_of_bounds == (0,)
