"""Segment validity against an exact geometric oracle (budget: ~10 s).

The oracle computes, in closed form, the minimum distance from a segment to each static
primitive kind of gcs.model.geometry, with nothing of gcs's distance code:

* sphere: the segment's closest point to the centre (a clamped projection), minus the radius;
* axis-aligned box: dist²(p(t)) = Σ_axes max(0, lo − p_i(t), p_i(t) − hi)² is a convex,
  piecewise quadratic function of t with breakpoints where p_i(t) crosses lo_i or hi_i; its
  minimum is at a breakpoint, an end, or a piece's own vertex;
* finite vertical cylinder: dist² = max(0, ρ(t) − r)² + max(0, z_top − z(t), z(t) − z_bottom)²
  with ρ² a quadratic in t. Breakpoints where z(t) reaches a cap or ρ(t) = r; stationary
  points of the pieces: the closest approach to the axis (radial term alone) and the real
  roots of the quartic q (q' + 2 d g)² = r² q'² (both terms; g = the linear height excess);
* world bounds: the distance inside a box is concave, so its minimum is at an end.

Box and cylinder distances are unsigned (0 when the segment meets the solid), so a margin
below −clearance reads as −clearance: no verdict changes as long as clearance > 0, which
:func:`exact_margin` requires. Checked against the checker's dense sampler at 2e-4 m on 400
random segments (script in the report of issue 17): wherever the margin is above −clearance
the two agree to 1e-4 m (the sampler's bound), and the sampler never exceeds the exact value.

All three distances are convex along the segment (distance to a convex set), so the minimum
over these candidates is the exact minimum, up to rounding (~1e-12 m here).

The checker's contract (gcs/global_planning/validity.py): it never accepts a segment that
enters the clearance zone, and accepts every segment whose true minimum margin is at least
tol_m / 2. Both are asserted exactly, with a rounding allowance of 1e-9 m (the oracle's
rounding, measured below 1e-11 m on the constructed cases).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.global_planning.validity import ValidityChecker
from gcs.model.geometry import Box, Cylinder, Sphere
from gcs.model.world import Bounds, World
from tests.gcs.test_validity import _crowded_world  # 30 random primitives, same bounds

ROUND_M = 1e-9
CLEAR = 0.3
TOL = 1e-3
LO = np.array([-10.0, -10.0, -8.0])
HI = np.array([10.0, 10.0, 0.0])
WORLD = World(
    Bounds(LO, HI),
    (
        Box([-1.0, -0.5, -3.0], [1.0, 0.5, 0.0]),
        Cylinder([4.0, -3.0], 0.6, z_top_ned_m=-5.0, z_bottom_ned_m=0.0),
        Sphere([-4.0, 4.0, -3.0], 1.2),
        Cylinder([-4.0, -4.0], 0.9, z_top_ned_m=-6.0, z_bottom_ned_m=-2.0),  # floating
        Box([3.0, 3.0, -7.0], [5.0, 6.0, -4.0]),
    ),
)


def _direction(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """b − a with components below 1e-12 m set to 0 (no overflowing breakpoints; the
    distance changes by at most that much)."""
    d = b - a
    return np.where(np.abs(d) < 1e-12, 0.0, d)


def _on_segment(a: np.ndarray, b: np.ndarray, ts: np.ndarray) -> np.ndarray:
    ts = np.clip(np.asarray(ts, float), 0.0, 1.0)
    return a[None, :] + ts[:, None] * (b - a)[None, :]


def seg_sphere(a: np.ndarray, b: np.ndarray, centre: np.ndarray, radius: float) -> float:
    d = _direction(a, b)
    dd = float(d @ d)
    t = 0.0 if dd == 0.0 else float(np.clip((centre - a) @ d / dd, 0.0, 1.0))
    return float(np.linalg.norm(a + t * d - centre)) - radius


def seg_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Unsigned distance (0 when the segment meets the box)."""
    d = _direction(a, b)

    def dist2(ts: np.ndarray) -> np.ndarray:
        p = _on_segment(a, b, ts)
        ex = np.maximum(0.0, np.maximum(lo - p, p - hi))
        return np.sum(ex * ex, axis=1)

    breaks = [0.0, 1.0]
    for i in range(3):
        if d[i] != 0.0:
            breaks += [(lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]]
    breaks = np.unique(np.clip(breaks, 0.0, 1.0))
    cands = list(breaks)
    for t0, t1 in itertools.pairwise(breaks):
        tm = 0.5 * (t0 + t1)
        pm = a + tm * d
        # On this piece, axis i contributes (p_i(t) - bound_i)² when outside, else 0.
        num = den = 0.0
        for i in range(3):
            if pm[i] < lo[i]:
                num += (lo[i] - a[i]) * d[i]
                den += d[i] * d[i]
            elif pm[i] > hi[i]:
                num += (hi[i] - a[i]) * d[i]
                den += d[i] * d[i]
        if den > 0.0:
            cands.append(float(np.clip(num / den, t0, t1)))
    return float(np.sqrt(dist2(np.array(cands)).min()))


