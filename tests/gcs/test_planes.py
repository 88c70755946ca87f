"""Plane construction (Fig 4): geometry properties with hypothesis, selection, prediction.

Budget: ~4 s.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.local_planning.planes import (
    NeighbourObservation,
    NeighbourTable,
    ObstacleObservation,
    build_planes,
    neighbour_planes,
    obstacle_planes,
    predict_neighbours,
)
from gcs.local_planning.reference import sample_many, sample_stack
from gcs.model.geometry import Cylinder
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory

coord = st.floats(-5.0, 5.0, allow_nan=False)
point = st.tuples(coord, coord, coord).map(np.array)
radius = st.floats(0.1, 2.0)
clearance = st.floats(0.0, 1.0)


def _allowed_points(normal, offset, seed, count=32):
    """Random points on the allowed side of n·x ≥ b (some on the plane itself)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-8, 8, size=(count, 3))
    gap = offset - x @ normal
    x += np.maximum(gap, 0.0)[:, None] * normal  # project onto the plane if outside
    x[::2] += rng.uniform(0, 2, size=(len(x[::2]), 1)) * normal
    return x


@settings(max_examples=80, deadline=None)
@given(point, point, radius, clearance, st.integers(0, 2**31))
def test_sphere_plane_keeps_clearance_and_admits_safe_vehicle(p, c, r, d, seed):
    n, b = obstacle_planes(p[None], c[None, None], np.array([r]), np.array([np.nan]), d)
    n, b = n[0, 0], b[0, 0]
    assert abs(np.linalg.norm(n) - 1.0) < 1e-9
    pts = _allowed_points(n, b, seed)
    assert np.all(np.linalg.norm(pts - c, axis=1) >= r + d - 1e-9)
    if np.linalg.norm(p - c) >= r + d:
        assert n @ p >= b - 1e-9  # a vehicle already safe is never cut off by its own plane
    if np.linalg.norm(p - c) > 1e-6:
        # Fig 4: the plane is tangent to the safety sphere on the line towards the vehicle.
        np.testing.assert_allclose(n, (p - c) / np.linalg.norm(p - c), atol=1e-9)
        assert abs(b - (n @ c + r + d)) < 1e-9


@settings(max_examples=80, deadline=None)
@given(point, point, radius, st.floats(0.2, 4.0), clearance, st.integers(0, 2**31))
def test_cylinder_plane_keeps_clearance_inside_and_outside(p, base, r, h, d, seed):
    n, b = obstacle_planes(p[None], base[None, None], np.array([r]), np.array([h]), d)
    n, b = n[0, 0], b[0, 0]
    assert abs(np.linalg.norm(n) - 1.0) < 1e-9
    cyl = Cylinder(base[:2], r, z_top_ned_m=base[2] - h, z_bottom_ned_m=base[2])
    pts = _allowed_points(n, b, seed)
    assert np.all(cyl.signed_distance(pts) >= d - 1e-7)
    if cyl.signed_distance(p)[0] >= d:
        assert n @ p >= b - 1e-9


@settings(max_examples=80, deadline=None)
@given(point, point, st.floats(0.0, 0.3), st.integers(0, 2**31))
def test_reciprocal_halves_together_give_the_separation(p, q, margin, seed):
    spec = SeparationSpec()
    # Vehicle 1 at p, vehicle 2 at q (ids orient the normal if p and q coincide).
    n_p, b_p = neighbour_planes(p[None], q[None, None], spec, margin, np.array([1.0]))
    n_q, b_q = neighbour_planes(q[None], p[None, None], spec, margin, np.array([-1.0]))
    n_p, b_p, n_q, b_q = n_p[0, 0], b_p[0, 0], n_q[0, 0], b_q[0, 0]
    np.testing.assert_allclose(n_p, -n_q, atol=1e-12)  # the same plane pair, mirrored
    xs = _allowed_points(n_p, b_p, seed, 16)
    ys = _allowed_points(n_q, b_q, seed + 1, 16)
    ratio = spec.ratio(xs[:, None, :], ys[None, :, :])
    assert ratio.min() >= 1.0 - 1e-9
    # Each half is half: the midpoint sits exactly sep/2 inside both planes.
    mid = 0.5 * (p + q)
    sep_p = 2 * (b_p - n_p @ mid)
    assert min(abs(sep_p - spec.horizontal_m - margin),
               abs(sep_p - spec.vertical_m - margin)) < 1e-9


def test_downwash_metric_picks_horizontal_plane_when_stacked():
    spec = SeparationSpec()
    above = np.array([0.0, 0.0, -3.0])
    below = np.array([0.3, 0.0, -1.0])  # horizontally close, 2 m apart vertically
    n, b = neighbour_planes(above[None], below[None, None], spec, 0.0)
    np.testing.assert_allclose(n[0, 0], [0, 0, -1.0])  # stay above: −z (NED)
    assert abs(b[0, 0] - (2.0 + 0.75)) < 1e-12  # n·mid + v/2 = 2 + 0.75
    side = np.array([1.0, 0.0, -2.9])
    n, _ = neighbour_planes(side[None], above[None, None], spec, 0.0)
    np.testing.assert_allclose(n[0, 0], [1.0, 0, 0])  # side by side: vertical plane


