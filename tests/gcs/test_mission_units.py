"""The mission layer's pure parts: the outcome rule, the flown record, lost vehicles.

Oracles are written here, not imported: the status table of docs/architecture.md as a chain of
ifs, separation by brute force on analytic tracks, keep-out geometry by sampling.
"""

import asyncio
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.mission.flown import FlownRecord
from gcs.mission.outcome import EXIT_CODES, Outcome, Status, exit_code
from gcs.model.separation import SeparationSpec
from gcs.model.world import Bounds, World
from gcs.runtime.members import FleetMembers, LostVehicle
from gcs.runtime.operator import plan_landing_spots

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
WORLD = World(Bounds(np.array([-100.0, -100.0, -50.0]), np.array([100.0, 100.0, 0.0])))


# ------------------------------------------------------------------ outcome
def expected_status(ratio, static_c, moving_c, lost, completed, interrupted, aborted):
    if ratio < 1.0:
        return "separation_violated"
    if static_c < SPEC.vehicle_radius_m or moving_c < SPEC.vehicle_radius_m:
        return "clearance_violated"
    if lost:
        return "vehicle_lost"
    if aborted or (not completed and not interrupted):
        return "aborted"
    if interrupted:
        return "interrupted"
    return "ok"


@given(ratio=st.floats(0.0, 3.0), static_c=st.floats(0.0, 2.0), moving_c=st.floats(0.0, 2.0),
       lost=st.booleans(), completed=st.booleans(), interrupted=st.booleans(),
       aborted=st.booleans())
@settings(max_examples=300, deadline=None)
def test_status_is_the_most_severe_reason(ratio, static_c, moving_c, lost, completed,
                                         interrupted, aborted):
    o = Outcome(completed=completed, interrupted=interrupted,
                aborted_because="a command failed" if aborted else None,
                lost={3: 12.0} if lost else {})
    flown = {"min_separation_ratio": ratio, "min_static_clearance_m": static_c,
             "min_moving_clearance_m": moving_c}
    want = expected_status(ratio, static_c, moving_c, lost, completed, interrupted, aborted)
    assert o.status(flown, SPEC.vehicle_radius_m).value == want
    problems = o.problems(flown, SPEC.vehicle_radius_m)
    assert (problems == []) == (want == "ok")
    if problems:
        assert problems[0].startswith(want + ":")


def test_no_figures_is_not_a_violation_but_not_completing_is():
    assert Outcome(completed=True).status({}, 0.25) is Status.OK
    inf = {"min_separation_ratio": math.inf}
    assert Outcome(completed=True).status(inf, 0.25) is Status.OK
    assert Outcome().status(inf, 0.25) is Status.ABORTED


def test_exit_codes_are_distinct_and_zero_only_for_ok():
    codes = list(EXIT_CODES.values())
    assert len(set(codes)) == len(codes)
    assert [s for s, c in EXIT_CODES.items() if c == 0] == [Status.OK]
    assert all(c not in (1, 2) for c in codes)  # kept for errors before flying and usage
    assert exit_code("separation_violated") == 3
    assert exit_code("no-such-status") == 1


# ------------------------------------------------------------------ flown record
def _track(t, p0, v):
    return p0[None, :] + v[None, :] * t[:, None]


