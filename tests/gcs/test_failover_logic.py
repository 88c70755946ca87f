"""Failover logic without processes: the balancing rule (hypothesis: every vehicle exactly one
live owner, loads within one, owners kept where they can be), a worker's assignment follower
(newest epoch, suspension after a stall), and the supervisor's detection on an in-memory bus
with an injected clock (stall threshold, liveliness, late checks, recovery, the failover
record).

Budget: < 10 s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.bus import Assignment, MemoryBus, MemoryNetwork, WorkerTick
from gcs.model.trajectory import Trajectory
from gcs.workers.assignment import AssignmentFollower, rebalance
from gcs.workers.failover import LATE_SLACK_S, READMIT_S, WorkerSupervisor
from gcs.workers.processes import WorkerPool

NAMES = ["a", "b", "c", "d", "e"]


@st.composite
def situations(draw):
    vehicles = draw(st.sets(st.integers(1, 60), max_size=40))
    workers = draw(st.sets(st.sampled_from(NAMES), min_size=1))
    owners = {v: draw(st.sampled_from([*NAMES, None])) for v in vehicles}
    live = draw(st.sets(st.sampled_from(sorted(workers)), min_size=1))
    return sorted(vehicles), {v: w for v, w in owners.items() if w is not None}, live


@settings(max_examples=300, deadline=None)
@given(situations())
def test_every_vehicle_gets_exactly_one_live_owner_and_loads_stay_within_one(situation):
    vehicles, owners, live = situation
    out = rebalance(owners, vehicles, live)
    assert sorted(out) == vehicles  # each vehicle once
    assert set(out.values()) <= live  # every owner live
    loads = [sum(1 for w in out.values() if w == name) for name in live]
    assert max(loads) - min(loads) <= 1
    # Stable: a vehicle keeps a live owner that was not above its share.
    share = len(vehicles) // len(live)
    for v, w in owners.items():
        if w in live and sum(1 for x in owners.values() if x == w) <= share:
            assert out[v] == w
    # A fixed point: nothing moves when nothing changed.
    assert rebalance(out, vehicles, live) == out


def test_with_no_live_worker_nobody_owns_anything():
    assert rebalance({1: "a", 2: "b"}, [1, 2], set()) == {}


def test_a_dead_workers_vehicles_go_to_the_least_loaded():
    owners = {1: "a", 2: "a", 3: "b", 4: "b", 5: "c"}
    # b's 3 and 4, in order, each to the least loaded then (ties: the first name): c, a.
    assert rebalance(owners, range(1, 6), {"a", "c"}) == {1: "a", 2: "a", 3: "c", 4: "a",
                                                           5: "c"}


def test_the_assignment_keeps_its_owners_sorted_and_only_a_higher_epoch_replaces():
    a = Assignment(2, {3: "b", 1: "a", 2: "b"})
    assert list(a.owners) == [1, 2, 3]
    assert a.vehicles_of("b") == (2, 3)
    assert a.replaces(None)
    assert a.replaces(Assignment(1))
    assert not a.replaces(Assignment(2))


def test_a_follower_plans_the_newest_epoch_and_nothing_after_a_stall_until_it_hears_again():
    f = AssignmentFollower("a", stall_s=0.5)
    assert f.owned() == (0, ())  # nothing before an assignment
    f.on_assignment(Assignment(2, {1: "a", 2: "b"}))
    f.on_assignment(Assignment(1, {1: "b", 2: "a"}))  # older: ignored
    assert f.owned() == (2, (1,))
    f.ticked(0.1)
    assert f.owned() == (2, (1,))
    f.ticked(0.6)  # stalled: its assignment may be stale
    assert f.owned() == (2, ())
    assert f.owned() == (2, ())
    f.on_assignment(Assignment(3, {1: "b", 2: "a"}))  # heard after the stall
    assert f.owned() == (3, (2,))
    assert f.stalls == 1


# ------------------------------------------------------------ the supervisor, in memory
class Clock:
    """An injected shared clock (seconds)."""

    speedup = 1.0

    def __init__(self) -> None:
        self.t = 100.0

    def now_s(self) -> float:
        return self.t

    def wall_seconds(self, dt_s: float) -> float:
        return dt_s


class Ground:
    """A supervisor over two simulated workers a, b (tick reports and tokens on a memory
    bus; no processes: they are members because they follow the assignment)."""

    def __init__(self) -> None:
        net = MemoryNetwork()
        self.bus, self.workers_bus = MemoryBus(net), MemoryBus(net)
        self.clock = Clock()
        pool = WorkerPool(Path("s.toml"), Path("p.npz"), [[1, 2], [3, 4]], "tcp/127.0.0.1:9",
                          10.0, assigned=True)
        self.sup = WorkerSupervisor(pool, self.bus, self.clock, restart=False)
        self.pool = pool
        self.workers_bus.subscribe_assignment()
        self.tokens = {n: self.workers_bus.declare_worker(n) for n in pool.names}
        self.ticks = dict.fromkeys(pool.names, 0)
        self.sup.start_watching()

    def tick(self, *names: str) -> None:
        for n in names:
            self.ticks[n] += 1
            self.workers_bus.publish_worker_tick(WorkerTick(n, self.ticks[n], self.clock.t,
                                                            self.sup.assignment.epoch))

    def run(self, seconds: float, ticking: tuple[str, ...], period_s: float = 0.05) -> None:
        """Advance the clock, the named workers ticking at 10 Hz, a check every period."""
        for k in range(round(seconds / period_s)):
            self.clock.t = round(self.clock.t + period_s, 6)
            if k % 2 == 1:
                self.tick(*ticking)
            self.sup.check()


def test_a_worker_silent_past_the_stall_threshold_is_failed_over_and_recorded():
    g = Ground()
    g.run(1.0, ("w0", "w1"))
    assert g.pool.failovers == []
    t_last = g.clock.t
    g.run(0.3, ("w0",))  # w1 silent for 0.3 s = the threshold: not yet
    assert g.pool.failovers == []
    g.run(0.1, ("w0",))
    [record] = g.pool.failovers
    assert record["worker"] == "w1"
    assert record["reason"] == "stalled"
    assert record["vehicles"] == [3, 4]
    assert record["taken_over_by"] == {"w0": [3, 4]}
    assert record["epoch"] == 2
    assert g.sup.assignment.owners == {1: "w0", 2: "w0", 3: "w0", 4: "w0"}
    assert g.workers_bus.latest_assignment() == g.sup.assignment  # published on the bus
    assert record["resumed_after_s"] is None
    # The new owner's trajectories arrive: the record closes with its latencies.
    g.clock.t += 0.08
    for v in (3, 4):
        g.workers_bus.publish_trajectory(v, Trajectory.hold(g.clock.t, np.zeros(3)), "w0")
    g.sup.check()
    assert record["resumed_after_s"] == pytest.approx(g.clock.t - record["t_detected_s"])
    assert record["detection_latency_s"] > 0.3
    assert record["latency_s"] == pytest.approx(
        record["detection_latency_s"] + record["resumed_after_s"], abs=2e-3)
    assert math.isclose(record["last_tick_s"], t_last, abs_tol=0.051)


def test_a_stall_moves_vehicles_only_to_a_worker_ticking_on_time():
    """A starved machine: w1 silent, w0 late (reports 0.28 s apart: under the 0.3 s stall
    threshold, over the 0.25 s of 'on time'). w1's stall is recorded and nothing moves; once
    w0 has ticked on time for READMIT_S, w1's vehicles go to it."""
    g = Ground()
    g.run(1.0, ("w0", "w1"))
    for _ in range(4):
        for _ in range(4):
            g.clock.t = round(g.clock.t + 0.07, 6)
            g.sup.check()
        g.tick("w0")
    assert [r["worker"] for r in g.pool.failovers] == ["w1"]
    assert g.pool.failovers[0]["taken_over_by"] == {}
    assert g.sup.assignment.epoch == 1
    g.run(READMIT_S - 0.2, ("w0",))  # w0 on time again, but not yet for READMIT_S
    assert g.sup.assignment.epoch == 1
    g.run(0.4, ("w0",))
    assert g.sup.assignment.owners == {1: "w0", 2: "w0", 3: "w0", 4: "w0"}


