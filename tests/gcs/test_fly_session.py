"""``gcs fly`` from a shell runs the ground station in a session of its own
(gcs/runtime/session.py): a launcher that forwards signals and a child in a new session (its
own autogroup), which dies with the launcher.

Each case starts the real console script with ``--no-sim`` on a loopback port nobody sends
to, so the ground station sits in discovery (20 s) — long enough to look at it.

Budget: < 15 s.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GCS = str(Path(sys.executable).with_name("gcs"))
WAIT_S = 10.0  # wall bound for the child to appear or vanish (it imports numpy, zenoh: ~2 s)

pytestmark = pytest.mark.integration


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _child_of(pid: int) -> int:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        if kids:
            return int(kids[0])
        time.sleep(0.05)
    raise AssertionError(f"gcs fly (pid {pid}) started no child within {WAIT_S} s")


def _autogroup(pid: int) -> str:
    """The autogroup name /proc gives for ``pid`` ("/autogroup-17"), or "" where the kernel
    has none or reports nothing."""
    try:
        words = Path(f"/proc/{pid}/autogroup").read_text().split()
    except OSError:
        return ""
    return words[0] if words else ""


def _gone(pid: int, within_s: float) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
            # A zombie (not yet reaped by its launcher) counts as gone.
            if Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z":
                return True
        except (ProcessLookupError, FileNotFoundError):
            return True
        time.sleep(0.05)
    return False


def _wait_for_run(tmp_path: Path) -> None:
    """Until the ground station has begun its run (summary.json is written from its first
    step on: its signal handlers are in place)."""
    summary_file = tmp_path / "run" / "summary.json"
    deadline = time.monotonic() + WAIT_S
    while not summary_file.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert summary_file.exists(), "the ground station never started its run"


def _start(tmp_path: Path, env: dict | None = None) -> subprocess.Popen:
    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    return subprocess.Popen([GCS, "fly", str(ROOT / "scenarios" / "hello4.toml"), "--no-sim",
                             "--connect", url, "--run-dir", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def test_the_ground_station_runs_in_its_own_session_and_ctrl_c_reaches_it(tmp_path):
    proc = _start(tmp_path)
    try:
        child = _child_of(proc.pid)
        assert os.getsid(child) == child != os.getsid(proc.pid)
        groups = [_autogroup(p) for p in (child, proc.pid)]
        if all(groups):  # kernels that report autogroups (some sandboxes' /proc reads empty)
            assert groups[0] != groups[1]
        _wait_for_run(tmp_path)
        proc.send_signal(signal.SIGINT)  # Ctrl-C goes to the launcher, the terminal's job
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130  # the child's code: interrupted
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["status"] == "interrupted"
    assert _gone(child, 1.0)


def test_killing_the_launcher_kills_the_ground_station(tmp_path):
    proc = _start(tmp_path)
    try:
        child = _child_of(proc.pid)
        _wait_for_run(tmp_path)  # past its start-up check: only PR_SET_PDEATHSIG can end it
        proc.kill()  # SIGKILL of the pid the operator sees: the ground station is lost
        proc.wait(5)
        assert _gone(child, 2.0), f"child {child} outlived its launcher"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_gcs_same_session_keeps_one_process(tmp_path):
    proc = _start(tmp_path, env=dict(os.environ, GCS_SAME_SESSION="1"))
    try:
        time.sleep(2.0)
        assert Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split() == [] \
            or os.getsid(proc.pid) == os.getsid(os.getpid())
        assert os.getsid(proc.pid) == os.getsid(os.getpid())
    finally:
        proc.kill()
        proc.wait(5)
