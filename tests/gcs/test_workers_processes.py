"""Real ``gcs worker`` processes on a real Zenoh router (loopback): they load the plan file,
take the mission clock from the bus (``swarm/<fleet>/mission/clock``, re-published by the
beacon), declare liveliness, plan from the states published on the bus and publish
trajectories that track the reference; they stop by PID, and on their own when their stdin
closes (the ground station gone). A worker started without ``--offset`` after the clock was
first published (as on another machine) gets it from the re-publication, and a clock of a
higher epoch moves its references; with no clock it gives up after ``--clock-timeout``,
naming the key.

Budget: ~25 s (three worker start-ups, a few seconds of planning).
"""

from __future__ import annotations

import asyncio
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from gcs.bus import BusConfig, BusMode
from gcs.bus.zenoh_bus import ZenohBus
from gcs.config import Scenario, load_scenario
from gcs.model.mission_clock import MissionClock
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.workers.mission_clock import MissionClockBeacon
from gcs.workers.plan_file import save_references
from gcs.workers.planned_mission import free_tcp_port
from gcs.workers.processes import WorkerPool, WorkerStartError
from tests.gcs.test_fly_cli import pid_gone

pytestmark = pytest.mark.integration

BESIDE = np.array([0.3, 0.0, 0.0])
SCENARIO = os.path.join(os.path.dirname(__file__), "..", "..", "scenarios", "hello4.toml")
T = TypeVar("T")


def with_clock(bus: ZenohBus, clocks: list[MissionClock], body: Callable[[], T],
               period_s: float = 0.2) -> T:
    """Run ``body`` (on a thread) while a beacon publishes ``clocks[0]`` every ``period_s``;
    ``body`` may append a newer clock to ``clocks`` to have it published instead."""

    async def main() -> T:
        beacon = MissionClockBeacon(bus, period_s=period_s, max_wall_s=60.0)
        beacon.start(clocks[0])
        task = asyncio.create_task(asyncio.to_thread(body))
        try:
            while not task.done():  # hand over a clock the body appended
                if clocks[-1] is not beacon.clock:
                    beacon.start(clocks[-1])
                await asyncio.wait({task}, timeout=0.05)
            return task.result()
        finally:
            await beacon.stop()

    return asyncio.run(main())


def publish_beside(bus: ZenohBus, sysids: list[int], t_state: float, tau_s: float) -> None:
    """States 0.3 m beside each reference at plan time ``tau_s``, stamped ``t_state``."""
    for s in sysids:
        ref = _reference(s).sample(tau_s)
        bus.publish_state(VehicleState(s, t_state, ref.pos_ned_m + BESIDE, ref.vel_ned_m_s))


def assert_tracks(traj: Trajectory, sysid: int, t_state: float, tau_s: float) -> None:
    """Planned from the state beside the reference at plan time ``tau_s``, back on it within
    the horizon."""
    assert traj.t_start_s == pytest.approx(t_state)
    start = _reference(sysid).sample(tau_s).pos_ned_m + BESIDE
    np.testing.assert_allclose(traj.pos_ned_m[0], start, atol=1e-9)
    tau_end = tau_s + traj.t_end_s - t_state
    end = traj.pos_ned_m[-1] - _reference(sysid).sample(tau_end).pos_ned_m
    # Back on it: at least half of the 0.3 m BESIDE offset closed by the horizon's end
    # (measured ≤ 0.041 m left, 28 plans in 3 runs, 2026-12-18).
    assert np.linalg.norm(end) < 0.15


def _reference(sysid: int) -> Trajectory:
    """Plan time 0..20 s: east along a line 2 m up, one per vehicle, 2 m apart."""
    t = np.linspace(0.0, 20.0, 41)
    pos = np.column_stack([np.full(41, 2.0 * sysid), 0.25 * t, np.full(41, -2.0)])
    vel = np.tile([0.0, 0.25, 0.0], (41, 1))
    return Trajectory(t, pos, vel, np.zeros((41, 3)))


@dataclass
class Ground:
    """The ground station's side: hello4, a plan file of :func:`_reference` for every
    vehicle, and a Zenoh router on a free loopback port."""

    sc: Scenario
    sysids: list[int]
    plan: Path
    endpoint: str
    bus: ZenohBus


@pytest.fixture
def ground(tmp_path) -> Iterator[Ground]:
    sc = load_scenario(SCENARIO)
    sysids = list(sc.fleet.sysids)
    plan = tmp_path / "plan.npz"
    save_references(plan, {s: _reference(s) for s in sysids})
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    bus = ZenohBus(BusConfig(fleet=sc.name, mode=BusMode.ROUTER, listen=(endpoint,)))
    try:
        yield Ground(sc, sysids, plan, endpoint, bus)
    finally:
        bus.close()