def test_late_workers_are_the_owners_silent_past_what_the_failover_could_fix():
    """The governor's input: a worker owning vehicles, silent past stall_s + LATE_SLACK_S.
    One silent beside one on time: failed over, never late. Both silent: both late."""
    g = Ground()
    g.run(1.5, ("w0", "w1"))
    assert g.sup.late_workers() == []
    g.run(1.0, ("w0",))  # w1 silent: its vehicles move to w0 at 0.35 s
    assert g.sup.late_workers() == []
    assert g.sup.assignment.vehicles_of("w1") == ()
    g = Ground()
    g.run(1.5, ("w0", "w1"))
    g.run(0.3 + LATE_SLACK_S - 0.1, ())  # (their last reports ≤ 0.05 s before this)
    assert g.sup.late_workers() == []  # not yet past the slack
    g.run(0.15, ())
    assert g.sup.late_workers() == ["w0", "w1"]  # nobody could take them: both late
    g.run(0.1, ("w0", "w1"))
    assert g.sup.late_workers() == []


def test_a_lost_token_is_a_failover_at_once_and_a_recovered_worker_gets_vehicles_back():
    g = Ground()
    g.run(1.0, ("w0", "w1"))
    g.tokens["w1"].close()
    g.sup.check()
    assert [r["reason"] for r in g.pool.failovers] == ["liveliness"]
    # Back (token and ticks): vehicles again only after READMIT_S of steady ticks.
    g.tokens["w1"] = g.workers_bus.declare_worker("w1")
    g.run(READMIT_S - 0.2, ("w0", "w1"))
    assert g.sup.assignment.vehicles_of("w1") == ()
    g.run(0.4, ("w0", "w1"))
    assert len(g.sup.assignment.vehicles_of("w1")) == 2
    assert g.sup.rebalances[-1]["epoch"] == g.sup.assignment.epoch


