"""The time governor: its pause/resume rule against an oracle written from the docstring; the
plan-time warp (continuous, rate = dτ/dt, no jump at a restart); the bridge's stop (every
vehicle decelerates along its plan at one common plan time) and restart (the plan shifted,
the old-clock local trajectories dropped)."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.trajectory import Trajectory
from gcs.workers.bridge import FleetGuidance, GuidedReference, Source
from gcs.workers.governor import Action, Governor, GovernorLogic, GovernorParams
from gcs.workers.timewarp import TimeWarp

P = GovernorParams(pause_lag_m=1.0, resume_lag_m=0.4, resume_hold_s=1.0, period_s=0.1)


def oracle(samples):
    """The documented rule, step by step: pause when lag > 1.0, safety, or workers late;
    resume when lag < 0.4, no safety and no late worker for >= 1.0 s in a row (measured from
    the first clear sample)."""
    paused, clear_since, out = False, None, []
    for t, lag, safe, late in samples:
        if not paused:
            if lag > 1.0 or safe or late:
                paused, clear_since = True, None
                out.append("pause")
            else:
                out.append("none")
            continue
        if lag < 0.4 and not safe and not late:
            clear_since = t if clear_since is None else clear_since
            if t - clear_since >= 1.0:
                paused, clear_since = False, None
                out.append("resume")
                continue
        else:
            clear_since = None
        out.append("none")
    return out


@given(st.lists(st.tuples(st.floats(0.0, 2.0), st.booleans(), st.booleans()), min_size=1,
                max_size=200))
@settings(max_examples=200, deadline=None)
def test_pause_and_resume_follow_the_rule(steps):
    samples = [(0.1 * k, lag, safe, late) for k, (lag, safe, late) in enumerate(steps)]
    logic = GovernorLogic(P)
    got = [logic.update(t, lag, safe, late).value for t, lag, safe, late in samples]
    assert got == oracle(samples)
    # never two pauses without a resume between them, and a resume only after a pause
    seq = [a for a in got if a != "none"]
    assert all(a != b for a, b in itertools.pairwise(seq))
    assert not seq or seq[0] == "pause"


def test_hysteresis_a_lag_between_the_thresholds_neither_pauses_nor_resumes():
    logic = GovernorLogic(P)
    assert logic.update(0.0, 0.9, False) is Action.NONE  # below pause
    assert logic.update(0.1, 1.01, False) is Action.PAUSE
    for k in range(2, 40):  # 0.7 m: no longer pausing-level, not yet resume-level
        assert logic.update(0.1 * k, 0.7, False) is Action.NONE
    assert logic.paused
    assert logic.update(4.0, 0.3, False) is Action.NONE
    assert logic.update(4.9, 0.3, False) is Action.NONE  # 0.9 s clear
    assert logic.update(5.0, 0.3, True) is Action.NONE  # the supervisor again: restart
    assert logic.update(5.5, 0.3, False) is Action.NONE
    assert logic.update(6.5, 0.3, False) is Action.RESUME  # 1.0 s clear


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="resume_lag_m"):
        GovernorParams(pause_lag_m=0.5, resume_lag_m=0.5)


def _line(t0, p0, v, duration):
    t = np.linspace(t0, t0 + duration, 21)
    p = np.asarray(p0)[None, :] + np.outer(t - t0, v)
    vel = np.tile(v, (len(t), 1))
    return Trajectory(t, p, vel, np.zeros_like(p))


def test_bridge_stop_ramps_plan_time_to_rest_and_restart_shifts_the_plan():
    fleet = FleetGuidance(holdoff_s=0.0)
    fleet.warp = TimeWarp(ramp_s=2.0)
    v = np.array([1.0, 0.0, 0.0])
    plan = _line(10.0, [0.0, 0.0, -3.0], v, 40.0)
    other = _line(10.0, [0.0, 5.0, -3.0], 2 * v, 40.0)
    a, b = GuidedReference(plan, fleet), GuidedReference(other, fleet)
    np.testing.assert_allclose(a.sample(15.0).pos_ned_m, [5.0, 0.0, -3.0])
    fleet.stop(15.0)
    # rests at plan time 15 + ramp/2 = 16: x = 6 for a, 12 for b, both at the same plan time
    for t in (17.0, 20.0, 40.0):
        sa, sb = a.sample(t), b.sample(t)
        np.testing.assert_allclose(sa.pos_ned_m, [6.0, 0.0, -3.0])
        np.testing.assert_allclose(sb.pos_ned_m, [12.0, 5.0, -3.0])
        np.testing.assert_allclose(sa.vel_ned_m_s, 0.0)
        assert not a.expired(t)
    # during the ramp: a decelerates (chain rule) and both stay at one plan time
    mid = a.sample(16.0)
    np.testing.assert_allclose(mid.vel_ned_m_s, v * 0.5)
    np.testing.assert_allclose(mid.acc_ned_m_s2, v * (-0.5))
    assert (b.sample(16.0).pos_ned_m[0]) == pytest.approx(2 * mid.pos_ned_m[0])
    a.local = _line(15.0, [9.0, 9.0, -3.0], np.zeros(3), 5.0)  # planned on the old clock
    shift = fleet.restart(40.0)
    assert shift == pytest.approx(40.0 + 1.0 - 16.0)
    assert fleet.mode == Source.GLOBAL
    assert a.local is None
    np.testing.assert_allclose(a.sample(40.0).pos_ned_m, [6.0, 0.0, -3.0])  # from rest
    np.testing.assert_allclose(a.sample(40.0).vel_ned_m_s, 0.0)
    np.testing.assert_allclose(a.sample(45.0).pos_ned_m, [6.0 + 4.0, 0.0, -3.0])  # after ramp
    np.testing.assert_allclose(a.sample(45.0).vel_ned_m_s, v)
    assert a.global_ref.t_end_s == pytest.approx(plan.t_end_s + shift)


@given(ramp=st.floats(0.2, 5.0), t_stop=st.floats(0.0, 50.0), wait=st.floats(0.0, 20.0))
@settings(max_examples=100, deadline=None)
def test_time_warp_is_continuous_and_its_rate_is_the_derivative(ramp, t_stop, wait):
    w = TimeWarp(ramp_s=ramp)
    w.stop(t_stop)
    t_restart = t_stop + wait
    ts = np.linspace(t_stop, t_restart, 400, endpoint=False)
    taus = np.array([w.at(t)[0] for t in ts])
    rates = np.array([w.at(t)[1] for t in ts])
    assert np.all(np.diff(taus) >= -1e-12)  # plan time never runs backwards
    assert np.all((rates >= 0.0) & (rates <= 1.0))
    if wait > 1e-3:  # a numerical derivative needs a span
        num = np.gradient(taus, ts)
        np.testing.assert_allclose(num[1:-1], rates[1:-1], atol=2 * (ts[1] - ts[0]) / ramp + 1e-9)
    tau_before = w.at(t_restart)[0]
    shift = w.restart(t_restart)
    assert w.at(t_restart)[0] == pytest.approx(tau_before + shift)  # no jump (shifted axis)
    assert w.at(t_restart)[1] == 0.0
    assert w.at(t_restart + ramp + 1e-9) == (t_restart + ramp + 1e-9, 1.0, 0.0)  # back on time
    assert not w.active


def test_governor_pauses_and_resumes_the_mission_through_its_callbacks():
    class Clock:
        speedup = 1.0

        def wall_seconds(self, dt):
            return dt

    lag = {"v": 0.0}
    actions = []
    def resume(t):
        actions.append(("resume", round(t, 6)))
        return 2.5  # the shift the mission clock takes

    gov = Governor(Clock(), lambda t: {7: lag["v"], 8: 0.1}, lambda: False,
                   lambda t: actions.append(("freeze", t)), resume, P)
    gov.step(0.0)
    lag["v"] = 1.5
    gov.step(0.1)
    lag["v"] = 0.2
    for k in range(2, 30):
        gov.step(0.1 * k)
    assert actions == [("freeze", 0.1), ("resume", pytest.approx(1.2))]
    s = gov.summary()
    assert s["pauses"] == 1
    assert s["log"][0]["reason"] == "vehicle 7 lags 1.50 m"
    assert s["max_lag_m"] == 1.5
    assert s["time_paused_s"] == pytest.approx(2.5)
    assert not s["paused_at_end"]
    assert math.isfinite(gov.pauses[0].duration_s)


def test_late_workers_pause_the_mission_until_they_are_on_time_again():
    class Clock:
        speedup = 1.0

        def wall_seconds(self, dt):
            return dt

    late: list[str] = []
    actions = []
    gov = Governor(Clock(), lambda t: {7: 0.1}, lambda: False,
                   lambda t: actions.append(("freeze", t)),
                   lambda t: actions.append(("resume", round(t, 6))) or 1.0, P,
                   late_workers=lambda: list(late))
    gov.step(0.0)
    late[:] = ["w0", "w1"]
    gov.step(0.1)
    for k in range(2, 20):  # still late: no resume however small the lag
        gov.step(0.1 * k)
    late.clear()
    for k in range(20, 40):
        gov.step(0.1 * k)
    assert actions == [("freeze", 0.1), ("resume", pytest.approx(3.0))]
    s = gov.summary()
    assert s["log"][0]["reason"] == "workers w0, w1 late"
    assert s["slowest_rate"] == 0.0
    assert Governor(Clock(), lambda t: {}, lambda: False, print, print, P).summary()[
        "slowest_rate"] == 1.0
