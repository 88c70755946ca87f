"""Plane construction (Fig 4): geometry properties with hypothesis, selection, prediction.

Budget: ~10 s (the brute-force oracles at the end take most of it).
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
    spec = SeparationSpec(0.25, 0.8, 1.5)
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
    spec = SeparationSpec(0.25, 0.8, 1.5)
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
    spec = SeparationSpec(0.25, 0.8, 1.5)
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
    planes = build_planes(p_veh, 0.0, 0.1, obs, [], SeparationSpec(0.25, 0.8, 1.5), 0.3, 0.1,
                          max_planes=3, range_m=6.0)
    assert planes.normals.shape == (steps, 3, 3)
    offsets = sorted(-planes.offsets[0])  # n = −x: offset = −(x − 0.75)
    np.testing.assert_allclose(offsets, [1.0 - 0.75, 2.0 - 0.75, 3.0 - 0.75])
    far = build_planes(p_veh, 0.0, 0.1, obs[-1:], [], SeparationSpec(0.25, 0.8, 1.5), 0.3, 0.1,
                       3, 6.0)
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


# ---- brute-force oracles of the planes' safe sides (own geometry, public build_planes) --------
# A wrong normal (sign, axis, or the wrong kind of neighbour plane) puts points of the obstacle's
# safety zone, or of the pair's exclusion cylinder, on the allowed side. These tests sample the
# allowed side densely near the obstacle and measure with distances written here, not with
# gcs's shapes or SeparationSpec methods: the sphere |x − c| − r, the solid vertical cylinder
# hypot(max(0, ρ − r), max(0, z_top − z, z − z_bottom)), and the spec's exclusion cylinder
# "closer than horizontal_m horizontally and than vertical_m vertically" between two points.
# They also check that a vehicle (or pair) already clear is not cut off by its own plane(s).
# A correct plane needs no tolerance beyond rounding (1e-9 m): every sampled point must keep
# the clearance exactly.

DT_S = 0.1
STEPS = 20
T_REL = DT_S * np.arange(1, STEPS + 1)
SPEC = SeparationSpec(0.25, 0.8, 1.5)
OB_MARGIN_M = 0.3
NB_MARGIN_M = 0.1


def _plane_grid(normal, offset, around, half_m, count, pushes=(0.0, 0.05, 0.5)):
    """Points of n·x ≥ b: a count × count grid on the plane, centred on the foot of
    ``around``, and the same grid pushed by each of ``pushes`` (m) to the allowed side."""
    n = np.asarray(normal, float)
    foot = around + (offset - n @ around) * n
    t1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    u = np.linspace(-half_m, half_m, count)
    uu, ww = np.meshgrid(u, u, indexing="ij")
    flat = foot + uu.reshape(-1, 1) * t1 + ww.reshape(-1, 1) * t2
    return np.vstack([flat + s * n for s in pushes]), (t1, t2)


def _solid_distance(x, centre, radius, height):
    """Unsigned distance of points x (M, 3) to the sphere (height None) or to the vertical
    cylinder standing on its base ``centre`` (NED: it spans z in [base − height, base])."""
    if height is None:
        return np.maximum(np.linalg.norm(x - centre, axis=1) - radius, 0.0)
    rho = np.hypot(x[:, 0] - centre[0], x[:, 1] - centre[1])
    z_top, z_bottom = centre[2] - height, centre[2]
    ez = np.maximum(0.0, np.maximum(z_top - x[:, 2], x[:, 2] - z_bottom))
    return np.hypot(np.maximum(rho - radius, 0.0), ez)


def _inside_spec_cylinder(x, y):
    """(M, K) bool: points x (M, 3) and y (K, 3) closer than the separation spec allows."""
    d = x[:, None, :] - y[None, :, :]
    return (np.hypot(d[..., 0], d[..., 1]) < SPEC.horizontal_m) & (
        np.abs(d[..., 2]) < SPEC.vertical_m)


@settings(max_examples=60, deadline=None)
@given(p0=point, v_veh=point, o0=point, v_ob=point, r=st.floats(0.2, 1.5),
       height=st.one_of(st.none(), st.floats(0.5, 4.0)))
def test_obstacle_planes_allowed_side_keeps_clearance_brute_force(p0, v_veh, o0, v_ob, r,
                                                                   height):
    p_veh = p0 + 0.3 * v_veh * T_REL[:, None]
    planes = build_planes(p_veh, 0.0, DT_S, [ObstacleObservation(o0, 0.3 * v_ob, r, height)],
                          [], SPEC, OB_MARGIN_M, NB_MARGIN_M, max_planes=4, range_m=100.0)
    clearance = SPEC.vehicle_radius_m + OB_MARGIN_M
    assert planes.active[:, 0].all()
    for k in range(STEPS):
        centre = o0 + 0.3 * v_ob * T_REL[k]  # the obstacle predicted at constant velocity
        n, b = planes.normals[k, 0], planes.offsets[k, 0]
        assert abs(np.linalg.norm(n) - 1.0) < 1e-9
        extent = r + clearance + (height or 0.0) + 1.0
        pts, _ = _plane_grid(n, b, centre, extent, 41)
        assert _solid_distance(pts, centre, r, height).min() >= clearance - 1e-9, k
        own = _solid_distance(p_veh[k:k + 1], centre, r, height)[0]
        if own >= clearance:  # a vehicle already clear is never cut off by its plane
            assert n @ p_veh[k] >= b - 1e-9, k
        # The plane touches the safety zone (not a needlessly far plane): the grid's nearest
        # point is within one grid spacing of the clearance.
        assert _solid_distance(pts, centre, r, height).min() <= clearance + 2.0 * extent / 40, k


@settings(max_examples=30, deadline=None)
@given(p0=point, vp=point, q0=point, vq=point)
def test_neighbour_planes_allowed_sides_are_separated_brute_force(p0, vp, q0, vq):
    """Both vehicles build their planes (public build_planes, constant-velocity neighbours);
    any point on 1's allowed side and any point on 2's are outside the spec's cylinder."""
    vp, vq = 0.3 * vp, 0.3 * vq
    path_1 = p0 + vp * T_REL[:, None]
    path_2 = q0 + vq * T_REL[:, None]
    pl_1 = build_planes(path_1, 0.0, DT_S, [], [NeighbourObservation(2, q0, vq)], SPEC,
                        OB_MARGIN_M, NB_MARGIN_M, max_planes=4, range_m=100.0, own_id=1)
    pl_2 = build_planes(path_2, 0.0, DT_S, [], [NeighbourObservation(1, p0, vp)], SPEC,
                        OB_MARGIN_M, NB_MARGIN_M, max_planes=4, range_m=100.0, own_id=2)
    assert pl_1.active[:, 0].all()
    assert pl_2.active[:, 0].all()
    for k in range(0, STEPS, 3):
        mid = 0.5 * (path_1[k] + path_2[k])
        x, basis = _plane_grid(pl_1.normals[k, 0], pl_1.offsets[k, 0], mid, 2.0, 13,
                               pushes=(0.0, 0.3))
        # The same tangent offsets on plane 2, so the nearest pairs are sampled.
        n2, b2 = pl_2.normals[k, 0], pl_2.offsets[k, 0]
        foot_2 = mid + (b2 - n2 @ mid) * n2
        u = np.linspace(-2.0, 2.0, 13)
        uu, ww = np.meshgrid(u, u, indexing="ij")
        y = foot_2 + uu.reshape(-1, 1) * basis[0] + ww.reshape(-1, 1) * basis[1]
        y = np.vstack([y, y + 0.3 * n2])
        assert np.all(x @ pl_1.normals[k, 0] >= pl_1.offsets[k, 0] - 1e-9)
        assert np.all(y @ n2 >= b2 - 1e-9)
        assert not _inside_spec_cylinder(x, y).any(), k
        # A pair already separated with the margin is not cut off: each vehicle's own
        # prediction is on its allowed side. Side by side (d_h / h ≥ |d_z| / v) the plane
        # is vertical and needs d_h ≥ h + margin; stacked, horizontal, |d_z| ≥ v + margin.
        gap = path_1[k] - path_2[k]
        d_h, d_z = np.hypot(gap[0], gap[1]), abs(gap[2])
        side_by_side = d_h / SPEC.horizontal_m >= d_z / SPEC.vertical_m
        if (d_h >= SPEC.horizontal_m + NB_MARGIN_M if side_by_side
                else d_z >= SPEC.vertical_m + NB_MARGIN_M):
            assert pl_1.normals[k, 0] @ path_1[k] >= pl_1.offsets[k, 0] - 1e-9, k
            assert n2 @ path_2[k] >= b2 - 1e-9, k
