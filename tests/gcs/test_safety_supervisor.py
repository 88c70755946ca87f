"""SafetySupervisor's logic with a fake link (telemetry snapshots and a stream that only holds
the filter hook): who is overridden, what the override commands, release after the clear hold,
hold-all on stale telemetry, the intervention log and summary; and the stream hook itself on
the real SetpointStream."""

import math

import numpy as np

from gcs.clock import SharedClock
from gcs.link.telemetry import VehicleTelemetry
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Setpoint
from gcs.model.vehicle import LandedState
from gcs.safety.setpoints import setpoint_from_acceleration
from gcs.safety.supervisor import SafetySupervisor, SupervisorParams

SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def snap(sysid, t_s, pos, vel):
    nan = math.nan
    return VehicleTelemetry(sysid, t_s, np.asarray(pos, float), np.asarray(vel, float),
                            np.asarray(pos, float), t_s, 0.0, 0.0, 0.0, "OFFBOARD", True,
                            LandedState.IN_AIR, nan, nan, t_s, "px4")


class FakeTelemetry:
    def __init__(self):
        self.snaps = {}

    def snapshot(self, sysid):
        return self.snaps.get(sysid)


class FakeStream:
    period_s = 0.05

    def __init__(self):
        self.filter = None

    def set_filter(self, f):
        self.filter = f


class FakeLink:
    def __init__(self):
        self.telemetry, self.stream, self.clock = FakeTelemetry(), FakeStream(), SharedClock()


def point(t, pos, vel=(0, 0, 0)):
    return Setpoint(t, np.asarray(pos, float), np.asarray(vel, float), np.zeros(3))


def rig(states, params=None):
    """states: sysid -> (pos, vel); every vehicle commanded to fly to the origin."""
    link = FakeLink()
    sup = SafetySupervisor(link, sorted(states), SPEC, params or SupervisorParams(), link.clock)
    link.stream.set_filter(sup.filter_setpoint)
    for s, (p, v) in states.items():
        link.telemetry.snaps[s] = snap(s, 0.0, p, v)
    return link, sup


def command(link, t, targets):
    """The stream sending each vehicle its commanded setpoint; returns what went out."""
    return {s: link.stream.filter(s, t, sp) for s, sp in targets.items()}


def test_head_on_pair_is_overridden_apart_and_a_distant_vehicle_passes_unchanged():
    link, sup = rig({1: ([0, -2.0, -5], [0, 2.0, 0]), 2: ([0, 2.0, -5], [0, -2.0, 0]),
                     3: ([30, 0, -5], [0, 0, 0])})
    targets = {1: point(0, [0, 5, -5]), 2: point(0, [0, -5, -5]), 3: point(0, [31, 0, -5])}
    command(link, 0.0, targets)
    res = sup.step(0.0)
    assert res is not None
    assert sup.overridden() == [1, 2]
    assert sup.active
    out = command(link, 0.02, targets)
    assert out[3] is targets[3]  # untouched object
    # 1 is south of 2 and flying north: its override brakes (acceleration south, −e)
    assert out[1].acc_ned_m_s2[1] < 0
    assert out[2].acc_ned_m_s2[1] > 0
    # the override is the filtered acceleration's setpoint from the state carried to t: the
    # state measured at 0.0 (age 0, so it is the state now), flying u from now on
    k1 = [1, 2, 3].index(1)
    u = res.u_ned_m_s2[k1]
    p, v = np.array([0, -2.0, -5]), np.array([0, 2.0, 0])
    dt = 0.02
    expect = setpoint_from_acceleration(0.02, p + v * dt + 0.5 * u * dt * dt, v + u * dt, u,
                                        link.stream.period_s / 2)
    np.testing.assert_allclose(out[1].pos_ned_m, expect.pos_ned_m, atol=1e-12)
    np.testing.assert_allclose(out[1].vel_ned_m_s, expect.vel_ned_m_s, atol=1e-12)
    summary = sup.stats.summary()
    assert summary["filtered_steps"] == 1
    assert summary["worst_ratio"] == round(4.0 / 0.8, 4)


def test_clear_fleet_is_never_touched():
    link, sup = rig({1: ([0, 0, -5], [0, 0, 0]), 2: ([0, 4, -5], [0, 0, 0])})
    targets = {1: point(0, [0, -1, -5]), 2: point(0, [0, 5, -5])}  # moving apart
    for k in range(10):
        t = 0.05 * k
        out = command(link, t, targets)
        assert out[1] is targets[1]
        assert out[2] is targets[2]
        sup.step(t)
        assert not sup.active
    assert sup.stats.summary()["interventions"] == 0


