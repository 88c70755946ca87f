"""The time governor: its pause/resume rule against an oracle written from the docstring, and
the bridge's pause (every vehicle holds the point it was told to be at; on resume the plan is
shifted by the pause and the old-clock local trajectories are dropped)."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.trajectory import Trajectory
from gcs.workers.bridge import FleetGuidance, GuidedReference, Source
from gcs.workers.governor import Action, Governor, GovernorLogic, GovernorParams

P = GovernorParams(pause_lag_m=1.0, resume_lag_m=0.4, resume_hold_s=1.0, period_s=0.1)


def oracle(samples):
    """The documented rule, step by step: pause when lag > 1.0 or safety; resume when lag < 0.4
    and no safety for >= 1.0 s in a row (measured from the first clear sample)."""
    paused, clear_since, out = False, None, []
    for t, lag, safe in samples:
        if not paused:
            if lag > 1.0 or safe:
                paused, clear_since = True, None
                out.append("pause")
            else:
                out.append("none")
            continue
        if lag < 0.4 and not safe:
            clear_since = t if clear_since is None else clear_since
            if t - clear_since >= 1.0:
                paused, clear_since = False, None
                out.append("resume")
                continue
        else:
            clear_since = None
        out.append("none")
    return out


@given(st.lists(st.tuples(st.floats(0.0, 2.0), st.booleans()), min_size=1, max_size=200))
@settings(max_examples=200, deadline=None)
def test_pause_and_resume_follow_the_rule(steps):
    samples = [(0.1 * k, lag, safe) for k, (lag, safe) in enumerate(steps)]
    logic = GovernorLogic(P)
    got = [logic.update(t, lag, safe).value for t, lag, safe in samples]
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


def test_bridge_pause_holds_the_current_point_and_resume_shifts_the_plan():
    fleet = FleetGuidance(holdoff_s=0.0)
    plan = _line(10.0, [0.0, 0.0, -3.0], np.array([1.0, 0.0, 0.0]), 20.0)
    g = GuidedReference(plan, fleet)
    before = g.sample(15.0)
    np.testing.assert_allclose(before.pos_ned_m, [5.0, 0.0, -3.0])
    fleet.freeze(15.0)
    for t in (15.0, 16.0, 40.0):  # paused: the point of the pause, standing still
        sp = g.sample(t)
        np.testing.assert_allclose(sp.pos_ned_m, [5.0, 0.0, -3.0])
        np.testing.assert_allclose(sp.vel_ned_m_s, 0.0)
        np.testing.assert_allclose(sp.acc_ned_m_s2, 0.0)
        assert not g.expired(t)
        np.testing.assert_allclose(g.position_at(t), [5.0, 0.0, -3.0])
    g.local = _line(15.0, [9.0, 9.0, -3.0], np.zeros(3), 5.0)  # planned on the old clock
    fleet.thaw(4.0)  # resumed after 4 s
    assert fleet.mode == Source.GLOBAL
    assert g.local is None
    np.testing.assert_allclose(g.sample(19.0).pos_ned_m, [5.0, 0.0, -3.0])  # from the same point
    np.testing.assert_allclose(g.sample(21.0).pos_ned_m, [7.0, 0.0, -3.0])
    assert g.global_ref.t_end_s == pytest.approx(plan.t_end_s + 4.0)


def test_governor_pauses_and_resumes_the_mission_through_its_callbacks():
    class Clock:
        speedup = 1.0

        def wall_seconds(self, dt):
            return dt

    lag = {"v": 0.0}
    actions = []
    gov = Governor(Clock(), lambda t: {7: lag["v"], 8: 0.1}, lambda: False,
                   lambda t: actions.append(("freeze", t)),
                   lambda paused: actions.append(("resume", round(paused, 6))), P)
    gov.step(0.0)
    lag["v"] = 1.5
    gov.step(0.1)
    lag["v"] = 0.2
    for k in range(2, 30):
        gov.step(0.1 * k)
    assert actions == [("freeze", 0.1), ("resume", pytest.approx(1.1))]
    s = gov.summary()
    assert s["pauses"] == 1
    assert s["log"][0]["reason"] == "vehicle 7 lags 1.50 m"
    assert s["max_lag_m"] == 1.5
    assert s["time_paused_s"] == pytest.approx(1.1)
    assert not s["paused_at_end"]
    assert math.isfinite(gov.pauses[0].duration_s)