def test_a_late_check_judges_no_stall_and_with_no_live_worker_the_assignment_stays():
    g = Ground()
    g.run(1.0, ("w0", "w1"))
    g.clock.t += 0.5  # the ground's own loop was held up: nobody ticked, nobody checked
    g.sup.check()
    assert g.pool.failovers == []
    g.run(0.5, ())  # now both are really silent
    assert sorted(r["worker"] for r in g.pool.failovers) == ["w0", "w1"]
    assert all(r["taken_over_by"] == {} for r in g.pool.failovers)
    assert g.sup.assignment.epoch == 1  # unchanged: nobody could take the vehicles


def test_a_worker_that_joins_and_follows_the_assignment_is_given_a_share():
    g = Ground()
    g.run(1.0, ("w0", "w1"))
    g.ticks["r1"] = 0  # e.g. on another machine: it reports the epoch it follows
    g.run(READMIT_S - 0.2, ("w0", "w1", "r1"))
    assert g.sup.assignment.vehicles_of("r1") == ()
    g.run(0.4, ("w0", "w1", "r1"))
    loads = sorted(len(g.sup.assignment.vehicles_of(n)) for n in ("w0", "w1", "r1"))
    assert loads == [1, 1, 2]
    assert g.pool.failovers == []


def test_a_bad_worker_name_is_one_line(tmp_path, capsys):
    from gcs.cli import main
    from gcs.workers.plan_file import save_references

    plan = tmp_path / "plan.npz"
    save_references(plan, {1: Trajectory.hold(0.0, np.zeros(3), 5.0)})
    scenario = Path(__file__).parents[2] / "scenarios" / "hello4.toml"
    assert main(["worker", str(scenario), "--plan", str(plan), "--vehicles", "1",
                 "--assigned", "--name", "a/b"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--name 'a/b' must be 1-64 characters" in err


def test_only_an_exited_process_is_restarted_a_hung_one_may_come_back():
    import subprocess
    import sys

    from gcs.workers.processes import WorkerProcess

    g = Ground()
    procs = {n: subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
             for n in ("w0", "w1")}
    try:
        for n, proc in procs.items():
            g.sup._watch[n].process = WorkerProcess([], proc, Path("/dev/null"), n)
        g.sup.restart = True
        restarted: list[str] = []
        g.sup._restart = restarted.append  # the pool's side effect, recorded
        g.run(1.0, ("w0", "w1"))
        g.tokens["w1"].close()  # its token lapsed, its process lives (hung, e.g. SIGSTOP)
        g.run(0.1, ("w0",))
        assert [r["reason"] for r in g.pool.failovers] == ["liveliness"]
        assert restarted == []
        procs["w0"].kill()
        procs["w0"].wait(5.0)
        g.run(0.1, ())
        assert [r["reason"] for r in g.pool.failovers] == ["liveliness", "exited"]
        assert restarted == ["w0"]
    finally:
        for proc in procs.values():
            proc.kill()
            proc.wait(5.0)