def test_override_is_released_after_the_clear_hold_and_the_episode_is_logged():
    # No response delay: the logged pair is the measured one (test_safety_delay.py has the
    # delay's own tests).
    params = SupervisorParams(clear_hold_s=0.3, response_s=0.0)
    link, sup = rig({1: ([0, -1.5, -5], [0, 1.5, 0]), 2: ([0, 1.5, -5], [0, -1.5, 0])}, params)
    changes = []
    sup.on_active(changes.append)
    targets = {1: point(0, [0, 5, -5]), 2: point(0, [0, -5, -5])}
    command(link, 0.0, targets)
    sup.step(0.0)
    assert sup.active
    # they stop; the mission now commands them apart
    link.telemetry.snaps = {1: snap(1, 0.1, [0, -1.4, -5], [0, 0, 0]),
                            2: snap(2, 0.1, [0, 1.4, -5], [0, 0, 0])}
    apart = {1: point(0.1, [0, -3, -5]), 2: point(0.1, [0, 3, -5])}
    t = 0.1
    released = math.nan
    while sup.active and t < 2.0:
        released = t
        command(link, t, apart)
        link.telemetry.snaps = {s: snap(s, t, sn.pos_ned_m, sn.vel_ned_m_s)
                                for s, sn in link.telemetry.snaps.items()}
        sup.step(t)
        t += 0.05
    assert not sup.active
    # the last change was at t = 0 (from 0.1 on the command is apart): released at the first
    # step ≥ clear_hold_s after it
    assert 0.3 - 1e-9 <= released <= 0.35 + 1e-9
    assert changes == [True, False]
    out = command(link, t, apart)
    assert out[1] is apart[1]
    summary = sup.stats.summary()
    assert summary["interventions"] == 1
    log = summary["intervention_log"][0]
    assert log["vehicles"] == [1, 2]
    assert log["pairs"][0]["a"] == 1
    assert log["pairs"][0]["distance_m"] == 3.0
    # 3 m apart closing at 3 m/s, D = 0.8 m + margin: h = √(2A(d − D)) + ḋ
    b = SupervisorParams().barrier
    depth = 0.8 + b.margin_m
    assert log["pairs"][0]["h_m_s"] == round(math.sqrt(2 * b.a_brake_m_s2 * (3.0 - depth)) - 3.0,
                                             3)
    assert summary["time_intervening_s"] >= 0.3


def test_stale_vehicle_near_others_escalates_to_hold_all_and_brakes_the_rest():
    # No response delay: the brake acts on the measured velocities (with one, on the velocities
    # 0.2 s on, after the vehicles' own accelerations towards their targets).
    params = SupervisorParams(stale_timeout_s=0.5, response_s=0.0)
    link, sup = rig({1: ([0, 0, -5], [1.0, 0, 0]), 2: ([0, 4, -5], [0, -1.0, 0]),
                     3: ([0, 8, -5], [0, 0, 0])}, params)
    held = []
    sup.on_hold_all(held.append)
    targets = {s: point(0, [5, 4 * (s - 1), -5]) for s in (1, 2, 3)}
    command(link, 0.0, targets)
    sup.step(0.0)
    assert not sup.active
    # vehicle 3 goes silent (its snapshot stays at t = 0); the others keep reporting
    t = 0.6
    link.telemetry.snaps[1] = snap(1, t, [0.6, 0, -5], [1.0, 0, 0])
    link.telemetry.snaps[2] = snap(2, t, [0, 3.4, -5], [0, -1.0, 0])
    command(link, t, targets)
    sup.step(t)
    assert len(held) == 1
    assert held[0].sysids == (3,)
    assert sup.holding_all
    assert sup.overridden() == [1, 2]
    out = command(link, t + 0.01, targets)
    assert out[1].acc_ned_m_s2[0] < 0  # braking its northward velocity
    assert out[2].acc_ned_m_s2[1] > 0
    assert sup.stats.summary()["escalations"] == 1
    # fresh again: hold-all clears
    link.telemetry.snaps[3] = snap(3, t + 0.05, [0, 8, -5], [0, 0, 0])
    sup.step(t + 0.05)
    assert not sup.holding_all
    assert len(held) == 1


def test_stale_vehicle_far_from_everyone_does_not_escalate():
    link, sup = rig({1: ([0, 0, -5], [0, 0, 0]), 2: ([0, 4, -5], [0, 0, 0]),
                     3: ([60, 0, -5], [0, 0, 0])})
    targets = {s: point(0, [0, 4 * (s - 1), -5]) for s in (1, 2)}
    command(link, 0.0, targets)
    link.telemetry.snaps[1] = snap(1, 2.0, [0, 0, -5], [0, 0, 0])
    link.telemetry.snaps[2] = snap(2, 2.0, [0, 4, -5], [0, 0, 0])
    command(link, 2.0, targets)
    sup.step(2.0)
    assert not sup.holding_all


def test_governed_hold_all_only_signals_and_leaves_the_setpoints_to_the_governor():
    """With brake_on_hold_all=False (a mission whose governor stops plan time for the whole
    fleet) a stale vehicle near others makes the supervisor active and calls its listeners,
    but it brakes nobody: the setpoints pass unchanged."""
    params = SupervisorParams(stale_timeout_s=0.5, brake_on_hold_all=False)
    link, sup = rig({1: ([0, 0, -5], [1.0, 0, 0]), 2: ([0, 4, -5], [0, -1.0, 0]),
                     3: ([0, 8, -5], [0, 0, 0])}, params)
    held = []
    sup.on_hold_all(held.append)
    targets = {s: point(0, [5, 4 * (s - 1), -5]) for s in (1, 2, 3)}
    command(link, 0.0, targets)
    sup.step(0.0)
    t = 0.6
    link.telemetry.snaps[1] = snap(1, t, [0.6, 0, -5], [1.0, 0, 0])
    link.telemetry.snaps[2] = snap(2, t, [0, 3.4, -5], [0, -1.0, 0])
    command(link, t, targets)
    sup.step(t)
    assert [h.sysids for h in held] == [(3,)]
    assert sup.holding_all
    assert sup.active  # the governor pauses on this
    assert sup.overridden() == []
    out = command(link, t + 0.01, targets)
    for s in (1, 2, 3):
        np.testing.assert_array_equal(out[s].pos_ned_m, targets[s].pos_ned_m)
        np.testing.assert_array_equal(out[s].acc_ned_m_s2, targets[s].acc_ned_m_s2)