@given(seed=st.integers(0, 10_000))
@settings(max_examples=40, deadline=None)
def test_flown_ratio_matches_brute_force_on_analytic_tracks(seed):
    """Two airborne vehicles on straight lines, each sampled at its own irregular times; the
    record's ratio equals the analytic one on the 20 Hz grid (linear motion: interpolation is
    exact), and is never below the true minimum over continuous time."""
    rng = np.random.default_rng(seed)
    rec = FlownRecord([1, 2])
    p0 = {1: np.array([0.0, 0.0, -5.0]), 2: rng.uniform(-3, 3, 3) + np.array([0.0, 0.0, -5.0])}
    v = {1: rng.uniform(-1, 1, 3) * [1, 1, 0.2], 2: rng.uniform(-1, 1, 3) * [1, 1, 0.2]}
    for s in (1, 2):
        t = np.sort(rng.uniform(0.0, 10.0, 300))
        t = np.concatenate([[0.0], t, [10.0]])
        for ti, pi in zip(t, _track(t, p0[s], v[s]), strict=True):
            rec.add(s, float(ti), pi)
    got = rec.figures(SPEC, WORLD)["min_separation_ratio"]
    tg = np.arange(0.0, 10.0 + 1e-9, 0.05)
    d = _track(tg, p0[1], v[1]) - _track(tg, p0[2], v[2])
    # The airborne rule as documented: more than 0.3 m above the lowest point it reported.
    a1 = _track(tg, p0[1], v[1])[:, 2] < _track(tg, p0[1], v[1])[:, 2].max() - 0.3
    a2 = _track(tg, p0[2], v[2])[:, 2] < _track(tg, p0[2], v[2])[:, 2].max() - 0.3
    both = a1 & a2
    r = np.maximum(np.hypot(d[:, 0], d[:, 1]) / 0.8, np.abs(d[:, 2]) / 1.5)
    want = float(np.min(r[both])) if both.any() else math.inf
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_ground_pairs_do_not_count_and_a_lost_vehicle_is_held_at_its_last_position():
    rec = FlownRecord([1, 2])
    t = np.linspace(0.0, 10.0, 201)
    for ti in t:  # vehicle 1 climbs to 3 m at 1 m/s and stays; vehicle 2 sits on the ground
        rec.add(1, ti, np.array([0.0, 0.0, -min(ti, 3.0)]))
        rec.add(2, ti, np.array([0.3, 0.0, 0.0]))
    assert math.isinf(rec.figures(SPEC, WORLD)["min_separation_ratio"])  # 2 never flew
    rec2 = FlownRecord([1, 2])
    for ti in t:
        rec2.add(1, ti, np.array([0.0, 0.0, -min(ti, 3.0)]))
        if ti <= 4.0:  # vehicle 2 climbs beside it to 3 m, then falls silent at t = 4 s
            rec2.add(2, ti, np.array([2.0, 0.0, -min(ti, 3.0)]))
    rec2.lost.add(2)
    for ti in np.linspace(10.05, 20.0, 200):  # vehicle 1 then flies north through 2's spot
        rec2.add(1, ti, np.array([(ti - 10.0) * 0.2, 0.0, -3.0]))
    got = rec2.figures(SPEC, WORLD)["min_separation_ratio"]
    assert got == pytest.approx(0.0, abs=0.02)  # it flew through the lost vehicle's last spot
    rec2.lost.clear()
    assert rec2.figures(SPEC, WORLD)["min_separation_ratio"] > 1.0  # not held: never met


def test_non_finite_and_unknown_positions_are_ignored():
    rec = FlownRecord([1])
    rec.add(1, 0.0, np.array([np.nan, 0.0, 0.0]))
    rec.add(7, 0.0, np.zeros(3))
    rec.add(1, math.nan, np.zeros(3))
    assert rec.samples() == 0


# ------------------------------------------------------------------ lost vehicles
@given(speed=st.floats(0.0, 5.0), dt=st.floats(0.0, 60.0))
def test_lost_radius_grows_with_braking_and_drift(speed, dt):
    lost = LostVehicle(1, 10.0, np.zeros(3), np.array([speed, 0.0, 0.0]))
    r = lost.drift_at(10.0 + dt)
    assert r == pytest.approx(min(speed * dt, speed**2 / 4.0) + 0.05 * dt)
    assert lost.drift_at(10.0 + dt + 1.0) >= r


@given(centre=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-8, -1)),
       drift_s=st.floats(0.0, 20.0), seed=st.integers(0, 1000))