def _real_roots(coef) -> list[float]:
    """Real roots of the polynomial with ascending coefficients (none if it is constant)."""
    c = np.asarray(coef, float)
    scale = float(np.abs(c).max()) if len(c) else 0.0
    nonzero = np.flatnonzero(np.abs(c) > 1e-13 * scale)  # drop a vanishing leading term
    c = c[:nonzero[-1] + 1] if len(nonzero) else c[:0]
    if len(c) < 2:
        return []
    with np.errstate(over="ignore"):
        if not np.all(np.isfinite(c / c[-1])):  # leading term negligible after all
            return _real_roots(c[:-1])
    return [float(r.real) for r in np.polynomial.polynomial.polyroots(c) if abs(r.imag) < 1e-7]


def seg_cylinder(a: np.ndarray, b: np.ndarray, centre_ne: np.ndarray, radius: float,
                 z_top: float, z_bottom: float) -> float:
    """Unsigned distance to the solid cylinder (disc of ``radius`` × [z_top, z_bottom])."""
    d = _direction(a, b)
    h0 = a[:2] - centre_ne
    hd = d[:2]
    q = np.array([h0 @ h0, 2 * h0 @ hd, hd @ hd])  # ρ² = q0 + q1 t + q2 t², ascending

    def dist2(ts: np.ndarray) -> np.ndarray:
        p = _on_segment(a, b, ts)
        rho = np.hypot(p[:, 0] - centre_ne[0], p[:, 1] - centre_ne[1])
        ez = np.maximum(0.0, np.maximum(z_top - p[:, 2], p[:, 2] - z_bottom))
        return np.maximum(0.0, rho - radius) ** 2 + ez * ez

    cands = [0.0, 1.0]
    if d[2] != 0.0:
        cands += [(z_top - a[2]) / d[2], (z_bottom - a[2]) / d[2]]
    if q[2] > 0.0:
        cands.append(-q[1] / (2 * q[2]))  # closest approach to the axis
    P = np.polynomial.polynomial
    cands += _real_roots([q[0] - radius**2, q[1], q[2]])  # rho(t) = r
    dq = np.array([q[1], 2 * q[2]])  # (rho²)'
    for cap in (z_top, z_bottom):
        g = np.array([a[2] - cap, d[2]])  # height excess z(t) - cap (its sign is squared away)
        w = P.polyadd(dq, 2 * d[2] * g)
        cands += _real_roots(P.polysub(P.polymul(q, P.polymul(w, w)),
                                       radius**2 * P.polymul(dq, dq)))
    return float(np.sqrt(dist2(np.array(cands)).min()))