def test_vectorised_build_matches_a_per_step_loop():
    rng = np.random.default_rng(3)
    steps, dt = 20, 0.1
    p_veh = rng.uniform(-2, 2, size=(steps, 3))
    obs = [ObstacleObservation(rng.uniform(-3, 3, 3), rng.uniform(-1, 1, 3), 0.4)
           for _ in range(3)]
    spec = SeparationSpec()
    planes = build_planes(p_veh, 0.0, dt, obs, [], spec, 0.3, 0.1, max_planes=4, range_m=50.0)
    assert planes.active[:, :3].all()
    assert not planes.active[:, 3].any()
    for j in range(3):
        # Which obstacle sits in slot j: match by normal at step 0.
        matched = False
        for o in obs:
            ok = True
            for k in range(steps):
                c = o.pos_ned_m + o.vel_ned_m_s * dt * (k + 1)
                n = (p_veh[k] - c) / np.linalg.norm(p_veh[k] - c)
                b = n @ c + o.radius_m + spec.vehicle_radius_m + 0.3
                ok &= np.allclose(planes.normals[k, j], n) and abs(planes.offsets[k, j] - b) < 1e-9
            matched |= ok
        assert matched


def test_selection_keeps_the_nearest_within_range():
    steps = 5
    p_veh = np.zeros((steps, 3))
    obs = [ObstacleObservation(np.array([x, 0.0, 0.0]), np.zeros(3), 0.2)
           for x in (9.0, 1.0, 4.0, 2.0, 3.0, 30.0)]
    planes = build_planes(p_veh, 0.0, 0.1, obs, [], SeparationSpec(), 0.3, 0.1,
                          max_planes=3, range_m=6.0)
    assert planes.normals.shape == (steps, 3, 3)
    offsets = sorted(-planes.offsets[0])  # n = −x: offset = −(x − 0.75)
    np.testing.assert_allclose(offsets, [1.0 - 0.75, 2.0 - 0.75, 3.0 - 0.75])
    far = build_planes(p_veh, 0.0, 0.1, obs[-1:], [], SeparationSpec(), 0.3, 0.1, 3, 6.0)
    assert not far.active.any()


def test_neighbours_predicted_from_published_trajectory_else_constant_velocity():
    t = np.array([0.0, 1.0, 2.0])
    traj = Trajectory(t, np.array([[0, 0, -2], [1, 1, -2], [2, 0, -2.0]]),
                      np.array([[1, 1, 0], [1, 0, 0], [1, -1, 0.0]]), np.zeros((3, 3)))
    with_plan = NeighbourObservation(2, np.zeros(3), np.array([5.0, 0, 0]), traj)
    without = NeighbourObservation(3, np.array([0.0, 0, -2]), np.array([0.5, 0, 0]))
    times = np.array([0.5, 1.0, 2.5])
    q = predict_neighbours([with_plan, without], times, t_now_s=0.0)
    np.testing.assert_allclose(q[0, 1], [1, 1, -2])  # on its plan, not at 5 m/s
    np.testing.assert_allclose(q[0, 2], [2.5, -0.5, -2])  # past the end: its last velocity
    np.testing.assert_allclose(q[1], [[0.25, 0, -2], [0.5, 0, -2], [1.25, 0, -2]])
    for k, tk in enumerate(times[:2]):
        np.testing.assert_allclose(q[0, k], traj.sample(tk).pos_ned_m, atol=1e-12)


def test_stacked_sampling_matches_per_trajectory_sampling():
    rng = np.random.default_rng(7)
    trajs = []
    for _ in range(5):
        t = np.sort(rng.uniform(0, 3, 6)) + np.arange(6) * 1e-3
        trajs.append(Trajectory(t, rng.normal(size=(6, 3)), rng.normal(size=(6, 3)),
                                np.zeros((6, 3))))
    times = np.linspace(-0.5, 4.0, 23)
    stacked = sample_stack(np.array([t.t_s for t in trajs]),
                           np.array([t.pos_ned_m for t in trajs]),
                           np.array([t.vel_ned_m_s for t in trajs]), times)
    for i, traj in enumerate(trajs):
        np.testing.assert_allclose(stacked[i], sample_many(traj, times, extrapolate=True).pos_ned_m,
                                   atol=1e-12)
        inside = times[(times >= traj.t_start_s) & (times <= traj.t_end_s)]
        for t in inside[:3]:
            np.testing.assert_allclose(sample_many(traj, np.array([t])).pos_ned_m[0],
                                       traj.sample(t).pos_ned_m, atol=1e-12)


def test_neighbour_table_skips_own_id_and_bad_entries():
    nbs = [NeighbourObservation(i, np.array([i, 0.0, -2]), np.zeros(3)) for i in range(4)]
    nbs.append(NeighbourObservation(9, np.array([np.nan, 0, 0]), np.zeros(3)))
    table = NeighbourTable.build(nbs, 1.0, 0.1, 5)
    assert table.ids.tolist() == [0, 1, 2, 3]
    assert table.without(2).ids.tolist() == [0, 1, 3]
    assert table.predicted_ned_m.shape == (4, 5, 3)
