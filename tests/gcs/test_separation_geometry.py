"""SeparationSpec against an independent oracle, and the rule's single implementation.

The oracle is point-in-cylinder membership, written here from the spec's definition: b is
separated from a iff b lies outside the *open* vertical cylinder around a of radius
``horizontal_m`` and half-height ``vertical_m``. The ratio oracle is the scale s at which b
enters the cylinder scaled by s, found by bisection on that membership alone (no division by
the spec's extents, no numpy).
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gcs.config import load_scenario
from gcs.config.loader import default_separation
from gcs.local_planning.blend import LocalPlanner
from gcs.model.separation import SeparationSpec

ROOT = Path(__file__).resolve().parents[2]
HOME = "gcs/model/separation.py"
# The oracle's ratio is a bisection to 2⁻⁶⁰ of its bracket; the code's hypot and division
# round differently (a few ulp, ~1e-15 here). Verdicts are compared only where the oracle's
# ratio is farther than this from the boundary 1.
BOUNDARY_TOL = 1e-9


def inside_open_cylinder(d: tuple[float, float, float], radius: float, half_h: float) -> bool:
    """Oracle membership: offset ``d`` (N, E, D metres) strictly inside the cylinder."""
    dn, de, dd = d
    return math.sqrt(dn * dn + de * de) < radius and -half_h < dd < half_h


def oracle_ratio(d: tuple[float, float, float], radius: float, half_h: float) -> float:
    """The scale s* with d inside the cylinder scaled by s iff s > s* (bisection)."""
    d = tuple(float(x) for x in d)
    hi = 1.0
    while not inside_open_cylinder(d, radius * hi, half_h * hi):
        hi *= 2.0
        assert hi < 1e12, d
    lo = 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if inside_open_cylinder(d, radius * mid, half_h * mid):
            hi = mid
        else:
            lo = mid
    return hi


coord = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord, coord)


@st.composite
def specs(draw) -> SeparationSpec:
    r = draw(st.floats(0.05, 1.0))
    h = draw(st.floats(2 * r, 4.0))
    v = draw(st.floats(0.1, 4.0))
    return SeparationSpec(r, h, v)


def _offset(a, b) -> tuple[float, float, float]:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@settings(max_examples=300, deadline=None)
@given(spec=specs(), a=point, b=point)
def test_ratio_is_the_cylinder_scale_of_the_oracle(spec, a, b):
    d = _offset(a, b)
    want = oracle_ratio(d, spec.horizontal_m, spec.vertical_m)
    got = float(spec.ratio(np.array(a), np.array(b)))
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(spec=specs(), a=point, b=point)
def test_separated_iff_outside_the_open_cylinder(spec, a, b):
    d = _offset(a, b)
    assume(abs(oracle_ratio(d, spec.horizontal_m, spec.vertical_m) - 1.0) > BOUNDARY_TOL)
    separated = not inside_open_cylinder(d, spec.horizontal_m, spec.vertical_m)
    assert (float(spec.ratio(np.array(a), np.array(b))) >= 1.0) == separated


@settings(max_examples=200, deadline=None)
@given(spec=specs(), u=st.floats(0.0, 2 * math.pi), s=st.floats(0.0, 3.0),
       up=st.booleans())
def test_surface_points_are_separated_and_inside_points_are_not(spec, u, s, up):
    """On the cylinder's side (d_h = horizontal_m) or cap (|d_z| = vertical_m): ratio ≥ 1
    up to rounding of cos/sin; a hair inside both extents: < 1."""
    side = np.array([spec.horizontal_m * math.cos(u), spec.horizontal_m * math.sin(u),
                     min(s, 0.99) * spec.vertical_m])
    cap = np.array([0.0, 0.0, spec.vertical_m * (-1.0 if up else 1.0)])
    assert float(spec.ratio(side, np.zeros(3))) >= 1.0 - 1e-12  # cos/sin rounding
    assert float(spec.ratio(cap, np.zeros(3))) == 1.0  # exact: |±v| / v
    assert float(spec.ratio(np.zeros(3), [spec.horizontal_m, 0.0, 0.0])) == 1.0
    inside = np.array([0.999 * spec.horizontal_m, 0.0, 0.999 * spec.vertical_m])
    assert float(spec.ratio(inside, np.zeros(3))) < 1.0


@settings(max_examples=200, deadline=None)
@given(spec=specs(), a=point, b=point)
def test_symmetric_exactly(spec, a, b):
    assert float(spec.ratio(np.array(a), np.array(b))) == float(
        spec.ratio(np.array(b), np.array(a)))


@settings(max_examples=200, deadline=None)
@given(spec=specs(), a=point, b=point, t=point)
def test_translation_invariant(spec, a, b, t):
    """Shifting both points changes the offset only by rounding: |coords| ≤ 40 m so ≤ 4 ulp
    of 40 ≈ 3.6e-14 m, over an extent ≥ 0.1 m: ≤ 4e-13 in the ratio; 1e-11 bounds it."""
    a, b, t = np.array(a), np.array(b), np.array(t)
    assert float(spec.ratio(a + t, b + t)) == pytest.approx(float(spec.ratio(a, b)),
                                                            abs=1e-11)


@settings(max_examples=200, deadline=None)
@given(spec=specs(), a=point, b=point)
def test_contact_variant_is_the_touching_rotor_cylinder(spec, a, b):
    c = spec.contact()
    assert (c.vehicle_radius_m, c.horizontal_m, c.vertical_m) == (
        spec.vehicle_radius_m, 2 * spec.vehicle_radius_m, spec.vertical_m)
    d = _offset(a, b)
    want = oracle_ratio(d, 2 * spec.vehicle_radius_m, spec.vertical_m)
    got = float(c.ratio(np.array(a), np.array(b)))
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
    # A smaller horizontal extent: the contact ratio is never below the separation ratio.
    assert got >= float(spec.ratio(np.array(a), np.array(b)))


@settings(max_examples=200, deadline=None)
@given(spec=specs(), margin=st.floats(0.0, 2.0), obstacle_r=st.floats(0.0, 5.0),
       u=st.floats(-1.0, 1.0))
def test_clearance_keeps_the_vehicle_body_margin_from_an_obstacle(spec, margin, obstacle_r, u):
    """A vehicle centre at clearance_m(margin) from a sphere's surface: its body (a ball of
    vehicle_radius_m) is margin from the surface."""
    c = spec.clearance_m(margin)
    centre_dist = obstacle_r + c
    body_gap = centre_dist - obstacle_r - spec.vehicle_radius_m
    assert body_gap == pytest.approx(margin, abs=1e-12)
    assert spec.clearance_m() == spec.vehicle_radius_m


@settings(max_examples=200, deadline=None)
@given(spec=specs(), margin=st.floats(0.0, 2.0), a=point, b=point)
def test_inflated_spec_is_the_grown_cylinder(spec, margin, a, b):
    g = spec.inflated(margin)
    assert g.vehicle_radius_m == spec.vehicle_radius_m
    assert g.horizontal_m == spec.horizontal_m + margin
    assert g.vertical_m == spec.vertical_m + margin
    d = _offset(a, b)
    want = oracle_ratio(d, spec.horizontal_m + margin, spec.vertical_m + margin)
    assert float(g.ratio(np.array(a), np.array(b))) == pytest.approx(want, rel=1e-9, abs=1e-12)
    # Separated under the grown spec ⇒ separated under the spec.
    if not inside_open_cylinder(d, g.horizontal_m, g.vertical_m):
        assert not inside_open_cylinder(d, spec.horizontal_m, spec.vertical_m)


def test_inflated_rejects_a_negative_or_nan_margin_and_keeps_zero():
    spec = SeparationSpec(0.25, 0.8, 1.5)
    assert spec.inflated(0.0) == spec
    for bad in (-0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="margin_m"):
            spec.inflated(bad)


@settings(max_examples=200, deadline=None)
@given(spec=specs(), unit=st.floats(0.05, 2.0), d=point)
def test_cylinder_in_other_units_keeps_membership(spec, unit, d):
    h, v = spec.cylinder_in(unit)
    assert h == pytest.approx(spec.horizontal_m / unit, rel=1e-15)
    assert v == pytest.approx(spec.vertical_m / unit, rel=1e-15)
    scaled = (d[0] / unit, d[1] / unit, d[2] / unit)
    assume(abs(oracle_ratio(d, spec.horizontal_m, spec.vertical_m) - 1.0) > BOUNDARY_TOL)
    assert inside_open_cylinder(scaled, h, v) == inside_open_cylinder(
        d, spec.horizontal_m, spec.vertical_m)


@settings(max_examples=300, deadline=None)
@given(spec=specs(), a=point, b=point)
def test_dominant_term_is_the_one_that_gives_the_ratio(spec, a, b):
    d = _offset(a, b)
    d_h, d_z = math.sqrt(d[0] ** 2 + d[1] ** 2), d[2]
    stacked = bool(spec.stacked(np.array(d_h), np.array(d_z)))
    # Oracle: the ratio is the scale at which the cylinder first reaches d; stacked iff the
    # cap (|d_z| = s·vertical) is reached before the side, i.e. a cylinder of that scale
    # with an infinite radius still excludes d.
    s = oracle_ratio(d, spec.horizontal_m, spec.vertical_m)
    h_scale = oracle_ratio((d[0], d[1], 0.0), spec.horizontal_m, math.inf)
    v_scale = oracle_ratio((0.0, 0.0, d[2]), math.inf, spec.vertical_m)
    assume(abs(h_scale - v_scale) > 1e-9 * max(s, 1e-12))
    assert stacked == (v_scale > h_scale)
    assert s == pytest.approx(v_scale if stacked else h_scale, rel=1e-9, abs=1e-12)
    # Keeping the dominant axis' separation distance along it is separated by the oracle.
    keep = float(spec.dominant_m(np.array(stacked)))
    assert keep == (spec.vertical_m if stacked else spec.horizontal_m)
    far = (0.0, 0.0, keep) if stacked else (keep, 0.0, 0.0)
    assert not inside_open_cylinder(far, spec.horizontal_m, spec.vertical_m)


def test_ties_count_as_side_by_side():
    spec = SeparationSpec(0.25, 0.8, 1.6)
    assert not bool(spec.stacked(np.array(0.4), np.array(0.8)))
    assert bool(spec.stacked(np.array(0.4), np.array(0.8000001)))
    assert spec.dominant_m(np.array([True, False])).tolist() == [1.6, 0.8]


@settings(max_examples=200, deadline=None)
@given(spec=specs(), a=point, b=point, va=point, vb=point, dt=st.floats(1e-3, 0.5))
def test_ratio_rate_bound_bounds_the_change_over_a_step(spec, a, b, va, vb, dt):
    a, b, va, vb = (np.array(x) for x in (a, b, va, vb))
    vh = max(math.hypot(va[0], va[1]), math.hypot(vb[0], vb[1]))
    vz = max(abs(va[2]), abs(vb[2]))
    r0 = oracle_ratio(_offset(a, b), spec.horizontal_m, spec.vertical_m)
    r1 = oracle_ratio(_offset(a + va * dt, b + vb * dt), spec.horizontal_m, spec.vertical_m)
    bound = spec.ratio_rate_bound(vh, vz)
    assert abs(r1 - r0) <= bound * dt * (1 + 1e-9) + 1e-9  # bisection rounding
    # and it is the steeper of the two terms' rates, not looser
    assert bound == pytest.approx(max(2 * vh / spec.horizontal_m, 2 * vz / spec.vertical_m))


@settings(max_examples=100, deadline=None)
@given(spec=specs(), pts=st.lists(point, min_size=0, max_size=6))
def test_pairwise_min_ratio_matches_all_pairs(spec, pts):
    r, i, j = spec.pairwise_min_ratio(np.array(pts, float).reshape(-1, 3))
    if len(pts) < 2:
        assert (r, i, j) == (math.inf, -1, -1)
        return
    pairs = {(p, q): oracle_ratio(_offset(pts[p], pts[q]), spec.horizontal_m, spec.vertical_m)
             for p in range(len(pts)) for q in range(p + 1, len(pts))}
    best = min(pairs.values())
    assert r == pytest.approx(best, rel=1e-9, abs=1e-12)
    assert i < j
    assert pairs[(i, j)] == pytest.approx(best, rel=1e-9, abs=1e-12)


def test_vectorised_ratio_matches_scalar_calls():
    rng = np.random.default_rng(7)
    spec = SeparationSpec(0.2, 0.9, 1.3)
    a, b = rng.normal(0, 2, (5, 4, 3)), rng.normal(0, 2, (4, 3))
    r = spec.ratio(a, b)
    assert r.shape == (5, 4)
    for k in range(5):
        for m in range(4):
            assert r[k, m] == float(spec.ratio(a[k, m], b[m]))
    assert np.array_equal(spec.offset_ratio(a - b), r)


# -- no default spec outside the loader -------------------------------------------------------

def test_the_spec_and_the_local_planner_have_no_default():
    with pytest.raises(TypeError):
        SeparationSpec()  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        LocalPlanner()  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="SeparationSpec"):
        LocalPlanner(None)  # type: ignore[arg-type]


def test_loader_default_is_what_a_scenario_without_separation_gets(tmp_path):
    text = (ROOT / "scenarios" / "hello4.toml").read_text(encoding="utf-8")
    head, rest = text.split("[separation]\n", 1)
    rest = rest.split("\n[", 1)[1]  # drop the table's keys up to the next table
    (tmp_path / "patterns").symlink_to(ROOT / "scenarios" / "patterns")
    (tmp_path / "s.toml").write_text(head + "[" + rest, encoding="utf-8")
    got = load_scenario(tmp_path / "s.toml").separation
    assert got == default_separation()
    assert got == SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
    doc = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert "default_separation" in doc


# -- single implementation --------------------------------------------------------------------

EXTENTS = {"horizontal_m", "vertical_m"}
RADIUS = {"vehicle_radius_m"}


def _terminal(node: ast.AST) -> str | None:
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Name):
        return node.id
    return None


def rule_copies(source: str) -> list[tuple[int, str]]:
    """(line, what) for each piece of separation arithmetic in ``source``: a division by
    an extent or the radius (the metric, the dominant term, unit changes), a sum, difference
    or product with one (clearance, inflation, contact variant), or a comparison with an
    extent (membership). Docstrings and comments are not code and are not flagged."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.BinOp):
            left, right = _terminal(node.left), _terminal(node.right)
            if isinstance(node.op, ast.Div) and right in EXTENTS | RADIUS:
                found.append((node.lineno, f"division by {right}"))
            elif isinstance(node.op, ast.Add | ast.Sub | ast.Mult) and (
                    {left, right} & (EXTENTS | RADIUS)):
                found.append((node.lineno, f"{type(node.op).__name__} with {left or right}"))
        elif isinstance(node, ast.Compare):
            names = {_terminal(n) for n in (node.left, *node.comparators)}
            if names & EXTENTS:
                found.append((node.lineno, "comparison with an extent"))
    return found


