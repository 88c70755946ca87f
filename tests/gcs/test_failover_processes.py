"""Failover over real ``gcs worker`` processes on a real Zenoh router (loopback): two workers
follow the assignment on the bus and plan hello4's four vehicles (two each) from a plan file;
the ground station's :class:`WorkerSupervisor` watches them.

* SIGKILL one → its vehicles' trajectories come from the other within 1 s of shared time,
  the fleet never falls back to the plan, the failover is recorded (reason, vehicles, who
  took them, latencies), and a restarted worker rejoins from the bus and is given vehicles.
* SIGSTOP one for 3 s, then SIGCONT → taken over within 1 s; every trajectory the bridge
  accepted came from the vehicle's assigned worker at that instant, so no vehicle flew two
  workers' plans; one signed by the stale owner is dropped.

The bridge is the real one, on the real bus; only the link side it installs references into
is a stand-in (no MAVLink here): the test plays the setpoint stream by asking the bridge's
fleet guidance at 20 Hz. Every process is stopped by its PID.

Budget: ~40 s (two runs of two workers, one restart).
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from gcs.bus import BusConfig, BusMode, VehicleTrajectory
from gcs.bus.zenoh_bus import ZenohBus
from gcs.clock import SharedClock
from gcs.config import Scenario, load_scenario
from gcs.model.mission_clock import MissionClock
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.workers.bridge import Bridge, Source
from gcs.workers.failover import WorkerSupervisor
from gcs.workers.mission_clock import MissionClockBeacon
from gcs.workers.plan_file import save_references, shifted
from gcs.workers.planned_mission import free_tcp_port
from gcs.workers.processes import WorkerPool
from tests.gcs.test_fly_cli import pid_gone

pytestmark = pytest.mark.integration

SCENARIO = Path(__file__).parents[2] / "scenarios" / "hello4.toml"
PLAN_S = 60.0
FAILOVER_S = 1.0  # the requirement: shared seconds from the fault to the new owner's plans


def _reference(sysid: int) -> Trajectory:
    """Plan time 0..60 s: east along a line 2 m up, one per vehicle, 2 m apart."""
    t = np.linspace(0.0, PLAN_S, 121)
    pos = np.column_stack([np.full(121, 2.0 * sysid), 0.25 * t, np.full(121, -2.0)])
    vel = np.tile([0.0, 0.25, 0.0], (121, 1))
    return Trajectory(t, pos, vel, np.zeros((121, 3)))


class _LinkSide:
    """Where the bridge installs each vehicle's reference (the link's part, not under test)."""

    def __init__(self) -> None:
        self.references: dict[int, object] = {}

    def vehicle(self, sysid: int):
        side = self

        class _Vehicle:
            def set_reference(self, reference: object) -> None:
                side.references[sysid] = reference

        return _Vehicle()


class RecordingBridge(Bridge):
    """The bridge, recording every trajectory it accepted: (shared s, vehicle, worker)."""

    def __init__(self, *args, **kwargs) -> None:
        self.accepted: list[tuple[float, int, str | None]] = []
        super().__init__(*args, **kwargs)

    def _on_trajectory(self, message: VehicleTrajectory) -> None:
        before = self.received
        super()._on_trajectory(message)
        if self.received > before:
            self.accepted.append((CLOCK.now_s(), message.vehicle_id, message.worker))


CLOCK = SharedClock()


@dataclass
class Flight:
    sc: Scenario
    sysids: list[int]
    bus: ZenohBus
    pool: WorkerPool
    bridge: RecordingBridge
    supervisor: WorkerSupervisor
    offset_s: float
    published: list[tuple[float, int, str | None]] = field(default_factory=list)


@pytest.fixture
def ground(tmp_path) -> Iterator[tuple[Scenario, Path, ZenohBus, str]]:
    sc = load_scenario(SCENARIO)
    plan = tmp_path / "plan.npz"
    save_references(plan, {s: _reference(s) for s in sc.fleet.sysids})
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    bus = ZenohBus(BusConfig(fleet=sc.name, mode=BusMode.ROUTER, listen=(endpoint,)))
    try:
        yield sc, plan, bus, endpoint
    finally:
        bus.close()


def fly(ground, body: Callable[[Flight], Awaitable[None]]) -> Flight:
    """Two assigned workers ([1, 2], [3, 4]) planning under a supervisor while the test
    publishes every vehicle's state on its reference at 20 Hz and asks the bridge's fleet
    guidance at every send; ``body`` injects the faults."""
    sc, plan, bus, endpoint = ground
    sysids = list(sc.fleet.sysids)
    pool = WorkerPool(sc.path, plan, [sysids[:2], sysids[2:]], endpoint, rate_hz=10.0,
                      assigned=True)
    offset = CLOCK.now_s() + 8.0  # plan time 0 once the workers are up
    bridge = RecordingBridge(_LinkSide(), bus, sysids)
    flight = Flight(sc, sysids, bus, pool, bridge, WorkerSupervisor(pool, bus, CLOCK, bridge),
                    offset)
    bus.subscribe_trajectories(lambda m: flight.published.append(
        (CLOCK.now_s(), m.vehicle_id, m.worker)))
    refs = {s: shifted(_reference(s), offset) for s in sysids}

    async def states() -> None:
        while True:
            now = CLOCK.now_s()
            bus.publish_states([VehicleState(s, now, refs[s].sample(now).pos_ned_m,
                                             refs[s].sample(now).vel_ned_m_s) for s in sysids])
            bridge.fleet.update(now)  # the stream's send: local or plan, fleet-wide
            await asyncio.sleep(0.05)

    async def main() -> None:
        beacon = MissionClockBeacon(bus, period_s=0.2)
        beacon.start(MissionClock(offset, epoch=1))
        task = asyncio.create_task(states())
        try:
            await asyncio.to_thread(pool.start)
            bridge.guide(refs)
            await asyncio.to_thread(pool.begin)
            flight.supervisor.start()
            await _until(lambda: bridge.fleet.mode == Source.LOCAL, 10.0)
            await body(flight)
        finally:
            await flight.supervisor.stop()
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await beacon.stop()

    try:
        asyncio.run(main())
    finally:
        pids = flight.pool.pids
        flight.pool.stop()
        assert all(pid_gone(p) for p in pids)
    return flight


async def _until(predicate: Callable[[], bool], timeout_wall_s: float) -> None:
    deadline = time.monotonic() + timeout_wall_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached in time"
        await asyncio.sleep(0.02)


def first_from(records, vehicles, worker, after_s) -> dict[int, float]:
    """Per vehicle, the time of the first record from ``worker`` after ``after_s``."""
    out: dict[int, float] = {}
    for t, v, w in records:
        if v in vehicles and w == worker and t > after_s and v not in out:
            out[v] = t
    return out


def owner_at(history, vehicle: int, t_s: float) -> str | None:
    owner = None
    for t, assignment in history:
        if t <= t_s:
            owner = assignment.owners.get(vehicle)
    return owner


def test_a_killed_worker_is_taken_over_within_a_second_and_a_restart_rejoins(ground):
    marks: dict[str, float] = {}

    async def body(f: Flight) -> None:
        await asyncio.sleep(1.5)
        victim = f.pool.worker("w0")
        marks["kill"] = CLOCK.now_s()
        os.kill(victim.pid, signal.SIGKILL)
        await _until(lambda: len(f.supervisor.restarts) == 1
                     and f.supervisor.restarts[0]["as"] is not None, 20.0)
        # The replacement rejoins from the bus and is given vehicles (balanced: two each).
        await _until(lambda: len(f.supervisor.assignment.vehicles_of("w0-r1")) == 2, 10.0)
        marks["rebalanced"] = CLOCK.now_s()
        await asyncio.sleep(1.0)

    f = fly(ground, body)
    w0_vehicles = f.sysids[:2]
    took = first_from(f.bridge.accepted, w0_vehicles, "w1", marks["kill"])
    assert set(took) == set(w0_vehicles)
    assert max(took.values()) - marks["kill"] <= FAILOVER_S
    [record] = f.pool.failovers
    assert record["worker"] == "w0"
    assert record["reason"] in ("exited", "liveliness")
    assert record["vehicles"] == w0_vehicles
    assert record["taken_over_by"] == {"w1": w0_vehicles}
    # Seen by the exit or the liveliness drop, not by the stall criterion (STALL_PERIODS x the
    # 0.1 s tick period = 0.3 s, gcs/workers/failover.py): measured 21-35 ms in 3 runs.
    # Seen by the exit or the liveliness drop, not by the stall criterion (STALL_PERIODS x the
    # 0.1 s tick period = 0.3 s, gcs/workers/failover.py): measured 21-35 ms in 3 runs.
    assert record["t_detected_s"] - marks["kill"] < 0.3
    assert record["resumed_after_s"] is not None
    assert record["t_detected_s"] + record["resumed_after_s"] - marks["kill"] <= FAILOVER_S
    # The fleet stayed on local trajectories through the failover (taken over before the
    # dead worker's last trajectories went stale).
    assert f.bridge.fleet.stats.fallbacks == 0
    # The restarted worker plans the vehicles it was given, and the bridge takes them.
    given = f.supervisor.assignment.vehicles_of("w0-r1")
    assert set(first_from(f.bridge.accepted, given, "w0-r1", marks["rebalanced"])) == set(given)
    # Every accepted trajectory came from the vehicle's owner at that instant.
    assert all(w == owner_at(f.supervisor.history, v, t) for t, v, w in f.bridge.accepted)


def test_a_stopped_worker_is_taken_over_and_after_it_continues_no_vehicle_has_two_planners(
        ground):
    marks: dict[str, float] = {}

    async def body(f: Flight) -> None:
        await asyncio.sleep(1.5)
        victim = f.pool.worker("w1")
        marks["stop"] = CLOCK.now_s()
        os.kill(victim.pid, signal.SIGSTOP)
        try:
            await asyncio.sleep(3.0)
        finally:
            marks["cont"] = CLOCK.now_s()
            os.kill(victim.pid, signal.SIGCONT)
        await asyncio.sleep(2.5)
        marks["published"] = list(f.published)
        # The stale owner's signature on a vehicle it does not own: the bridge drops it.
        v = f.sysids[0]
        dropped = f.bridge.dropped_not_owner
        now = CLOCK.now_s()
        f.bus.publish_trajectory(v, Trajectory.hold(now, np.zeros(3), 2.0), "w1")
        await _until(lambda: f.bridge.dropped_not_owner > dropped, 2.0)
        assert f.bridge.guided[v].local.pos_ned_m[0, 0] != 0.0  # not the planted one

    f = fly(ground, body)
    w1_vehicles = f.sysids[2:]
    took = first_from(f.bridge.accepted, w1_vehicles, "w0", marks["stop"])
    assert set(took) == set(w1_vehicles)
    assert max(took.values()) - marks["stop"] <= FAILOVER_S
    record = f.pool.failovers[0]
    assert (record["worker"], record["reason"]) == ("w1", "stalled")
    assert record["taken_over_by"] == {"w0": w1_vehicles}
    assert f.supervisor.restarts == []  # a stalled process is not replaced
    assert f.bridge.fleet.stats.fallbacks == 0
    # No vehicle flew two planners: every trajectory the bridge accepted was from the
    # vehicle's assigned worker at that instant, also after w1 continued.
    assert all(w == owner_at(f.supervisor.history, v, t) for t, v, w in f.bridge.accepted)
    # After SIGCONT w1 saw the newer assignment: beyond the tick that was under way when it
    # stopped, it published only for vehicles it owned then.
    late = [(t, v) for t, v, w in marks["published"] if w == "w1" and t > marks["cont"] + 0.2]
    assert all(owner_at(f.supervisor.history, v, t) == "w1" for t, v in late)
    # ... and, ticking steadily again, it was given vehicles back (balanced: two each).
    assert len(f.supervisor.assignment.vehicles_of("w1")) == 2
    assert f.supervisor.rebalances
    assert f.supervisor.rebalances[-1]["t_s"] > marks["cont"]


def test_worker_pool_start_begin_alive_stop(ground):
    """WorkerPool (issue 17): start() returns once each worker has loaded, begin() once each
    plans on the bus clock, alive() follows each process, stop() collects the survivors'
    statistics and leaves no process behind."""
    sc, plan, bus, endpoint = ground
    sysids = list(sc.fleet.sysids)
    pool = WorkerPool(sc.path, plan, [sysids[:2], sysids[2:]], endpoint, rate_hz=10.0,
                      assigned=True)
    assert pool.names == ["w0", "w1"]
    assert pool.initial_owners() == {1: "w0", 2: "w0", 3: "w1", 4: "w1"}
    cmd = pool.command(pool.sysids, "w0")
    assert cmd[cmd.index("--vehicles") + 1] == "1,2,3,4"  # every worker loads the whole plan
    assert cmd[cmd.index("--name") + 1] == "w0"
    assert "--assigned" in cmd
    bus.subscribe_workers()
    bus.subscribe_worker_ticks()
    try:
        pool.start()
        assert pool.alive() == [True, True]
        assert bus.alive_workers() == frozenset()  # loaded, not planning: no token yet

        async def begin() -> None:
            beacon = MissionClockBeacon(bus, period_s=0.2)
            beacon.start(MissionClock(CLOCK.now_s(), epoch=1))
            try:
                await asyncio.to_thread(pool.begin)
            finally:
                await beacon.stop()

        asyncio.run(begin())
        assert bus.wait_for(lambda: bus.alive_workers() == {"w0", "w1"}, 5.0)
        # Both report their ticks, following the assignment (none published: no vehicles).
        assert bus.wait_for(lambda: set(bus.latest_worker_ticks()) == {"w0", "w1"}, 5.0)
        assert all(t.epoch == 0 and t.vehicles == () for t in bus.latest_worker_ticks().values())
        reported = bus.latest_worker_ticks()["w1"].ticks
        os.kill(pool.worker("w0").pid, signal.SIGKILL)
        pool.worker("w0").proc.wait(5.0)
        assert pool.alive() == [False, True]
        pids = pool.pids
        stats = pool.stop()
        assert stats[0] == {}  # killed: no statistics line
        assert stats[1]["event"] == "stopped"
        assert stats[1]["name"] == "w1"
        assert stats[1]["ticks"] >= reported >= 1
        assert all(pid_gone(p) for p in pids)
        assert pool.alive() == [False, False]
    finally:
        pool.stop()


def test_a_fixed_pool_cannot_restart_a_worker(tmp_path):
    pool = WorkerPool(tmp_path / "s.toml", tmp_path / "p.npz", [[1, 2]], "tcp/127.0.0.1:9",
                      rate_hz=10.0)
    assert pool.names == ["local-1-2"]
    with pytest.raises(ValueError, match="restart needs assigned=True"):
        pool.restart("local-1-2")
