"""Time parametrisation: limits hold, the trajectory follows the path within the stated
tolerance, starts/ends at rest, closed-form trapezoid on a straight line, clearance kept."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.global_planning.timing import time_parametrize
from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import Box
from gcs.model.world import Bounds, World


def _dist_to_polyline(q: np.ndarray, path: np.ndarray) -> np.ndarray:
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("mkj,kj->mk", q[:, None, :] - a[None], ab)
                / np.einsum("kj,kj->k", ab, ab), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(q[:, None, :] - closest, axis=2).min(axis=1)


vec = st.tuples(*[st.floats(-6, 6, allow_nan=False)] * 3)


@settings(max_examples=60, deadline=None)
@given(pts=st.lists(vec, min_size=2, max_size=7), vmax=st.floats(0.5, 8.0),
       amax=st.floats(0.5, 6.0), tol=st.floats(0.02, 0.5))
def test_limits_hold_and_path_is_followed(pts, vmax, amax, tol):
    path = np.array(pts, float)
    if np.linalg.norm(np.diff(path, axis=0), axis=1).min() < 1e-3:
        return
    traj = time_parametrize(path, vmax, amax, corner_tolerance_m=tol, dt_s=0.05)
    speed = np.linalg.norm(traj.vel_ned_m_s, axis=1)
    acc = np.linalg.norm(traj.acc_ned_m_s2, axis=1)
    assert speed.max() <= vmax * (1 + 1e-9)
    assert acc.max() <= amax * (1 + 1e-9)
    np.testing.assert_allclose(traj.pos_ned_m[0], path[0], atol=1e-9)
    np.testing.assert_allclose(traj.pos_ned_m[-1], path[-1], atol=1e-9)
    assert speed[0] == 0.0
    assert speed[-1] == 0.0
    # Positions are the integral of the velocities (constant acceleration between samples).
    dt = np.diff(traj.t_s)[:, None]
    mid = 0.5 * (traj.vel_ned_m_s[1:] + traj.vel_ned_m_s[:-1])
    np.testing.assert_allclose(np.diff(traj.pos_ned_m, axis=0), mid * dt, atol=1e-9)
    # Within tol of the path everywhere, and within tol of every vertex at some time.
    dense = np.array([traj.sample(t).pos_ned_m
                      for t in np.linspace(traj.t_start_s, traj.t_end_s, 800)])
    samples = np.vstack([traj.pos_ned_m, dense])
    assert _dist_to_polyline(samples, path).max() <= tol + 1e-6
    vertex_gap = np.linalg.norm(path[:, None, :] - samples[None], axis=2).min(axis=1)
    assert vertex_gap.max() <= tol + 0.05 * vmax
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert traj.t_end_s >= length / vmax - 1e-9


def test_straight_line_is_the_closed_form_trapezoid():
    traj = time_parametrize([[0, 0, -1], [20, 0, -1]], vmax_m_s=4.0, amax_m_s2=2.0)
    assert traj.t_end_s == pytest.approx(20 / 4 + 4 / 2)  # cruise + one ramp's worth
    short = time_parametrize([[0, 0, -1], [2, 0, -1]], vmax_m_s=4.0, amax_m_s2=2.0)
    assert short.t_end_s == pytest.approx(2 * np.sqrt(2 * 1.0 / 2.0))  # triangle, peak 2 m/s
    assert np.linalg.norm(short.vel_ned_m_s, axis=1).max() == pytest.approx(2.0)


def test_corner_blends_keep_clearance_when_given_a_checker():
    world = World(Bounds([0.0, 0.0, -6.0], [20.0, 12.0, 0.0]),
                  (Box([5.0, 0.0, -6.0], [6.0, 5.0, 0.0]),))
    chk = ValidityChecker(world, 0.4)
    # Round the wall's top: the middle segment runs 0.45 m from its face (0.05 m to spare).
    path = np.array([[2.0, 2.0, -3.0], [4.62, 5.45, -3.0], [6.38, 5.45, -3.0],
                     [10.0, 2.0, -3.0]])
    assert chk.path_valid(path)
    free = time_parametrize(path, 3.0, 3.0, corner_tolerance_m=0.3)
    safe = time_parametrize(path, 3.0, 3.0, corner_tolerance_m=0.3, checker=chk)
    assert not chk.path_valid(free.pos_ned_m)  # blind blending cuts into the clearance
    dense = np.array([safe.sample(t).pos_ned_m
                      for t in np.linspace(0, safe.t_end_s, 2000)])
    assert chk.is_valid(dense).all()
    assert chk.path_valid(safe.pos_ned_m)


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="vmax_m_s must be"):
        time_parametrize([[0, 0, 0], [1, 0, 0]], 0.0, 1.0)
    with pytest.raises(ValueError, match="amax_m_s2 must be"):
        time_parametrize([[0, 0, 0], [1, 0, 0]], 1.0, float("nan"))
