"""The Zenoh bus between processes on loopback: a subprocess peer, a spawned peer, fork
refused, liveliness of a SIGKILLed and of a hung worker, and client → router → client
through `gcs router`. Every process started here is stopped by its PID."""

from __future__ import annotations

import json
import multiprocessing
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from bus_testing import (
    endpoint,
    free_port,
    free_port_run,
    open_listening_bus,
    sample_index,
    sample_state,
    spawned_publisher,
)

from gcs.bus import BusConfig, BusMode
from gcs.bus.zenoh_bus import BusForkError, BusOpenError, ZenohBus
from gcs.model.vehicle import VehicleState

PEER_SCRIPT = Path(__file__).with_name("bus_testing.py")
FAST = {"open_delay_s": 0.05}
WAIT_S = 5.0


def read_event(proc: subprocess.Popen, timeout_s: float = WAIT_S) -> dict:
    """The next JSON line on ``proc``'s stdout (bounded wait)."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    assert ready, f"pid {proc.pid}: no output within {timeout_s} s"
    line = proc.stdout.readline()
    assert line, f"pid {proc.pid} exited ({proc.poll()}) before printing"
    return json.loads(line)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=5)


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen]]:
    started: list[subprocess.Popen] = []
    yield started
    for proc in started:
        stop(proc)


def start(started: list[subprocess.Popen], *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, text=True)
    started.append(proc)
    return proc


def start_peer(started: list[subprocess.Popen], *args: str) -> subprocess.Popen:
    proc = start(started, str(PEER_SCRIPT), "--fleet", "p", *args)
    assert read_event(proc)["event"] == "ready"
    return proc


def start_router(started: list[subprocess.Popen]) -> tuple[subprocess.Popen, int]:
    """``gcs router --watch`` on a free port, ready; once more on a new port if another
    process bound the port first (the router then exits with its one-line error)."""
    for attempt in range(2):
        port = free_port()
        router = start(started, "-m", "gcs.cli", "router", "--listen", endpoint(port),
                       "--watch", "--fleet", "p")
        ready, _, _ = select.select([router.stdout], [], [], WAIT_S)
        line = router.stdout.readline() if ready else ""
        if line or attempt == 1:
            break
    assert line, f"gcs router exited ({router.poll()}) on two free ports"
    ready = json.loads(line)
    assert ready["event"] == "ready"
    assert ready["listen"] == [endpoint(port)]
    return router, port


def exact_and_ordered(states: list[VehicleState]) -> bool:
    """Every received state is bit-for-bit the one sent, in send order per vehicle."""
    last: dict[int, int] = {}
    for s in states:
        k = sample_index(s)
        ref = sample_state(s.vehicle_id, k)
        if not (s.t_s == ref.t_s and (s.pos_ned_m == ref.pos_ned_m).all()
                and (s.vel_ned_m_s == ref.vel_ned_m_s).all() and s.yaw_rad == ref.yaw_rad
                and (s.armed, s.mode, s.landed) == (ref.armed, ref.mode, ref.landed)):
            return False
        if k <= last.get(s.vehicle_id, -1):
            return False
        last[s.vehicle_id] = k
    return True


def test_a_subprocess_peer_publishes_and_this_process_receives(processes) -> None:
    got: list[VehicleState] = []
    bus, where = open_listening_bus(lambda listen: BusConfig(fleet="p", listen=(listen,), **FAST))
    with bus:
        bus.subscribe_states(got.append)
        start_peer(processes, "--connect", where, "--vehicles", "1,2")
        assert bus.wait_for(lambda: sum(s.vehicle_id == 2 for s in got) >= 20, WAIT_S)
        snapshot = list(got)
    assert {s.vehicle_id for s in snapshot} == {1, 2}
    assert exact_and_ordered(snapshot)


def test_a_spawned_peer_publishes_and_the_parent_receives() -> None:
    ctx = multiprocessing.get_context("spawn")
    parent_end, child_end = ctx.Pipe()
    got: list[VehicleState] = []
    bus, where = open_listening_bus(lambda listen: BusConfig(fleet="p", listen=(listen,), **FAST))
    with bus:
        bus.subscribe_states(got.append)
        child = ctx.Process(target=spawned_publisher, args=(
            BusConfig(fleet="p", connect=(where,), **FAST), [9], 10.0, child_end))
        child.start()
        try:
            assert parent_end.poll(WAIT_S), "the spawned peer did not report ready"
            assert len(parent_end.recv()) >= 16  # its Zenoh id
            assert bus.wait_for(lambda: len(got) >= 10, WAIT_S)
        finally:
            os.kill(child.pid, signal.SIGKILL)
            child.join(5)
    assert exact_and_ordered(list(got))
    assert child.exitcode == -signal.SIGKILL


def test_a_forked_child_is_refused_a_bus_instead_of_hanging() -> None:
    with ZenohBus(BusConfig(fleet="p", **FAST)) as bus:
        pid = os.fork()
        if pid == 0:  # child: must not touch the inherited Zenoh runtime
            code = 0
            try:
                ZenohBus(BusConfig(fleet="p"))
            except BusForkError:
                code |= 1
            try:
                bus.publish_state(sample_state(1, 0))
            except BusForkError:
                code |= 2
            bus.close()  # only marks it closed in the child
            os._exit(10 + code)
        deadline = time.monotonic() + WAIT_S
        while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        if done[0] == 0:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            pytest.fail("the forked child hung")
        assert os.waitstatus_to_exitcode(done[1]) == 13
        assert not bus.closed  # the parent's bus is untouched
        bus.subscribe_states()
        bus.publish_state(sample_state(1, 0))
        assert bus.wait_for(lambda: 1 in bus.latest_states(), WAIT_S)


def test_a_sigkilled_worker_is_seen_gone_within_a_bounded_time(processes) -> None:
    bus, where = open_listening_bus(lambda listen: BusConfig(fleet="p", listen=(listen,), **FAST))
    with bus:
        changes: list[tuple[str, bool]] = []
        bus.subscribe_workers(lambda name, alive: changes.append((name, alive)))
        worker = start_peer(processes, "--connect", where, "--worker", "w1")
        assert bus.wait_for(lambda: bus.alive_workers() == {"w1"}, WAIT_S)
        t0 = time.monotonic()
        os.kill(worker.pid, signal.SIGKILL)
        assert bus.wait_for(lambda: not bus.alive_workers(), WAIT_S)
        gone_after_s = time.monotonic() - t0
        worker.wait(5)
    assert changes == [("w1", True), ("w1", False)]
    assert gone_after_s < 1.0  # the closed TCP link, not the lease (measured: milliseconds)


def test_a_hung_worker_is_seen_gone_after_the_lease(processes) -> None:
    lease_s = 0.5
    bus, where = open_listening_bus(lambda listen: BusConfig(
        fleet="p", listen=(listen,), lease_s=lease_s, **FAST))
    with bus:
        bus.subscribe_workers()
        worker = start_peer(processes, "--connect", where, "--worker", "w1",
                            "--lease-s", str(lease_s))
        assert bus.wait_for(lambda: bus.alive_workers() == {"w1"}, WAIT_S)
        t0 = time.monotonic()
        os.kill(worker.pid, signal.SIGSTOP)  # alive but silent: only the lease can tell
        try:
            assert bus.wait_for(lambda: not bus.alive_workers(), 4 * lease_s + 1.0)
            gone_after_s = time.monotonic() - t0
        finally:
            os.kill(worker.pid, signal.SIGKILL)
            worker.wait(5)
    assert 0.5 * lease_s <= gone_after_s <= 3 * lease_s + 0.5


def test_clients_talk_through_gcs_router_and_see_a_worker_die(processes) -> None:
    router, port = start_router(processes)
    client = {"fleet": "p", "mode": BusMode.CLIENT, "connect": (endpoint(port),), **FAST}
    got: list[VehicleState] = []
    with ZenohBus(BusConfig(**client)) as bus:
        bus.subscribe_states(got.append)
        bus.subscribe_workers()
        worker = start_peer(processes, "--mode", "client", "--connect", endpoint(port),
                            "--worker", "w2", "--vehicles", "4")
        assert bus.wait_for(lambda: len(got) >= 10 and bus.alive_workers() == {"w2"}, WAIT_S)
        assert bus.connected_count() == 1  # the router only: clients have no direct link
        assert read_event(router) == {"event": "worker", "fleet": "p", "name": "w2",
                                      "alive": True}
        os.kill(worker.pid, signal.SIGKILL)
        worker.wait(5)
        assert bus.wait_for(lambda: not bus.alive_workers(), WAIT_S)
        assert read_event(router)["alive"] is False
        assert exact_and_ordered(list(got))
    os.kill(router.pid, signal.SIGTERM)
    assert router.wait(timeout=5) == 0
    assert read_event(router) == {"event": "stopped"}


def test_open_failures_are_bus_open_errors_naming_the_endpoints() -> None:
    with socket.socket() as taken:  # bound, not listening: a connect is refused, no race
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(BusOpenError, match=f"connect=\\['tcp/127.0.0.1:{port}'\\]"):
            ZenohBus(BusConfig(mode=BusMode.CLIENT, connect=(endpoint(port),)))
        taken.listen()
        with pytest.raises(BusOpenError, match="listen"):
            ZenohBus(BusConfig(listen=(endpoint(port),)))


def test_gcs_router_refuses_a_bad_endpoint_in_one_line(capsys) -> None:
    from gcs.cli import main

    assert main(["router", "--listen", "tcp/127.0.0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["gcs: error: bus config: listen endpoint 'tcp/127.0.0.1' is not "
                   "PROTO/HOST:PORT (e.g. tcp/127.0.0.1:7447)"]


def test_bench_bus_delivers_every_state_on_every_transport(capsys) -> None:
    from gcs.cli import main

    port = free_port_run(4)  # bench bus takes 4 consecutive ports from --port
    assert main(["bench", "bus", "--vehicles", "5", "--seconds", "0.3", "--burst", "300",
                 "--port", str(port), "--codec-repeats", "500"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for transport in ("zenoh", "zenoh-batched", "zenoh-raw", "udp"):
        paced, burst = doc[transport]["paced"], doc[transport]["burst"]
        assert paced["sent"] == 5 * 9
        assert paced["received"] == paced["sent"]
        assert burst["received"] == burst["sent"] == 300
        assert 0 < paced["latency_us"]["p50"] <= paced["latency_us"]["p99"]
    assert doc["codec"]["wire"]["bytes"] == doc["setup"]["state_bytes"] == 81


def test_a_program_that_forgets_close_still_exits(processes) -> None:
    """Zenoh's default callback threads would keep the interpreter alive; ours do not."""
    code = ("from gcs.bus import BusConfig\n"
            "from gcs.bus.zenoh_bus import ZenohBus\n"
            "bus = ZenohBus(BusConfig(fleet='p', open_delay_s=0.05))\n"
            "bus.subscribe_states(print)\n"
            "bus.subscribe_workers()\n"
            "bus.declare_worker('forgetful')\n"
            "print('{\"event\": \"ready\"}', flush=True)\n")
    proc = start(processes, "-c", code)
    assert read_event(proc) == {"event": "ready"}
    assert proc.wait(timeout=WAIT_S) == 0


def test_a_listening_bus_whose_port_was_taken_in_between_opens_on_a_new_one(monkeypatch):
    """The race free_port leaves open (another process binds the port before Zenoh does) is
    met by one more try on a fresh port, not by a failed test."""
    import bus_testing

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        first = taken.getsockname()[1]
        ports = iter([first, bus_testing.free_port()])
        monkeypatch.setattr(bus_testing, "free_port", lambda: next(ports))
        bus, where = bus_testing.open_listening_bus(
            lambda listen: BusConfig(fleet="p", listen=(listen,), **FAST))
        with bus:
            assert where != endpoint(first)
            assert bus.config.listen == (where,)