def exact_margin(world: World, clearance: float, a, b) -> float:
    """Exact minimum over the segment of min(distance − clearance, distance inside bounds)."""
    assert clearance > 0.0  # the unsigned distances need it (module docstring)
    a, b = np.asarray(a, float), np.asarray(b, float)
    inside = float(min(np.min(a - world.bounds.min_ned_m), np.min(world.bounds.max_ned_m - a),
                       np.min(b - world.bounds.min_ned_m), np.min(world.bounds.max_ned_m - b)))
    best = math.inf
    for s in world.obstacles:
        if isinstance(s, Sphere):
            dist = seg_sphere(a, b, np.asarray(s.centre_ned_m, float), s.radius_m)
        elif isinstance(s, Box):
            dist = seg_box(a, b, s.min_ned_m, s.max_ned_m)
        else:
            dist = seg_cylinder(a, b, np.asarray(s.centre_ne_m, float), s.radius_m,
                                s.z_top_ned_m, s.z_bottom_ned_m)
        best = min(best, dist)
    return min(best - clearance, inside)


def assert_contract(chk: ValidityChecker, world: World, a, b) -> float:
    m = exact_margin(world, chk.clearance_m, a, b)
    ok = chk.segment_valid(a, b)
    if ok:
        assert m >= -ROUND_M, f"accepted a segment whose exact margin is {m:.3e} m"
    if m >= 0.5 * chk.tol_m + ROUND_M:
        assert ok, f"rejected a segment whose exact margin is {m:.3e} m"
    return m


def test_exact_distances_on_hand_cases():
    o = np.zeros(3)
    assert seg_sphere(np.array([-2.0, 1.0, 0]), np.array([2.0, 1.0, 0]), o, 0.5) == 0.5
    assert seg_sphere(np.array([2.0, 0, 0]), np.array([3.0, 0, 0]), o, 0.5) == 1.5
    lo, hi = np.array([-1.0, -1, -1]), np.array([1.0, 1, 1])
    assert seg_box(np.array([-3.0, 2, 0]), np.array([3.0, 2, 0]), lo, hi) == 1.0  # face
    assert math.isclose(seg_box(np.array([3.0, 0, 2]), np.array([0.0, 3, 2]), lo, hi),
                        math.sqrt(0.5 + 1.0))  # passes the edge x = y = 1 at (1.5, 1.5)
    assert seg_box(np.array([-3.0, 0, 0]), np.array([3.0, 0, 0]), lo, hi) == 0.0  # through
    c = np.array([0.0, 0.0])
    assert math.isclose(seg_cylinder(np.array([-3.0, 2, 0]), np.array([3.0, 2, 0]), c, 1.0,
                                     -1.0, 1.0), 1.0)  # side
    assert math.isclose(seg_cylinder(np.array([-3.0, 0, -3]), np.array([3.0, 0, -3]), c, 1.0,
                                     -1.0, 1.0), 2.0)  # above the top cap
    assert math.isclose(seg_cylinder(np.array([-3.0, 2, -2]), np.array([3.0, 2, -2]), c, 1.0,
                                     -1.0, 1.0), math.sqrt(2.0))  # the rim
    # Diagonal past the rim: closest where both terms are on (the quartic's root).
    a, b = np.array([-3.0, 1.5, -4.0]), np.array([3.0, 1.5, 2.0])
    ts = np.linspace(0, 1, 200_001)
    p = a + ts[:, None] * (b - a)
    rho = np.hypot(p[:, 0], p[:, 1])
    dense = np.sqrt(np.maximum(0, rho - 1) ** 2
                    + np.maximum(0, np.maximum(-1 - p[:, 2], p[:, 2] - 1)) ** 2).min()
    got = seg_cylinder(a, b, c, 1.0, -1.0, 1.0)
    assert got <= dense + 1e-12
    assert dense - got < 1e-9  # the dense grid's own error is ~ (3e-5 m)² here


point = st.tuples(st.floats(-9.9, 9.9), st.floats(-9.9, 9.9), st.floats(-7.9, -0.1)).map(
    np.array)


