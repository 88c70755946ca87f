"""The worker's side of the mission clock (``wait_for_clock``, ``ClockedPlan.follow`` and
``follow_on``) and the ObstaclePublisher, over two real Zenoh sessions on loopback.

Oracles: a shifted reference is the plan's samples at t + offset (written out here); the
hello4 drone's scripted position is computed here from the scenario text (ping-pong between
N 9 E −6 and N 9 E 6 at 7.5 m height, 1 m/s, from t = 0), not with MovingObstacle.
"""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bus_testing import open_listening_bus

from gcs.bus.config import BusConfig
from gcs.bus.zenoh_bus import ZenohBus
from gcs.clock import SharedClock
from gcs.config import load_scenario
from gcs.model.mission_clock import MissionClock
from gcs.model.trajectory import Trajectory
from gcs.workers.mission_clock import ClockedPlan, ClockTimeoutError, wait_for_clock
from gcs.workers.obstacles import ObstaclePublisher

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 5.0


@pytest.fixture
def pair():
    sub, where = open_listening_bus(
        lambda listen: BusConfig(fleet="cp", listen=(listen,), open_delay_s=0.05))
    pub = ZenohBus(BusConfig(fleet="cp", connect=(where,), open_delay_s=0.05))
    assert pub.wait_connected(WAIT_S)
    yield pub, sub
    pub.close()
    sub.close()


def plan() -> dict[int, Trajectory]:
    t = np.array([0.0, 1.0, 2.0])
    pos = np.array([[0.0, 0.0, -2.0], [1.0, 0.0, -2.0], [2.0, 0.0, -2.0]])
    vel = np.tile([1.0, 0.0, 0.0], (3, 1))
    return {1: Trajectory(t, pos, vel, np.zeros((3, 3))),
            2: Trajectory(t, pos + np.array([0.0, 2.0, 0.0]), vel, np.zeros((3, 3)))}


# ------------------------------------------------------------------ ClockedPlan
def test_references_are_the_plan_moved_by_the_offset():
    clocked = ClockedPlan(plan(), MissionClock(10.0, epoch=1))
    refs = clocked.references()
    assert sorted(refs) == [1, 2]
    for v, ref in refs.items():
        np.testing.assert_array_equal(ref.t_s, [10.0, 11.0, 12.0])
        np.testing.assert_array_equal(ref.pos_ned_m, plan()[v].pos_ned_m)
        np.testing.assert_allclose(ref.sample(11.5).pos_ned_m, plan()[v].sample(1.5).pos_ned_m)


def test_follow_takes_only_a_higher_epoch():
    clocked = ClockedPlan(plan(), MissionClock(10.0, epoch=2))
    assert clocked.follow(None) is False
    assert clocked.follow(MissionClock(99.0, epoch=2)) is False  # same epoch: a re-publication
    assert clocked.follow(MissionClock(99.0, epoch=1)) is False  # older
    assert clocked.clock == MissionClock(10.0, epoch=2)
    assert clocked.follow(MissionClock(20.0, epoch=3)) is True
    assert clocked.references()[1].t_start_s == 20.0


def test_follow_on_reshifts_on_the_bus_thread_for_higher_epochs_only(pair):
    pub, sub = pair
    clocked = ClockedPlan(plan(), MissionClock(10.0, epoch=1))
    applied: list[tuple[float, int]] = []  # (start of vehicle 1's reference, thread)
    done = threading.Event()

    def apply(refs):
        applied.append((refs[1].t_start_s, threading.get_ident()))
        done.set()

    subscription = clocked.follow_on(sub, apply)
    try:
        time.sleep(0.2)  # the subscription reaches the publisher's session
        for clock in (MissionClock(30.0, epoch=2), MissionClock(40.0, epoch=2),
                      MissionClock(50.0, epoch=1)):
            pub.publish_mission_clock(clock)
        assert done.wait(WAIT_S)
        # Everything before the next epoch has arrived once a later sample has.
        seen = threading.Event()
        probe = sub.subscribe_mission_clock(lambda c: c.epoch == 4 and seen.set())
        pub.publish_mission_clock(MissionClock(60.0, epoch=4))
        assert seen.wait(WAIT_S)
        probe.close()
        deadline = time.monotonic() + WAIT_S
        while len(applied) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        subscription.close()
    assert [t for t, _ in applied] == [30.0, 60.0]
    assert all(thread != threading.get_ident() for _, thread in applied)
    assert clocked.clock == MissionClock(60.0, epoch=4)


