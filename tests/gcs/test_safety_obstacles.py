"""The supervisor's obstacle rows (gcs/safety/obstacles.py).

- Property: for one vehicle near a vertical cylinder (any state, any nominal acceleration),
  the filter's answer keeps the barrier condition of its distance to the surface, computed
  here from the cylinder's geometry (distance to the axis minus radius, no model code) and
  differentiated numerically; a vehicle far from everything is left alone.
- Closed loop (the delayed vehicles of test_safety_delay.py): a vehicle commanded straight
  through a trunk stops outside its clearance with the obstacle rows, and hits it without
  (measured 2026-12-25: 0.45 m from the surface, and −0.49 m: through the trunk).
- The forest fast path (all cylinders in one numpy pass) gives the rows of the per-shape path
  (each cylinder through the Shape protocol only), points on an axis and inside included.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_safety_delay import fly_delayed
from test_safety_supervisor import FakeLink

from gcs.model.geometry import Cylinder
from gcs.model.separation import SeparationSpec
from gcs.safety.barrier import BarrierParams, FilterStatus, filter_predicted
from gcs.safety.obstacles import obstacle_rows
from gcs.safety.supervisor import SafetySupervisor, SupervisorParams

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
PARAMS = BarrierParams()
TREE = Cylinder(np.array([0.0, 0.0]), 0.5, z_top_ned_m=-20.0)
CLEAR_M = SPEC.vehicle_radius_m + PARAMS.margin_m  # the depth the rows keep


def h_side(p, v):
    """Barrier of the distance to the trunk's side, from the geometry: √(2A(d − D)) + ḋ."""
    r = math.hypot(p[0], p[1])
    d = r - TREE.radius_m
    rdot = (p[0] * v[0] + p[1] * v[1]) / r
    slack = d - CLEAR_M
    a = PARAMS.a_brake_m_s2
    return math.sqrt(2 * a * slack) + rdot if slack >= 0 else -math.sqrt(
        2 * a * -slack) + min(rdot, 0.0)


vec = st.tuples(*[st.floats(-4, 4, allow_nan=False)] * 3)


@settings(max_examples=300, deadline=None)
@given(ne=st.tuples(st.floats(-6, 6), st.floats(-6, 6)), v=vec, u=vec)
def test_the_answer_keeps_the_trunk_barrier(ne, v, u):
    p = np.array([ne[0], ne[1], -5.0])
    r = math.hypot(*ne)
    assume(r > TREE.radius_m + CLEAR_M + 1e-3)  # outside the depth (inside: brake-away rows)
    v = np.array(v)
    v[2] = 0.0  # level flight: the row is the side's (the top is 15 m above)
    u = np.array(u)
    res = filter_predicted(p[None], v[None], u[None], SPEC, PARAMS, 0.0, obstacles=(TREE,))
    assert res.status in (FilterStatus.CLEAR, FilterStatus.FILTERED)
    out = res.u_ned_m_s2[0]
    h = h_side(p, v)
    eps = 1e-6
    hdot = (h_side(p + v * eps + 0.5 * out * eps**2, v + out * eps)
            - h_side(p - v * eps + 0.5 * out * eps**2, v - out * eps)) / (2 * eps)
    if -PARAMS.gamma_1_s * h - PARAMS.a_brake_m_s2 * (p[:2] @ v[:2] / r) / math.sqrt(
            2 * PARAMS.a_brake_m_s2 * (r - TREE.radius_m - CLEAR_M)) < PARAMS.a_brake_m_s2:
        # Not capped. The flat-surface row leaves out the normal's turn (≥ 0 for a convex
        # trunk), so the true ḣ is at least what the row asks: ḣ + γh ≥ 0.
        assert hdot + PARAMS.gamma_1_s * h >= -1e-4 * (1 + abs(hdot)), (h, hdot)
    else:  # capped: it brakes away from the axis at A (or more)
        n = np.array([p[0], p[1], 0.0]) / r
        assert n @ out >= PARAMS.a_brake_m_s2 - 1e-5
    if res.status is FilterStatus.CLEAR:
        assert np.array_equal(out, u)


def test_a_vehicle_far_from_the_trunk_is_left_alone():
    p = np.array([[30.0, 0.0, -5.0]])
    u = np.array([[-3.0, 0.0, 0.0]])
    res = filter_predicted(p, np.array([[-2.0, 0.0, 0.0]]), u, SPEC, PARAMS, 0.0,
                           obstacles=(TREE,))
    assert res.status is FilterStatus.CLEAR
    assert len(res.obstacles) == 0


def fly_into_the_trunk(obstacles) -> float:
    """One vehicle 8 m south of the trunk, commanded 8 m past it; the least distance from its
    centre to the trunk's surface over 8 s."""
    link = FakeLink()
    sup = SafetySupervisor(link, [1, 2], SPEC, SupervisorParams(), link.clock, obstacles)
    # Vehicle 2 hovers far away: the filter needs two vehicles to run at all.
    far = [0.0, 40.0, -5.0]
    return fly_delayed(sup, link, {1: [-8.0, 0.0, -5.0], 2: far}, {1: [8.0, 0.0, -5.0], 2: far},
                       lambda p: math.hypot(p[1][0], p[1][1]) - TREE.radius_m)


def test_a_vehicle_sent_through_a_trunk_stops_outside_its_clearance():
    assert fly_into_the_trunk((TREE,)) >= SPEC.vehicle_radius_m
    assert fly_into_the_trunk(()) < 0.0  # without the rows it flies through it


class AsShape:
    """A cylinder seen only through the Shape protocol (the rows' per-shape path)."""

    def __init__(self, cylinder):
        self.c = cylinder

    def signed_distance(self, points):
        return self.c.signed_distance(points)

    def closest_point(self, points):
        return self.c.closest_point(points)

    def aabb(self):
        return self.c.aabb()


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_forest_fast_path_gives_the_per_shape_rows(seed):
    rng = np.random.default_rng(seed)
    trees = [Cylinder(rng.uniform(-5, 5, 2), float(rng.uniform(0.2, 1.0)),
                      z_top_ned_m=float(rng.uniform(-8, -2))) for _ in range(6)]
    n = 12
    pos = np.column_stack([rng.uniform(-6, 6, (n, 2)), rng.uniform(-9, -0.5, n)])
    pos[0, :2] = trees[0].centre_ne_m  # on an axis
    pos[1] = [*trees[1].centre_ne_m, -1.0]  # inside a trunk
    vel = rng.normal(0, 2, (n, 3))
    e_p, e_v = rng.uniform(0, 0.1, n), rng.uniform(0, 0.5, n)
    args = (CLEAR_M, PARAMS.a_brake_m_s2, PARAMS.gamma_1_s, 3.0)
    fast = obstacle_rows(pos, vel, e_p, e_v, trees, *args)
    slow = obstacle_rows(pos, vel, e_p, e_v, [AsShape(t) for t in trees], *args)

    def table(rows):
        t = np.column_stack([rows.vehicle, rows.distance_m, rows.bound_m_s2, rows.h_m_s,
                             rows.normal])
        return t[np.lexsort(t.T[::-1])]

    assert len(fast) == len(slow)
    np.testing.assert_allclose(table(fast), table(slow), atol=1e-9)
