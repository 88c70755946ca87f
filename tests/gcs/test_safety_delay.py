"""The response delay of gcs/safety/delay.py and what it buys the supervisor.

- :func:`carry` against a closed form written here: p(T) = p₀ + v₀·T + ∫ (T − s)·a(s) ds over
  the delayed piecewise-constant acceleration, v(T) = v₀ + ∫ a(s) ds, each piece integrated
  exactly (no stepping), the piece boundaries found by a linear scan.
- A closed loop of two vehicles written here (double integrators that fly, 0.2 s late, what
  a PX4-like position controller makes of each setpoint) flown head-on through each other:
  the supervisor with its default response delay keeps them apart; the same supervisor told
  the vehicles respond at once lets them break the separation (measured 2026-12-25: 1.19
  and 0.01; the loopback run with two sim-vehicle processes flies 1.44–1.46).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_safety_supervisor import FakeLink, snap

from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Setpoint
from gcs.safety.delay import CommandHistory, carry
from gcs.safety.supervisor import SafetySupervisor, SupervisorParams

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def closed_form(p0, v0, t_from, t_to, times, accs, delay, u_before):
    """The state at t_to under a(s) = the command in effect at s − delay (u_before before the
    first), from the integrals above."""
    starts = [t + delay for t in times]
    pieces = []  # (s0, s1, a) covering [t_from, t_to]
    edges = sorted({t_from, t_to, *[s for s in starts if t_from < s < t_to]})
    for s0, s1 in itertools.pairwise(edges):
        a = np.asarray(u_before, float)
        for s, u in zip(starts, accs, strict=True):  # linear scan: the last start ≤ s0
            if s <= s0:
                a = np.asarray(u, float)
        pieces.append((s0, s1, a))
    T = t_to
    v = np.asarray(v0, float) + sum(((s1 - s0) * a for s0, s1, a in pieces), np.zeros(3))
    p = np.asarray(p0, float) + np.asarray(v0, float) * (T - t_from) + sum(
        (a * ((T - s0) ** 2 - (T - s1) ** 2) / 2 for s0, s1, a in pieces), np.zeros(3))
    return p, v


vec = st.tuples(*[st.floats(-8, 8, allow_nan=False)] * 3)


@settings(max_examples=200, deadline=None)
@given(p0=vec, v0=vec, u_before=vec,
       commands=st.lists(st.tuples(st.floats(0.0, 0.1), vec), min_size=0, max_size=8),
       delay=st.floats(0.0, 0.4), t_from=st.floats(-0.5, 1.0), span=st.floats(0.0, 1.0))
def test_carry_equals_the_closed_form(p0, v0, u_before, commands, delay, t_from, span):
    hist = CommandHistory(keep_s=100.0)
    t, times, accs = 0.0, [], []
    for gap, u in commands:
        t += gap
        hist.add(t, np.array(u))
        times.append(t)
        accs.append(u)
    p, v = carry(np.array(p0), np.array(v0), t_from, t_from + span, hist, delay,
                 np.array(u_before))
    p_ref, v_ref = closed_form(p0, v0, t_from, t_from + span, times, accs, delay, u_before)
    # Float round-off only: |values| ≤ 8 m/s² over ≤ 1 s, ≤ 10 pieces.
    np.testing.assert_allclose(v, v_ref, atol=1e-9)
    np.testing.assert_allclose(p, p_ref, atol=1e-9)


def test_history_keeps_what_is_still_in_effect_and_refuses_going_back():
    hist = CommandHistory(keep_s=0.5)
    for k in range(20):
        hist.add(0.1 * k, np.full(3, float(k)))
    # newest 1.9 s: entries after 1.4 s, plus the one in effect at 1.4 s (t = 1.4, k = 14)
    assert hist.t_s[0] == pytest.approx(1.4)
    assert len(hist) == 6
    with pytest.raises(ValueError, match="before the last one"):
        hist.add(1.0, np.zeros(3))


# ------------------------------------------------------------------ the closed loop
KP, KV, A_LIMIT = 2.6, 5.0, 8.0  # the vehicles' own position controller (PX4-like gains)
VEHICLE_DELAY_S = 0.2
DT_S = 0.005  # the vehicles' integration step (exact for the held accelerations)


def autopilot(sp: Setpoint, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """PX4's law, written again: a = a_ff + K_v·(v_sp + K_p·(p_sp − p) − v), per-axis limit."""
    return np.clip(sp.acc_ned_m_s2 + KV * (sp.vel_ned_m_s + KP * (sp.pos_ned_m - p) - v),
                   -A_LIMIT, A_LIMIT)


def fly_delayed(sup: SafetySupervisor, link: FakeLink, start: dict, goal: dict,
                metric, duration_s: float = 8.0) -> float:
    """Vehicles from ``start`` commanded to ``goal`` (sysid → NED m), each flying what a PX4-like
    autopilot makes of its setpoint VEHICLE_DELAY_S late; the supervisor and the stream at
    20 Hz, telemetry fresh each step. The least ``metric(positions)`` over ``duration_s``."""
    link.stream.set_filter(sup.filter_setpoint)
    p = {s: np.array(x, float) for s, x in start.items()}
    v = {s: np.zeros(3) for s in p}
    pending = {s: [(0.0, np.zeros(3))] for s in p}  # (time it takes effect, acceleration)
    sent = {}
    least = math.inf
    steps_per_tick = round(0.05 / DT_S)
    for k in range(round(duration_s / DT_S)):
        t = k * DT_S
        if k % steps_per_tick == 0:
            for s in p:
                link.telemetry.snaps[s] = snap(s, t, p[s], v[s])
            sup.step(t)
            for s in p:
                sent[s] = link.stream.filter(s, t, Setpoint(t, np.asarray(goal[s], float),
                                                            np.zeros(3), np.zeros(3)))
        for s in p:  # the autopilot's command from the held setpoint, flown DELAY later
            pending[s].append((t + VEHICLE_DELAY_S, autopilot(sent[s], p[s], v[s])))
            while len(pending[s]) > 1 and pending[s][1][0] <= t + 1e-12:
                pending[s].pop(0)
            a = pending[s][0][1]
            p[s] = p[s] + v[s] * DT_S + 0.5 * a * DT_S**2
            v[s] = v[s] + a * DT_S
        least = min(least, metric(p))
    return float(least)


def fly_head_on(params: SupervisorParams) -> float:
    """Two vehicles 10 m apart at one altitude, each commanded 1 m past the other's start.
    Smallest spec ratio of the true positions over 8 s."""
    link = FakeLink()
    sup = SafetySupervisor(link, [1, 2], SPEC, params, link.clock)
    return fly_delayed(sup, link, {1: [0.0, -5.0, -3.0], 2: [0.0, 5.0, -3.0]},
                       {1: [0.0, 6.0, -3.0], 2: [0.0, -6.0, -3.0]},
                       lambda p: SPEC.ratio(p[1][None], p[2][None])[0])


def test_the_delay_model_keeps_a_late_pair_apart_that_an_instant_model_does_not():
    assert fly_head_on(SupervisorParams()) >= 1.0
    # Told the vehicles respond at once, the supervisor brakes too late.
    assert fly_head_on(SupervisorParams(response_s=0.0)) < 1.0