# ------------------------------------------------------------------ wait_for_clock
def test_wait_for_clock_gets_a_beacon_that_started_before_it(pair):
    pub, sub = pair
    stop = threading.Event()
    beacon_stop = threading.Event()

    def beacon():  # re-published every 0.1 s, as MissionClockBeacon does every period_s
        while not beacon_stop.is_set():
            pub.publish_mission_clock(MissionClock(12.5, epoch=3))
            beacon_stop.wait(0.1)

    thread = threading.Thread(target=beacon)
    thread.start()
    try:
        time.sleep(0.3)  # published before the worker subscribes: the first samples are gone
        assert wait_for_clock(sub, WAIT_S, stop) == MissionClock(12.5, epoch=3)
    finally:
        beacon_stop.set()
        thread.join()


def test_wait_for_clock_times_out_naming_the_key(pair):
    _, sub = pair
    t0 = time.monotonic()
    with pytest.raises(ClockTimeoutError, match=r"no mission clock on swarm/cp/mission/clock "
                                                r"within 0\.5 s"):
        wait_for_clock(sub, 0.5, threading.Event())
    assert time.monotonic() - t0 >= 0.5


def test_wait_for_clock_returns_none_when_stopped(pair):
    _, sub = pair
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    t0 = time.monotonic()
    assert wait_for_clock(sub, 30.0, stop) is None
    assert time.monotonic() - t0 < 5.0  # stopped long before the 30 s timeout


# ------------------------------------------------------------------ ObstaclePublisher
def drone_ned(tau_s: float) -> np.ndarray:
    """hello4's "drone" (scenario text): E from −6 to 6 and back at 1 m/s, N 9, height 7.5."""
    s = tau_s % 24.0
    east = -6.0 + s if s <= 12.0 else 6.0 - (s - 12.0)
    return np.array([9.0, east, -7.5])


def test_obstacle_states_follow_the_script_on_the_plan_clock(pair):
    pub, sub = pair
    moving = load_scenario(ROOT / "scenarios" / "hello4.toml").world.moving
    assert [o.name for o in moving] == ["drone"]
    clock = SharedClock(epoch_s=time.monotonic() - 100.0)  # shared time ≈ 100 s now
    states = []
    sub.subscribe_obstacles(states.append)
    publisher = ObstaclePublisher(pub, moving, clock, period_s=0.05)
    publisher.offset_s = 7.0  # the plan's clock: τ = t − 7

    async def fly() -> int:
        publisher.start()
        await asyncio.sleep(1.0)
        await publisher.stop()
        return publisher.published

    time.sleep(0.2)  # the subscription reaches the publisher's session
    published = asyncio.run(fly())
    time.sleep(0.3)
    got = len(states)
    time.sleep(0.3)
    assert len(states) == got  # nothing after stop
    assert got == published >= 5
    stamps = [s.t_s for s in states]
    assert stamps == sorted(stamps)
    assert 100.0 < stamps[0] < stamps[-1] < 102.0
    for s in states:
        assert s.name == "drone"
        assert s.radius_m == 0.4
        np.testing.assert_allclose(s.pos_ned_m, drone_ned(s.t_s - 7.0), atol=1e-9)
        s_mod = (s.t_s - 7.0) % 12.0
        if 0.01 < s_mod < 11.99:  # away from the turn-arounds, the speed is exactly 1 m/s
            direction = 1.0 if (s.t_s - 7.0) % 24.0 < 12.0 else -1.0
            np.testing.assert_allclose(s.vel_ned_m_s, [0.0, direction, 0.0], atol=1e-6)
