"""The fault schedule: parsing (one line per bad input) and the runner against real targets
(a child process for the worker signals, a UDP answerer on loopback for a vehicle's fault
input), timed on the shared clock."""

import asyncio
import json
import socket
import subprocess
import sys
import threading
import time

import pytest

from gcs.clock import SharedClock
from gcs.errors import UserError
from gcs.mission.faults import FaultRunner, FaultTargets, load_faults


def write(tmp_path, text):
    path = tmp_path / "faults.toml"
    path.write_text(text)
    return path


def test_a_schedule_loads_sorted_by_time(tmp_path):
    path = write(tmp_path, """
[[fault]]
at_s = 9.0
kind = "drop_packets"
vehicle = 2
share = 0.2
duration_s = 30
[[fault]]
at_s = 1.5
kind = "kill_worker"
worker = 0
""")
    faults = load_faults(path, [1, 2, 3])
    assert [f.kind for f in faults] == ["kill_worker", "drop_packets"]
    assert (faults[1].share, faults[1].vehicle, faults[1].duration_s) == (0.2, 2, 30.0)


@pytest.mark.parametrize(("text", "message"), [
    ('[[fault]]\nat_s = 1\nkind = "explode"\n', r"fault\[0\]\.kind = 'explode': one of"),
    ('[[fault]]\nat_s = 1\nkind = "kill_worker"\n', r"fault\[0\]\.worker: required"),
    ('[[fault]]\nat_s = -1\nkind = "kill_worker"\nworker = 0\n', r"at_s = -1: must be ≥ 0"),
    ('[[fault]]\nat_s = nan\nkind = "kill_worker"\nworker = 0\n', r"at_s = nan: must be a fin"),
    ('[[fault]]\nat_s = 1\nkind = "drop_packets"\nvehicle = 2\nshare = 1.5\nduration_s = 1\n',
     r"share = 1.5: must be in \[0, 1\]"),
    ('[[fault]]\nat_s = 1\nkind = "kill_vehicle"\nvehicle = 9\n', r"vehicle = 9: not a vehicle"),
    ('[[fault]]\nat_s = 1\nkind = "kill_worker"\nworker = 0\ncolour = 1\n',
     r"fault\[0\]\.colour: unknown field"),
    ('[[fault]]\nat_s = 1\nkind = "kill_worker"\nworker = true\n', r"worker = True: must be an"),
    ("[[fault]\n", r"not valid TOML"),
    ("[other]\nx = 1\n", r"unknown table 'other'"),
])
def test_bad_fault_files_are_one_line_naming_the_field(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(UserError, match=message) as err:
        load_faults(path, [1, 2, 3])
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)


class _Answerer:
    """A UDP socket on loopback that answers each JSON datagram with {"ok": ...}."""

    def __init__(self, ok: bool = True) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.port = self.sock.getsockname()[1]
        self.got: list[dict] = []
        self.ok = ok
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            data, addr = self.sock.recvfrom(65536)
        except TimeoutError:
            return
        self.got.append(json.loads(data))
        answer = {"ok": True} if self.ok else {"ok": False, "error": "share: 7 out of range"}
        self.sock.sendto(json.dumps(answer).encode(), addr)

    def close(self) -> None:
        self.thread.join(6.0)
        self.sock.close()


def test_runner_signals_a_worker_and_sends_a_vehicle_fault_at_their_times(tmp_path):
    path = write(tmp_path, """
[[fault]]
at_s = 0.6
kind = "drop_packets"
vehicle = 2
share = 0.25
duration_s = 5
[[fault]]
at_s = 0.2
kind = "kill_worker"
worker = 0
""")
    faults = load_faults(path, [1, 2])
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    answerer = _Answerer()
    clock = SharedClock(speedup=2.0)
    try:
        targets = FaultTargets(lambda: [child.pid], lambda s: None,
                               lambda s: (answerer.port, 41) if s == 2 else None)

        async def main():
            runner = FaultRunner(faults, clock, targets)
            t0 = clock.now_s()
            runner.start(t0)
            await asyncio.sleep(clock.wall_seconds(1.5))
            await runner.stop()
            return runner.applied

        applied = asyncio.run(main())
        assert child.wait(5) == -9  # SIGKILL
        assert answerer.got == [{"op": "drop", "instance": 41, "duration_s": 5.0,
                                 "share": 0.25}]
        assert [a["kind"] for a in applied] == ["kill_worker", "drop_packets"]
        assert all(a["ok"] for a in applied)
        # Each applied at (not before) its shared time. The upper bound tells shared from wall
        # time: sleeping at_s *wall* seconds at speedup 2 would apply the second fault 0.6
        # shared s late; 0.5 shared s (0.25 s wall) is the scheduling slack allowed.
        for a in applied:
            assert a["at_s"] <= a["t_s"] < a["at_s"] + 0.5
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        answerer.close()


def test_a_refused_or_impossible_fault_is_recorded_and_the_rest_still_run(tmp_path):
    path = write(tmp_path, """
[[fault]]
at_s = 0.0
kind = "kill_worker"
worker = 3
[[fault]]
at_s = 0.05
kind = "silence_vehicle"
vehicle = 1
duration_s = 1
""")
    faults = load_faults(path, [1])
    answerer = _Answerer(ok=False)
    clock = SharedClock()

    async def main():
        runner = FaultRunner(faults, clock, FaultTargets(lambda: [], lambda s: None,
                                                         lambda s: (answerer.port, 0)))
        runner.start(clock.now_s())
        deadline = time.monotonic() + 5.0
        while len(runner.applied) < 2 and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        await runner.stop()
        return runner.applied

    try:
        applied = asyncio.run(main())
    finally:
        answerer.close()
    assert [a["ok"] for a in applied] == [False, False]
    assert "no worker 3" in applied[0]["error"]
    assert "share: 7 out of range" in applied[1]["error"]
