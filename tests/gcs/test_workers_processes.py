"""Real ``gcs worker`` processes on a real Zenoh router (loopback): they load the plan file,
take the mission offset on stdin, declare liveliness, plan from the states published on the
bus and publish trajectories that track the reference; they stop by PID, and on their own
when their stdin closes (the ground station gone).

Budget: ~15 s (two worker start-ups, a few seconds of planning).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from gcs.bus import BusConfig, BusMode
from gcs.bus.zenoh_bus import ZenohBus
from gcs.config import load_scenario
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.workers.plan_file import save_references
from gcs.workers.planned_mission import free_tcp_port
from gcs.workers.processes import WorkerPool, WorkerStartError
from tests.gcs.test_fly_cli import pid_gone

pytestmark = pytest.mark.integration

BESIDE = np.array([0.3, 0.0, 0.0])
SCENARIO = os.path.join(os.path.dirname(__file__), "..", "..", "scenarios", "hello4.toml")


def _reference(sysid: int) -> Trajectory:
    """Plan time 0..20 s: east along a line 2 m up, one per vehicle, 2 m apart."""
    t = np.linspace(0.0, 20.0, 41)
    pos = np.column_stack([np.full(41, 2.0 * sysid), 0.25 * t, np.full(41, -2.0)])
    vel = np.tile([0.0, 0.25, 0.0], (41, 1))
    return Trajectory(t, pos, vel, np.zeros((41, 3)))


def test_worker_processes_plan_over_zenoh_and_stop_by_pid_or_on_eof(tmp_path):
    sc = load_scenario(SCENARIO)
    sysids = list(sc.fleet.sysids)
    plan = tmp_path / "plan.npz"
    save_references(plan, {s: _reference(s) for s in sysids})
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    bus = ZenohBus(BusConfig(fleet=sc.name, mode=BusMode.ROUTER, listen=(endpoint,)))
    pool = WorkerPool(sc.path, plan, [sysids[:2], sysids[2:]], endpoint, rate_hz=10.0)
    try:
        bus.subscribe_trajectories()
        bus.subscribe_workers()
        pool.start()
        offset = 100.0  # shared time = plan time + 100 s
        pool.begin(offset)
        assert bus.wait_for(lambda: len(bus.alive_workers()) == 2, 5.0)
        assert bus.alive_workers() == {f"local-{g[0]}-{g[-1]}" for g in pool.groups}
        # States 0.3 m beside each reference at shared time 105 s (plan time 5 s).
        t_state = offset + 5.0
        for s in sysids:
            ref = _reference(s).sample(5.0)
            bus.publish_state(VehicleState(s, t_state, ref.pos_ned_m + BESIDE, ref.vel_ned_m_s))
        assert bus.wait_for(lambda: set(bus.latest_trajectories()) == set(sysids), 10.0)
        for s, traj in bus.latest_trajectories().items():
            assert traj.t_start_s == pytest.approx(t_state)
            start = _reference(s).sample(5.0).pos_ned_m + BESIDE
            np.testing.assert_allclose(traj.pos_ned_m[0], start, atol=1e-9)
            tau_end = 5.0 + traj.t_end_s - t_state
            end = traj.pos_ned_m[-1] - _reference(s).sample(tau_end).pos_ned_m
            assert np.linalg.norm(end) < 0.15  # back on the reference within the horizon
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
        bus.close()


def test_a_worker_that_cannot_start_is_reported_with_its_error(tmp_path):
    sc = load_scenario(SCENARIO)
    plan = tmp_path / "plan.npz"
    save_references(plan, {1: _reference(1)})  # vehicle 2's reference is missing
    pool = WorkerPool(sc.path, plan, [[1, 2]], "tcp/127.0.0.1:9", rate_hz=10.0)
    with pytest.raises(WorkerStartError, match="no reference for vehicle 2"):
        pool.start()
    assert all(w.proc.poll() is not None for w in pool.workers)
