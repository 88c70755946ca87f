"""One behavioural suite, run on the memory bus and on the Zenoh bus (two sessions of this
process joined over a loopback TCP link): the same semantics, sample for sample — the mission
clock (ordered by epoch; a late subscriber served by the beacon's re-publication) included."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from bus_testing import open_listening_bus, sample_state

from gcs.bus import (
    BusClosedError,
    BusConfig,
    BusError,
    MemoryBus,
    MemoryNetwork,
    NotSubscribedError,
    SwarmBus,
    Topic,
    VehicleTrajectory,
    WireError,
    wire,
)
from gcs.bus.zenoh_bus import ZenohBus
from gcs.model.mission_clock import MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.workers.mission_clock import MissionClockBeacon

WAIT_S = 3.0


@dataclass
class Pair:
    pub: SwarmBus  # the planner / link side
    sub: SwarmBus  # the side that reads

    def settle(self, key: str) -> None:
        assert self.pub.wait_subscribed(key, WAIT_S), f"no subscriber for {key}"

    def eventually(self, predicate) -> bool:
        return self.sub.wait_for(predicate, WAIT_S)


@pytest.fixture(params=["memory", "zenoh"])
def pair(request) -> Iterator[Pair]:
    if request.param == "memory":
        net = MemoryNetwork()
        buses = [MemoryBus(net, fleet="t"), MemoryBus(net, fleet="t")]
    else:
        sub, where = open_listening_bus(  # a fresh port per test: no lingering connection
            lambda listen: BusConfig(fleet="t", listen=(listen,), open_delay_s=0.05))
        pub = ZenohBus(BusConfig(fleet="t", connect=(where,), open_delay_s=0.05))
        buses = [pub, sub]
        assert pub.wait_connected(WAIT_S)
    yield Pair(*buses)
    for bus in buses:
        bus.close()


def same_state(a: VehicleState, b: VehicleState) -> bool:
    return (a.vehicle_id, a.t_s, a.yaw_rad, a.armed, a.mode, a.landed) == (
        b.vehicle_id, b.t_s, b.yaw_rad, b.armed, b.mode, b.landed) and np.array_equal(
        a.pos_ned_m, b.pos_ned_m) and np.array_equal(a.vel_ned_m_s, b.vel_ned_m_s)


def test_states_reach_callbacks_and_the_latest_cache_per_vehicle(pair: Pair) -> None:
    got: list[VehicleState] = []
    pair.sub.subscribe_states(got.append)
    pair.settle(pair.pub.keys.vehicle_state(2))
    for k in range(3):
        for v in (1, 2):
            pair.pub.publish_state(sample_state(v, k))
    assert pair.eventually(lambda: len(got) == 6)
    latest = pair.sub.latest_states()
    assert sorted(latest) == [1, 2]
    assert same_state(latest[1], sample_state(1, 2))
    assert same_state(latest[2], sample_state(2, 2))
    assert [s.t_s for s in got if s.vehicle_id == 1] == [0.0, 0.01, 0.02]  # in order
    assert pair.sub.stats().received == 6
    assert pair.sub.stats().rejected == 0
    assert pair.pub.stats().published == 6


def test_receivers_get_copies_not_the_publishers_arrays(pair: Pair) -> None:
    got: list[VehicleState] = []
    pair.sub.subscribe_states(got.append)
    pair.settle(pair.pub.keys.vehicle_state(1))
    state = sample_state(1, 0)
    pair.pub.publish_state(state)
    state.pos_ned_m[0] = 99.0  # the publisher reuses its buffer after publishing
    assert pair.eventually(lambda: len(got) == 1)
    assert got[0].pos_ned_m[0] == 1.0
    assert got[0].pos_ned_m is not state.pos_ned_m


def test_an_older_sample_is_delivered_but_does_not_replace_the_cached_one(pair: Pair) -> None:
    got: list[VehicleState] = []
    pair.sub.subscribe_states(got.append)
    pair.settle(pair.pub.keys.vehicle_state(5))
    pair.pub.publish_state(sample_state(5, 10))
    pair.pub.publish_state(sample_state(5, 4))  # late
    assert pair.eventually(lambda: len(got) == 2)
    assert pair.sub.latest_states()[5].t_s == 0.10
    assert pair.sub.stats().stale == 1
    fresh = pair.sub.latest_states(now_s=0.5, max_age_s=0.3)
    assert fresh == {}  # t_s 0.10 is older than 0.5 − 0.3
    assert 5 in pair.sub.latest_states(now_s=0.3, max_age_s=0.3)


def test_a_per_vehicle_subscription_sees_only_that_vehicle(pair: Pair) -> None:
    got: list[int] = []
    pair.sub.subscribe_states(lambda s: got.append(s.vehicle_id), vehicle_id=3)
    pair.settle(pair.pub.keys.vehicle_state(3))
    for v in (1, 3, 4, 3):
        pair.pub.publish_state(sample_state(v, 0))
    assert pair.eventually(lambda: len(got) == 2)
    assert not pair.sub.wait_for(lambda: len(got) > 2, 0.2)
    assert got == [3, 3]
    assert sorted(pair.sub.latest_states()) == [3]


def test_trajectories_and_obstacles_round_trip_with_newest_start_winning(pair: Pair) -> None:
    got: list[VehicleTrajectory] = []
    pair.sub.subscribe_trajectories(got.append)
    pair.sub.subscribe_obstacles()
    pair.settle(pair.pub.keys.trajectory(7))
    pair.settle(pair.pub.keys.obstacle_state("ball"))
    t = np.linspace(2.0, 4.0, 21)
    pos = np.stack([t, np.sin(t), -2.0 - 0 * t], axis=1)
    vel = np.stack([np.ones_like(t), np.cos(t), 0 * t], axis=1)
    acc = np.stack([0 * t, -np.sin(t), 0 * t], axis=1)
    newer = Trajectory(t, pos, vel, acc, yaw_rad=0.1 * t)
    pair.pub.publish_trajectory(7, newer)
    pair.pub.publish_trajectory(7, Trajectory.hold(1.0, np.zeros(3)))  # starts earlier
    ball = ObstacleState("ball", 3.0, np.array([1.0, 2, -3]), np.array([0.5, 0, 0]), 0.4)
    pole = ObstacleState("pole", 3.0, np.array([5.0, 5, 0]), np.zeros(3), 0.3, height_m=4.0)
    pair.pub.publish_obstacle(ball)
    pair.pub.publish_obstacle(pole)
    assert pair.eventually(lambda: len(got) == 2 and len(pair.sub.latest_obstacles()) == 2)
    held = pair.sub.latest_trajectories()[7]
    assert np.array_equal(held.t_s, t)
    assert np.array_equal(held.pos_ned_m, pos)
    assert np.array_equal(held.sample(3.3).pos_ned_m, newer.sample(3.3).pos_ned_m)
    obstacles = pair.sub.latest_obstacles()
    assert obstacles["pole"].height_m == 4.0
    assert obstacles["ball"].height_m is None
    assert np.array_equal(obstacles["ball"].vel_ned_m_s, [0.5, 0, 0])


def test_bad_bytes_and_mismatched_keys_are_rejected_and_delivery_goes_on(pair: Pair) -> None:
    got: list[VehicleState] = []
    pair.sub.subscribe_states(got.append)
    key = pair.pub.keys.vehicle_state(1)
    pair.settle(key)
    pair.pub._put(key, b"not a state", Topic.VEHICLE_STATE)
    pair.pub._put(key, wire.encode_state(sample_state(2, 0)), Topic.VEHICLE_STATE)  # for 2
    pair.pub._put(key, wire.encode_trajectory(1, Trajectory.hold(0.0, np.zeros(3))),
                  Topic.VEHICLE_STATE)  # wrong kind
    pair.pub.publish_state(sample_state(1, 1))
    assert pair.eventually(lambda: len(got) == 1 and pair.sub.stats().rejected == 3)
    assert got[0].vehicle_id == 1
    assert sorted(pair.sub.latest_states()) == [1]
    assert "expected a vehicle_state message" in pair.sub.stats().last_error


def test_a_raising_callback_is_counted_and_does_not_stop_delivery(pair: Pair) -> None:
    seen: list[float] = []

    def flaky(state: VehicleState) -> None:
        seen.append(state.t_s)
        if len(seen) == 1:
            raise RuntimeError("planner bug")

    pair.sub.subscribe_states(flaky)
    pair.settle(pair.pub.keys.vehicle_state(1))
    pair.pub.publish_state(sample_state(1, 1))
    pair.pub.publish_state(sample_state(1, 2))
    assert pair.eventually(lambda: len(seen) == 2)
    assert pair.sub.stats().callback_errors == 1
    assert "planner bug" in pair.sub.stats().last_error
    assert pair.sub.latest_states()[1].t_s == 0.02


def test_nan_is_refused_at_publish_and_nothing_is_sent(pair: Pair) -> None:
    pair.sub.subscribe_states()
    pair.settle(pair.pub.keys.vehicle_state(1))
    bad = VehicleState(1, 0.0, np.array([0.0, np.nan, 0.0]), np.zeros(3))
    with pytest.raises(WireError, match="pos_ned_m"):
        pair.pub.publish_state(bad)
    assert not pair.sub.wait_for(lambda: pair.sub.stats().received > 0, 0.2)
    assert pair.pub.stats().published == 0


def test_worker_liveliness_history_undeclare_and_close(pair: Pair) -> None:
    changes: list[tuple[str, bool]] = []
    early = pair.pub.declare_worker("w-early")
    pair.sub.subscribe_workers(lambda name, alive: changes.append((name, alive)))
    assert pair.eventually(lambda: pair.sub.alive_workers() == {"w-early"})  # history
    late = pair.pub.declare_worker("w-late")
    assert pair.eventually(lambda: pair.sub.alive_workers() == {"w-early", "w-late"})
    with pytest.raises(BusError, match="already declared"):
        pair.pub.declare_worker("w-late")
    late.close()
    late.close()  # idempotent
    assert pair.eventually(lambda: pair.sub.alive_workers() == {"w-early"})
    assert not early.closed
    pair.pub.close()  # closing the bus withdraws its tokens
    assert pair.eventually(lambda: pair.sub.alive_workers() == frozenset())
    assert early.closed
    assert changes == [("w-early", True), ("w-late", True), ("w-late", False),
                       ("w-early", False)]


def test_closed_subscriptions_stop_and_a_closed_bus_refuses_work(pair: Pair) -> None:
    got: list[VehicleState] = []
    sub = pair.sub.subscribe_states(got.append)
    pair.settle(pair.pub.keys.vehicle_state(1))
    pair.pub.publish_state(sample_state(1, 0))
    assert pair.eventually(lambda: len(got) == 1)
    sub.close()
    pair.pub.publish_state(sample_state(1, 1))
    assert not pair.sub.wait_for(lambda: len(got) > 1, 0.2)
    assert pair.sub.latest_states()[1].t_s == 0.0  # the cache keeps its last value
    pair.pub.close()
    pair.pub.close()
    with pytest.raises(BusClosedError):
        pair.pub.publish_state(sample_state(1, 2))
    with pytest.raises(BusClosedError):
        pair.pub.subscribe_states()


def test_latest_values_before_subscribing_are_an_error(pair: Pair) -> None:
    with pytest.raises(NotSubscribedError, match="subscribe_states"):
        pair.sub.latest_states()
    with pytest.raises(NotSubscribedError, match="subscribe_trajectories"):
        pair.sub.latest_trajectories()
    with pytest.raises(NotSubscribedError, match="subscribe_workers"):
        pair.sub.alive_workers()
    pair.sub.subscribe_states()
    assert pair.sub.latest_states() == {}
    with pytest.raises(ValueError, match="both now_s and max_age_s"):
        pair.sub.latest_states(now_s=1.0)


def test_concurrent_publishers_and_readers_leave_the_newest_state_per_vehicle(
        pair: Pair) -> None:
    pair.sub.subscribe_states()
    for v in range(4):
        pair.settle(pair.pub.keys.vehicle_state(v))
    errors: list[BaseException] = []
    snapshots: list[int] = []

    def publish(v: int) -> None:
        try:
            for k in range(150):
                pair.pub.publish_state(sample_state(v, k))
        except BaseException as exc:  # reported below
            errors.append(exc)

    def read() -> None:
        for _ in range(200):
            snap = pair.sub.latest_states()
            snapshots.append(len(snap))
            assert all(s.vehicle_id == v for v, s in snap.items())

    threads = [threading.Thread(target=publish, args=(v,)) for v in range(4)]
    threads.append(threading.Thread(target=read))
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=20)
    assert not errors
    assert pair.eventually(lambda: pair.sub.stats().received == 600)
    latest = pair.sub.latest_states()
    assert {v: s.t_s for v, s in latest.items()} == {v: 1.49 for v in range(4)}
    assert pair.sub.stats().stale == 0  # one publisher per key: order is kept


def test_references_and_trajectories_are_separate_topics(pair: Pair) -> None:
    planned: list[VehicleTrajectory] = []
    pair.sub.subscribe_trajectories(planned.append)
    pair.sub.subscribe_references()
    pair.settle(pair.pub.keys.reference(2))
    pair.settle(pair.pub.keys.trajectory(2))
    reference = Trajectory.hold(0.0, np.array([1.0, 1.0, -5.0]), duration_s=60.0)
    local = Trajectory.hold(10.0, np.array([1.5, 1.0, -5.0]), duration_s=2.0)
    pair.pub.publish_reference(2, reference)
    pair.pub.publish_trajectory(2, local)
    assert pair.eventually(lambda: 2 in pair.sub.latest_references() and len(planned) == 1)
    assert pair.sub.latest_references()[2].t_end_s == 60.0
    assert pair.sub.latest_trajectories()[2].t_start_s == 10.0
    assert [m.trajectory.t_start_s for m in planned] == [10.0]  # no reference among them


def test_a_bus_receives_its_own_publications_and_so_do_others(pair: Pair) -> None:
    mine: list[VehicleState] = []
    theirs: list[VehicleState] = []
    pair.pub.subscribe_states(mine.append)
    # sub has no subscription of its own yet: matching means it knows pub's
    assert pair.sub.wait_subscribed(pair.sub.keys.vehicle_state(8), WAIT_S)
    pair.sub.subscribe_states(theirs.append)
    for _ in range(100):  # pub's own subscription hides whether it knows sub's: probe
        pair.pub.publish_state(sample_state(8, 1))
        if pair.sub.wait_for(lambda: bool(theirs), 0.05):
            break
    pair.sub.publish_state(sample_state(8, 2))  # a second publisher of the same key
    assert pair.pub.wait_for(lambda: bool(mine) and mine[-1].t_s == 0.02, WAIT_S)
    assert pair.eventually(lambda: bool(theirs) and theirs[-1].t_s == 0.02)
    assert {s.t_s for s in mine} == {s.t_s for s in theirs} == {0.01, 0.02}
    assert pair.pub.latest_states()[8].t_s == pair.sub.latest_states()[8].t_s == 0.02


def test_state_batches_arrive_as_single_states_in_caches_and_callbacks(pair: Pair) -> None:
    everyone: list[VehicleState] = []
    only_two: list[VehicleState] = []
    pair.sub.subscribe_states(everyone.append)
    pair.sub.subscribe_states(only_two.append, vehicle_id=2)
    pair.settle(pair.pub.keys.state_batch("link0"))
    pair.pub.publish_states([sample_state(v, 5) for v in (1, 2, 3)], source="link0")
    pair.pub.publish_state(sample_state(2, 4))  # older than the batch's: stale
    pair.pub.publish_states([sample_state(3, 6)], source="link0")
    assert pair.eventually(lambda: len(everyone) == 5 and len(only_two) == 2)
    assert [s.vehicle_id for s in everyone[:3]] == [1, 2, 3]
    assert same_state(everyone[1], sample_state(2, 5))
    assert [s.t_s for s in only_two] == [0.05, 0.04]
    latest = pair.sub.latest_states()
    assert {v: s.t_s for v, s in latest.items()} == {1: 0.05, 2: 0.05, 3: 0.06}
    stats = pair.sub.stats()
    assert stats.received == 5 + 2  # both subscriptions count what they accept
    assert stats.stale == 2  # vehicle 2's late single state, seen by both
    assert pair.pub.stats().published == 3  # samples


def test_the_mission_clock_is_ordered_by_epoch_and_bad_clocks_are_rejected(pair: Pair) -> None:
    got: list[MissionClock] = []
    with pytest.raises(NotSubscribedError, match="subscribe_mission_clock"):
        pair.sub.latest_mission_clock()
    pair.sub.subscribe_mission_clock(got.append)
    assert pair.sub.latest_mission_clock() is None
    key = pair.pub.keys.mission_clock()
    pair.settle(key)
    pair.pub.publish_mission_clock(MissionClock(100.0, epoch=2))
    assert pair.eventually(lambda: len(got) == 1)
    assert pair.sub.latest_mission_clock() == MissionClock(100.0, epoch=2)
    # An older and an equal epoch reach the callback but do not replace the clock held.
    pair.pub.publish_mission_clock(MissionClock(50.0, epoch=1))
    pair.pub.publish_mission_clock(MissionClock(70.0, epoch=2))
    bad = bytearray(wire.encode_mission_clock(MissionClock(1.0, epoch=9)))
    bad[2] = wire.VERSION + 1
    pair.pub._put(key, bytes(bad), Topic.MISSION_CLOCK)  # another wire version
    pair.pub._put(key, wire.encode_state(sample_state(1, 0)), Topic.MISSION_CLOCK)  # a state
    pair.pub.publish_mission_clock(MissionClock(130.0, epoch=3))
    assert pair.eventually(lambda: len(got) == 4 and pair.sub.stats().rejected == 2)
    assert [c.epoch for c in got] == [2, 1, 2, 3]
    assert pair.sub.latest_mission_clock() == MissionClock(130.0, epoch=3)
    assert "expected a mission_clock message, got vehicle_state" in pair.sub.stats().last_error


def test_a_late_subscriber_gets_the_clock_from_the_beacons_re_publication(pair: Pair) -> None:
    clock = MissionClock(42.25, epoch=1)

    async def late() -> MissionClock | None:
        beacon = MissionClockBeacon(pair.pub, period_s=0.1, max_wall_s=10.0)
        beacon.start(clock)  # nobody subscribed yet: this publication is lost
        try:
            await asyncio.sleep(0.05)
            pair.sub.subscribe_mission_clock()
            assert pair.sub.latest_mission_clock() is None
            assert await asyncio.to_thread(
                pair.eventually, lambda: pair.sub.latest_mission_clock() is not None)
            return pair.sub.latest_mission_clock()
        finally:
            await beacon.stop()
            assert beacon.published >= 2

    assert asyncio.run(late()) == clock

