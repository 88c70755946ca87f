"""Property tests for the NED obstacle primitives, the separation spec and trajectories."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.geometry import Box, Cylinder, Sphere, segment_min_distance
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import MovingObstacle, PathMode

coord = st.floats(-5, 5, allow_nan=False)
point = st.tuples(coord, coord, coord).map(np.array)

SHAPES = [
    Box([-1.0, -0.5, -3.0], [1.0, 0.5, 0.0]),
    Cylinder([0.5, -0.5], 0.6, z_top_ned_m=-4.0, z_bottom_ned_m=0.0),
    Sphere([0.0, 1.0, -2.0], 1.2),
]


@settings(max_examples=300, deadline=None)
@given(p=point, k=st.integers(0, len(SHAPES) - 1))
def test_closest_point_lies_at_the_signed_distance(p, k):
    shape = SHAPES[k]
    d = shape.signed_distance(p)[0]
    c = shape.closest_point(p)[0]
    assert abs(np.linalg.norm(p - c) - abs(d)) < 1e-9
    # The closest point is on the surface.
    assert abs(shape.signed_distance(c)[0]) < 1e-9


@settings(max_examples=200, deadline=None)
@given(p=point, q=point, k=st.integers(0, len(SHAPES) - 1))
def test_signed_distance_is_one_lipschitz(p, q, k):
    shape = SHAPES[k]
    dp, dq = shape.signed_distance(np.stack([p, q]))
    assert abs(dp - dq) <= np.linalg.norm(p - q) + 1e-9


@settings(max_examples=100, deadline=None)
@given(a=point, b=point, k=st.integers(0, len(SHAPES) - 1))
def test_segment_distance_is_a_tight_lower_bound(a, b, k):
    shape = SHAPES[k]
    ts = np.linspace(0, 1, 4001)
    brute = shape.signed_distance(a + ts[:, None] * (b - a)).min()
    got = segment_min_distance(shape, a, b, tol_m=1e-3)
    assert got <= brute + 1e-9
    assert got >= brute - 2e-3 - np.linalg.norm(b - a) / 4000


def test_separation_rule_is_downwash_cylinder():
    spec = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
    origin = np.zeros(3)
    assert spec.ratio(origin, [0.8, 0, 0]) >= 1.0  # horizontally far enough
    assert spec.ratio(origin, [0.5, 0, -1.5]) >= 1.0  # stacked, vertically far enough
    assert spec.ratio(origin, [0.5, 0, -1.4]) < 1.0  # stacked too close: downwash
    assert spec.ratio(origin, [0.79, 0, 0]) < 1.0
    r, i, j = spec.pairwise_min_ratio(np.array([[0, 0, 0], [5, 0, 0], [5.3, 0, 0]]))
    assert (i, j) == (1, 2)
    assert abs(r - 0.3 / 0.8) < 1e-12


def test_moving_obstacle_pingpong_and_loop():
    w = np.array([[0.0, 0, -2], [10.0, 0, -2]])
    ping = MovingObstacle("a", 0.5, w, speed_m_s=2.0, mode=PathMode.PINGPONG)
    assert np.allclose(ping.position_at(7.5), [5.0, 0, -2])  # 15 m travelled: back at 5 m
    assert np.allclose(ping.velocity_at(7.5), [-2.0, 0, 0])
    loop = MovingObstacle("b", 0.5, w, speed_m_s=2.0, mode=PathMode.LOOP)
    assert np.allclose(loop.position_at(12.5), [5.0, 0, -2])  # 25 m of a 20 m loop


def test_trajectory_hermite_reproduces_a_cubic():
    t = np.linspace(0, 2, 5)
    pos = np.stack([t**3, -(t**2), 0.5 * t], axis=1)
    vel = np.stack([3 * t**2, -2 * t, 0.5 + 0 * t], axis=1)
    acc = np.stack([6 * t, -2 + 0 * t, 0 * t], axis=1)
    tr = Trajectory(t, pos, vel, acc)
    for tq in np.linspace(0, 2, 17):
        sp = tr.sample(tq)
        assert np.allclose(sp.pos_ned_m, [tq**3, -(tq**2), 0.5 * tq], atol=1e-12)
    assert tr.expired(2.01)
    assert not tr.expired(1.99)