def test_the_detector_flags_each_kind_of_copy_it_replaced():
    """The copies this change removed (verify, report, planes, cells, reservations, fleet,
    plan, operator), as they were written: each is flagged; the calls are not."""
    copies = [
        "r = np.maximum(np.hypot(d[..., 0], d[..., 1]) / spec.horizontal_m, abs(z) / v)",
        "r = np.maximum(np.hypot(x, y) / horizontal_m, np.abs(z) / vertical_m)",
        "lip = max(2 * vh / spec.horizontal_m, 2 * vz / spec.vertical_m)",
        "stacked = np.abs(d_d) / spec.vertical_m > d_h / spec.horizontal_m",
        "clearance = spec.vehicle_radius_m + obstacle_margin_m",
        "pad = vehicle_radius_m + margin_m + 0.5 * SQRT3 * res",
        "h = (self.spec.horizontal_m + self.margin_m) / self.resolution_m",
        "gap = separation.horizontal_m + margin_m",
        "c = _pair_ratio(part, 2 * spec.vehicle_radius_m, spec.vertical_m)",
        "ok = d_h >= spec.horizontal_m",
    ]
    for line in copies:
        assert rule_copies(line), line
    calls = ("r = spec.offset_ratio(d)\nc = spec.clearance_m(m)\ng = spec.inflated(m)\n"
             "h, v = spec.inflated(m).cylinder_in(res)\nx = f'{spec.horizontal_m:g} m'\n"
             '"""d_h / horizontal_m in a docstring"""\n')
    assert rule_copies(calls) == []


def test_the_rule_has_one_implementation():
    """No gcs/ module but separation.py does separation arithmetic on the spec's fields."""
    offenders = []
    for path in sorted((ROOT / "gcs").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel == HOME:
            continue
        offenders += [f"{rel}:{line}: {what}"
                      for line, what in rule_copies(path.read_text(encoding="utf-8"))]
    assert not offenders, "separation rule re-written outside " + HOME + ":\n" + "\n".join(
        offenders)
    assert rule_copies((ROOT / HOME).read_text(encoding="utf-8"))  # the home does have it
