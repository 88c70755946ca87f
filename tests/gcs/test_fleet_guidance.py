"""The bridge's fleet-wide guidance (pure logic, injected send times): one stale or missing
worker trajectory puts every vehicle on the verified plan; the fleet returns to the local
trajectories only after all have been fresh for the hold-off; on the plan, a vehicle whose
plan has ended holds; the switches and the time on the plan are counted. A single vehicle's
GuidedReference (a fleet of one): its fresh local trajectory, else the plan, else hold.

Budget: < 2 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.workers.bridge import FleetGuidance, GuidedReference, Source
from tests.gcs.test_workers import _line


def _fleet(n, stale_s=0.5, holdoff_s=1.0, duration=20.0):
    """n vehicles on parallel 20 s plans 2 m apart, in one fleet."""
    fleet = FleetGuidance(stale_s=stale_s, holdoff_s=holdoff_s)
    glob = [_line([0, 2 * k, -2], [20, 2 * k, -2], 0.0, duration) for k in range(n)]
    return fleet, [GuidedReference(g, fleet) for g in glob]


def _publish(guided, t, dy=0.05):
    """A fresh local trajectory for each vehicle, planned at t (dy m beside its plan)."""
    for g in guided:
        p = g.global_ref.sample(t).pos_ned_m
        g.local = _line(p + np.array([0, dy, 0]), p + np.array([2, dy, 0]), t, 2.0,
                        samples=21)


def _sources(guided, t):
    """Which trajectory each vehicle's setpoint at t came from (the stream's order of calls)."""
    out = []
    for g in guided:
        assert not g.expired(t)
        sp = g.sample(t)
        on_plan = np.array_equal(sp.pos_ned_m, g.global_ref.sample(t).pos_ned_m)
        if not on_plan:  # then it is the local trajectory's setpoint, nothing else
            np.testing.assert_array_equal(sp.pos_ned_m, g.local.sample(t).pos_ned_m)
        out.append(Source.GLOBAL if on_plan else Source.LOCAL)
    return out


def test_one_stale_vehicle_switches_the_whole_fleet_to_the_plan():
    fleet, guided = _fleet(4)
    t = 0.0
    for _ in range(30):  # 1.5 s of 20 Hz ticks, every worker publishing at 10 Hz
        if round(t * 20) % 2 == 0:
            _publish(guided, t)
        src = _sources(guided, t)
        t = round(t + 0.05, 4)
    assert src == [Source.LOCAL] * 4
    assert fleet.mode == Source.LOCAL
    assert fleet.stats.fallbacks == 0
    # Vehicle 2's worker stops: once its trajectory is 0.5 s old, everyone is on the plan.
    t_stop = t
    while t < t_stop + 1.0:
        if round(t * 20) % 2 == 0:
            _publish([g for k, g in enumerate(guided) if k != 2], t)
        src = _sources(guided, t)
        fresh2 = t - guided[2].local.t_start_s <= 0.5
        assert src == ([Source.LOCAL] * 4 if fresh2 else [Source.GLOBAL] * 4), t
        t = round(t + 0.05, 4)
    assert fleet.stats.fallbacks == 1
    assert fleet.stats.max_switch_step_m == pytest.approx(0.05, abs=1e-9)


def test_the_fleet_returns_only_after_all_are_fresh_for_the_holdoff():
    fleet, guided = _fleet(3, stale_s=0.5, holdoff_s=1.0)
    for t in (0.0, 0.5, 1.0):  # every vehicle fresh from 0.0: local at 1.0, not before
        _publish(guided, t)
        assert _sources(guided, t) == [Source.LOCAL if t >= 1.0 else Source.GLOBAL] * 3
    guided[0].local = None  # a vehicle with no trajectory (its worker restarted)
    assert _sources(guided, 1.05) == [Source.GLOBAL] * 3
    t = 1.1
    for _ in range(40):  # 2 s: all fresh except one tick at 1.6 s, where vehicle 1 is stale
        _publish(guided if abs(t - 1.6) > 1e-9 else [guided[0], guided[2]], t)
        if abs(t - 1.6) < 1e-9:
            guided[1].local = _line([0, 2, -2], [1, 2, -2], 0.5, 2.0)  # planned 1.1 s ago
        expected = Source.LOCAL if t >= 1.65 + 1.0 - 1e-9 else Source.GLOBAL
        assert _sources(guided, t) == [expected] * 3, t
        t = round(t + 0.05, 4)
    assert (fleet.stats.fallbacks, fleet.stats.returns) == (1, 1)
    assert fleet.stats.on_plan_s == pytest.approx(2.65 - 1.05)  # from the fallback to the return


def test_on_the_plan_a_vehicle_holds_once_its_plan_has_ended():
    fleet, guided = _fleet(2, stale_s=0.5, holdoff_s=0.0, duration=2.0)
    _publish(guided, 1.9)
    assert all(not g.expired(1.9) for g in guided)
    assert fleet.mode == Source.LOCAL
    assert not guided[0].expired(2.3)  # local trajectories (fresh, to 3.9) outlive the plan
    guided[1].local = None  # one worker gone after the plan's end: all on the plan → hold
    assert all(g.expired(2.5) for g in guided)
    assert fleet.stats.fallbacks == 0  # the plan had ended: no fallback counted, no plan time
    assert fleet.stats.on_plan_s == 0.0
    _publish(guided, 2.6)  # all fresh again: local trajectories re-installed after 0 s hold-off
    assert not any(g.expired(2.6) for g in guided)


@pytest.mark.parametrize("make", [
    lambda glob: GuidedReference(glob, stale_s=0.5),  # a fleet of one, made by the reference
    lambda glob: GuidedReference(glob, FleetGuidance(stale_s=0.5, holdoff_s=0.0)),
], ids=["own-fleet", "given-fleet"])
@settings(max_examples=50)
@given(st.floats(0, 30), st.floats(0, 3))
def test_a_single_vehicle_uses_its_fresh_local_else_the_plan(make, t, age):
    glob = _line([0, 0, -2], [20, 0, -2], 0.0, 20.0)  # the plan ends at 20 s
    g = make(glob)
    local = _line([0, 1, -2], [2, 1, -2], t - age, 2.0, samples=21)
    g.local = local
    fresh = t - local.t_start_s <= 0.5  # planned at most stale_s ago (age, as floats see it)
    sp = g.sample(t)
    chosen = local if fresh else glob
    np.testing.assert_array_equal(sp.pos_ned_m, chosen.sample(t).pos_ned_m)
    assert g.samples == {Source.LOCAL: int(fresh), Source.GLOBAL: int(not fresh)}
    # The stream holds only when neither a fresh local trajectory nor the plan is left.
    assert g.expired(t) == (t > 20.0 and not fresh)


def test_guided_reference_expires_only_when_both_do():
    g = GuidedReference(_line([0, 0, -2], [1, 0, -2], 0.0, 1.0), stale_s=0.5)
    assert not g.expired(0.5)
    assert g.expired(1.5)  # no local, global over → the stream holds
    g.local = _line([1, 0, -2], [1.5, 0, -2], 1.4, 2.0)
    assert not g.expired(1.5)
    assert g.expired(2.5)  # local planned 1.1 s ago: stale