def test_worker_processes_plan_over_zenoh_and_stop_by_pid_or_on_eof(ground):
    sc, sysids, plan, endpoint, bus = (ground.sc, ground.sysids, ground.plan, ground.endpoint,
                                       ground.bus)
    pool = WorkerPool(sc.path, plan, [sysids[:2], sysids[2:]], endpoint, rate_hz=10.0)
    try:
        bus.subscribe_trajectories()
        bus.subscribe_workers()
        pool.start()
        offset = 100.0  # shared time = plan time + 100 s
        with_clock(bus, [MissionClock(offset, epoch=1)], pool.begin)
        assert bus.wait_for(lambda: len(bus.alive_workers()) == 2, 5.0)
        assert bus.alive_workers() == {f"local-{g[0]}-{g[-1]}" for g in pool.groups}
        # States 0.3 m beside each reference at shared time 105 s (plan time 5 s).
        t_state = offset + 5.0
        publish_beside(bus, sysids, t_state, 5.0)
        assert bus.wait_for(lambda: set(bus.latest_trajectories()) == set(sysids), 10.0)
        for s, traj in bus.latest_trajectories().items():
            assert_tracks(traj, s, t_state, 5.0)
        pids = pool.pids
        # One worker's stdin closes (as when gcs fly dies): it stops by itself.
        first = pool.workers[0].proc
        first.stdin.close()
        first.wait(5.0)
        assert first.returncode == 0
        assert bus.wait_for(lambda: len(bus.alive_workers()) == 1, 5.0)
        stats = pool.stop()
        assert stats[1]["event"] == "stopped"
        assert stats[1]["plans"] >= 2
        assert all(pid_gone(p) for p in pids)
    finally:
        pool.stop()


def test_a_worker_that_cannot_start_is_reported_with_its_error(tmp_path):
    sc = load_scenario(SCENARIO)
    plan = tmp_path / "plan.npz"
    save_references(plan, {1: _reference(1)})  # vehicle 2's reference is missing
    pool = WorkerPool(sc.path, plan, [[1, 2]], "tcp/127.0.0.1:9", rate_hz=10.0)
    with pytest.raises(WorkerStartError, match="no reference for vehicle 2"):
        pool.start()
    assert all(w.proc.poll() is not None for w in pool.workers)


def test_a_worker_without_offset_takes_a_late_clock_from_the_bus_and_follows_a_new_epoch(
        ground):
    sc, sysids, plan, endpoint, bus = (ground.sc, ground.sysids, ground.plan, ground.endpoint,
                                       ground.bus)
    # No stdin lifeline, no --offset: a worker as on another machine.
    pool = WorkerPool(sc.path, plan, [sysids], endpoint, rate_hz=10.0, lifeline=False)
    clocks = [MissionClock(100.0, epoch=1)]
    try:
        bus.subscribe_trajectories()
        assert bus.latest_trajectories() == {}

        def fly() -> None:
            # The clock is already on the bus when the worker starts: only the beacon's
            # re-publications can reach it.
            pool.start()
            pool.begin()
            # A sample put before the router has the worker's subscription reaches nobody
            # (as the bridge's are, it would be sent again next period; this one is sent once).
            for s in sysids:
                assert bus.wait_subscribed(bus.keys.vehicle_state(s), 10.0)
            publish_beside(bus, sysids, 105.0, 5.0)
            assert bus.wait_for(lambda: set(bus.latest_trajectories()) == set(sysids), 10.0)
            for s, traj in bus.latest_trajectories().items():
                assert_tracks(traj, s, 105.0, 5.0)
            # A re-timed mission: epoch 2 at offset 200 s. Plan time 5 s is now shared 205 s
            # (outside the old references' span 100..120 s: only re-shifted ones plan there).
            clocks.append(MissionClock(200.0, epoch=2))

            def replanned() -> bool:
                publish_beside(bus, sysids, 205.0, 5.0)
                return all(t.t_start_s == pytest.approx(205.0)
                           for t in bus.latest_trajectories().values())

            assert bus.wait_for(replanned, 10.0)

        with_clock(bus, clocks, fly)
        for s, traj in bus.latest_trajectories().items():
            assert_tracks(traj, s, 205.0, 5.0)
        pids = pool.pids
        stats = pool.stop()
        assert stats[0]["event"] == "stopped"
        assert stats[0]["plans"] >= 2 * len(sysids)
        assert all(pid_gone(p) for p in pids)
    finally:
        pool.stop()


def test_a_worker_with_no_clock_on_the_bus_gives_up_naming_the_key(ground, capsys):
    from gcs.cli import main

    code = main(["worker", SCENARIO, "--plan", str(ground.plan), "--vehicles", "1",
                 "--connect", ground.endpoint, "--clock-timeout", "0.5"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert re.search(f"no mission clock on swarm/{ground.sc.name}/mission/clock within 0.5 s",
                     err)


@pytest.mark.parametrize(("extra", "message"), [
    (["--clock-timeout", "0"], "--clock-timeout 0.0: must be a positive number"),
    (["--offset", "nan"], "--offset nan: must be a finite number of seconds"),
])
def test_bad_clock_arguments_are_one_line(tmp_path, capsys, extra, message):
    from gcs.cli import main

    plan = tmp_path / "plan.npz"
    save_references(plan, {1: _reference(1)})
    assert main(["worker", SCENARIO, "--plan", str(plan), "--vehicles", "1", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert message in err