@settings(max_examples=100, deadline=None)
def test_keep_out_clear_means_separated_from_anywhere_the_lost_vehicle_may_be(centre, drift_s,
                                                                             seed):
    """A point whose centre keeps the vehicle radius from the keep-out cylinder's surface is
    separated (spec ratio ≥ 1) from every point within the lost vehicle's drift radius."""

    class _Link:
        class clock:  # noqa: N801
            @staticmethod
            def now_s():
                return 0.0

    members = FleetMembers(_Link(), [1])
    c = np.array(centre, float)
    members.lost[1] = LostVehicle(1, 0.0, c, np.zeros(3))
    (k,) = members.keep_out(drift_s, SPEC)
    drift = members.lost[1].drift_at(drift_s)
    rng = np.random.default_rng(seed)
    # candidate vehicle centres around the cylinder, kept if clear of it by >= radius
    pts = c + rng.uniform(-4, 4, (4000, 3))
    d_side = np.hypot(pts[:, 0] - k.base_ned_m[0], pts[:, 1] - k.base_ned_m[1]) - k.radius_m
    top = k.base_ned_m[2] - k.height_m
    d_top = top - pts[:, 2]  # above the top (smaller down) is positive
    outside = np.where((d_side > 0) & (d_top > 0), np.hypot(d_side, d_top),
                       np.maximum(d_side, d_top))
    clear = pts[outside >= SPEC.vehicle_radius_m]
    # where the lost vehicle may be: its centre moved by up to `drift` in any direction
    u = rng.normal(size=(64, 3))
    u = u / np.linalg.norm(u, axis=1, keepdims=True) * drift
    lost_at = np.vstack([c, c + u])
    d = clear[:, None, :] - lost_at[None, :, :]
    ratio = np.maximum(np.hypot(d[..., 0], d[..., 1]) / SPEC.horizontal_m,
                       np.abs(d[..., 2]) / SPEC.vertical_m)
    assert ratio.min() >= 1.0 - 1e-9


@given(pts=st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=6),
       occ=st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 1.5)),
                    min_size=1, max_size=3))
@settings(max_examples=100, deadline=None)
def test_landing_spots_keep_clear_of_lost_vehicles(pts, occ):
    pos = np.array([[n, e, -3.0] for n, e in pts])
    occupied = [(np.array([n, e, -2.0]), extra) for n, e, extra in occ]
    spots = plan_landing_spots(pos, SPEC, occupied=occupied)
    gap = SPEC.horizontal_m + 0.2
    for c, extra in occupied:
        assert np.all(np.hypot(*(spots[:, :2] - c[:2]).T) >= gap + extra - 1e-9)
    d = spots[:, None, :2] - spots[None, :, :2]
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(len(spots)) * 1e9
    assert dist.min() >= gap - 1e-9


class _FakeVehicle:
    def __init__(self, sysid, done):
        self.sysid, self.done = sysid, done

    async def wait_forever_unless_done(self):
        if self.done:
            return self.sysid
        await asyncio.Event().wait()


class _FakeLink:
    """Only what FleetMembers.run needs (pure logic: which outcomes it keeps)."""

    def __init__(self, done):
        self.done = done

    def vehicle(self, sysid):
        return _FakeVehicle(sysid, self.done[sysid])


def test_an_operation_waiting_on_a_vehicle_that_is_lost_returns_without_it():
    async def main():
        members = FleetMembers(_FakeLink({1: True, 2: False, 3: True}), [1, 2, 3])
        members.link.telemetry = type("T", (), {"snapshot": staticmethod(lambda s: None)})()
        members.link.clock = type("C", (), {"now_s": staticmethod(lambda: 5.0)})()
        seen = []
        members.on_lost(seen.append)
        task = asyncio.ensure_future(members.run(lambda v: v.wait_forever_unless_done()))
        await asyncio.sleep(0.01)
        assert not task.done()  # vehicle 2 holds the operation up
        members.mark_lost(2)
        result = await asyncio.wait_for(task, 1.0)
        assert result.outcomes == {1: 1, 3: 3}
        assert members.active == [1, 3]
        assert [lost.sysid for lost in seen] == [2]
        assert members.mark_lost(2) is None  # once only
        again = await members.run(lambda v: v.wait_forever_unless_done())
        assert again.outcomes == {1: 1, 3: 3}  # later operations leave it out

    asyncio.run(main())