@settings(max_examples=300, deadline=None)
@given(a=point, b=point)
def test_random_segments_obey_the_contract(a, b):
    assert_contract(ValidityChecker(WORLD, CLEAR, tol_m=TOL), WORLD, a, b)


unit = st.floats(-1.0, 1.0)
# The exact margin to aim at (m): around the tol/2 band, and within 1e-7 m of the zone's edge,
# where a curved surface is entered over less than tol_m of the segment (so only the checker's
# rule for pieces shorter than tol_m can reject it).
near = st.one_of(st.floats(-2e-3, 2e-3), st.floats(-1e-7, 1e-7))


@settings(max_examples=300, deadline=None)
@given(which=st.sampled_from([0, 1, 2, 3, 4]), delta=near, u=unit, v=unit, w=unit,
       length=st.floats(0.05, 6.0), frac=st.floats(0.0, 1.0))
def test_segments_grazing_each_obstacle_obey_the_contract(which, delta, u, v, w, length, frac):
    """Segments built to pass clearance + delta from one obstacle (delta within ±2 mm, or
    ±1e-7 m): the band where a shortcut or a loose bound would show."""
    chk = ValidityChecker(WORLD, CLEAR, tol_m=TOL)
    s = WORLD.obstacles[which]
    gap = CLEAR + delta
    if isinstance(s, Sphere):
        n = np.array([u + 1e-3, v, w])
        n /= np.linalg.norm(n)
        t = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        t /= np.linalg.norm(t)
        touch = np.asarray(s.centre_ned_m) + (s.radius_m + gap) * n
    elif isinstance(s, Box):
        axis = int(abs(u) * 2.999)
        side = 1.0 if v >= 0 else -1.0
        touch = 0.5 * (s.min_ned_m + s.max_ned_m)
        touch[axis] = (s.max_ned_m if side > 0 else s.min_ned_m)[axis] + side * gap
        others = [i for i in range(3) if i != axis]
        half = 0.5 * (s.max_ned_m - s.min_ned_m)
        touch[others[0]] += w * half[others[0]]
        t = np.zeros(3)
        t[others[1]] = 1.0  # parallel to the face, along the other axis
    else:
        ang = math.pi * u
        n = np.array([math.cos(ang), math.sin(ang), 0.0])
        mid = 0.5 * (s.z_top_ned_m + s.z_bottom_ned_m)
        half_h = 0.5 * (s.z_bottom_ned_m - s.z_top_ned_m)
        touch = np.array([*s.centre_ne_m, mid + 0.9 * w * half_h]) + (s.radius_m + gap) * n
        t = np.array([-n[1], n[0], 0.0])  # tangent to the side, horizontal
    a = touch - frac * length * t
    b = touch + (1.0 - frac) * length * t
    if not (np.all(a > LO) and np.all(a < HI) and np.all(b > LO) and np.all(b < HI)):
        return
    m = assert_contract(chk, WORLD, a, b)
    # The construction's own distance is an upper bound of the exact one (other obstacles may
    # be nearer), and equals it where this obstacle is the nearest.
    assert m <= delta + ROUND_M


def test_segments_in_a_crowded_world_obey_the_contract():
    world = _crowded_world(8)
    chk = ValidityChecker(world, CLEAR)
    rng = np.random.default_rng(2)
    a = rng.uniform([-9.5, -9.5, -7.5], [9.5, 9.5, -0.5], size=(200, 3))
    b = np.clip(a + rng.normal(0.0, 2.0, size=(200, 3)), [-9.5, -9.5, -7.5], [9.5, 9.5, -0.5])
    ok = chk.segments_valid(a, b)
    margins = np.array([exact_margin(world, CLEAR, x, y) for x, y in zip(a, b, strict=True)])
    assert np.all(margins[ok] >= -ROUND_M)
    assert np.all(ok[margins >= 0.5 * TOL + ROUND_M])
    assert 10 < ok.sum() < 190  # both verdicts occur
