"""``gcs fly`` as a user runs it (a subprocess that starts its own sim fleet): hello4 end to end
in real time, checked from its JSON summary and its tlog; Ctrl-C once holds, twice lands on
planned spots; bad input is one line and exit 2; no simulated vehicle outlives the command.
Budget: ~25 s (hello4, real time) + ~20 s (Ctrl-C, speedup 2) + < 3 s."""

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.config import load_scenario
from gcs.link.mavlink_env import mavlink, mavutil

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
GCS = str(Path(sys.executable).with_name("gcs"))


def scenario_copy(tmp_path: Path, first_instance: int, **replace: str) -> Path:
    """hello4 on other instances (ports) than any other test; patterns copied alongside."""
    text = (ROOT / "scenarios" / "hello4.toml").read_text()
    text = text.replace("first_instance = 0", f"first_instance = {first_instance}")
    for old, new in replace.items():
        text = text.replace(old, new)
    (tmp_path / "patterns").mkdir(exist_ok=True)
    for f in (ROOT / "scenarios" / "patterns").iterdir():
        (tmp_path / "patterns" / f.name).write_bytes(f.read_bytes())
    path = tmp_path / "hello4.toml"
    path.write_text(text)
    return path


def read_tlog(path: Path):
    """Per sysid: LOCAL_POSITION_NED track (N, 3) and the last HEARTBEAT's armed flag."""
    reader = mavutil.mavlink_connection(str(path))
    tracks: dict[int, list] = {}
    armed: dict[int, bool] = {}
    while (m := reader.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"])) is not None:
        s = m.get_srcSystem()
        if m.get_type() == "LOCAL_POSITION_NED":
            tracks.setdefault(s, []).append((m.x, m.y, m.z))
        elif m.type != mavlink.MAV_TYPE_GCS:
            armed[s] = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    return {s: np.array(t) for s, t in tracks.items()}, armed


def pid_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_fly_hello4_end_to_end_in_real_time(tmp_path):
    path = scenario_copy(tmp_path, 64)
    tlog = tmp_path / "hello4.tlog"
    t0 = time.monotonic()
    done = subprocess.run([GCS, "fly", str(path), "--tlog", str(tlog)], capture_output=True,
                          text=True, timeout=90, cwd=tmp_path)
    wall = time.monotonic() - t0
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["status"] == "ok"
    assert len(summary["links"]) == 4  # per-vehicle ports
    assert summary["landed"] is True
    assert [p["kind"] for p in summary["phases"]] == ["takeoff", "formation", "waypoints", "land"]
    assert summary["min_separation_ratio"] >= 1.0  # flown, not only planned
    assert summary["setpoints_refused"] == 0
    assert any("NAV_DLL_ACT = 1 (corrected" in line for line in summary["preflight"])
    assert wall < 60
    assert sum(p["wall_s"] for p in summary["phases"]) < 40  # the issue: flies in < 40 s
    assert pid_gone(summary["sim_pid"])

    sc = load_scenario(path)
    slots = sc.formation("arch").slots_ned_m
    waypoints = sc.waypoint_set("beyond").positions_ned_m
    tracks, armed = read_tlog(tlog)
    assert sorted(tracks) == list(sc.fleet.sysids)
    for k, sysid in enumerate(sc.fleet.sysids):
        track = tracks[sysid]
        np.testing.assert_allclose(track[0], sc.fleet.spawn_ned_m[k], atol=0.1)
        assert np.min(np.linalg.norm(track - slots[k], axis=1)) < 0.3
        assert np.min(np.linalg.norm(track - waypoints[k], axis=1)) < 0.3
        assert track[-1][2] > -0.15  # on the ground at the end
        np.testing.assert_allclose(track[-1][:2], waypoints[k][:2], atol=0.4)  # "below"
        assert armed[sysid] is False


def _wait_for_line(proc: subprocess.Popen, pattern: str, timeout_s: float, seen: list[str]):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stderr], [], [], 0.2)
        if ready:
            line = proc.stderr.readline()
            seen.append(line)
            if re.search(pattern, line):
                return line
        if proc.poll() is not None:
            break
    raise AssertionError(f"{pattern!r} not seen; stderr: {''.join(seen)[-2000:]}")


def test_first_ctrl_c_holds_the_fleet_second_lands_it_on_separate_spots(tmp_path):
    # This run also uses the shared scheme: all four vehicles on one ground-station port.
    path = scenario_copy(tmp_path, 68, **{
        'scheme = "per_vehicle"   # instance i on udpin:127.0.0.1:14540+i':
        'scheme = "shared"\nshared_url = "udpin:127.0.0.1:24968"'})
    tlog = tmp_path / "ctrlc.tlog"
    proc = subprocess.Popen([GCS, "fly", str(path), "--tlog", str(tlog), "--speedup", "2", "-v"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    seen: list[str] = []
    try:
        _wait_for_line(proc, r"phase 1: formation", 40, seen)
        time.sleep(1.0)  # mid-leg towards the arch
        proc.send_signal(signal.SIGINT)
        _wait_for_line(proc, r"fleet holding", 10, seen)
        time.sleep(1.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, "".join(seen) + err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["status"] == "interrupted"
    assert summary["links"] == ["udpin:127.0.0.1:24968"]  # one port for all four
    assert summary["min_separation_ratio"] >= 1.0
    assert [p["kind"] for p in summary["phases"]] == ["takeoff"]  # the arch was never reached
    assert pid_gone(summary["sim_pid"])

    sc = load_scenario(path)
    tracks, armed = read_tlog(tlog)
    slots = sc.formation("arch").slots_ned_m
    final = np.array([tracks[s][-1] for s in sc.fleet.sysids])
    assert np.all(final[:, 2] > -0.15)  # all on the ground
    assert sc.separation.pairwise_min_ratio(final)[0] >= 1.0  # on separate spots
    for k, s in enumerate(sc.fleet.sysids):
        assert np.min(np.linalg.norm(tracks[s] - slots[k], axis=1)) > 0.3
        assert armed[s] is False


@pytest.mark.parametrize(("args", "message"), [
    (["fly", "no/such.toml"], r"no/such.toml"),
    (["fly", "{scenario}", "--speedup", "-1"], r"--speedup -1.0: must be a positive number"),
    (["fly", "{scenario}", "--connect", "/dev/ttyUSB9:57600"], r"serial link needs --no-sim"),
    (["monitor", "--instances", "5-2"], r"--instances '5-2'"),
    (["fly", "{scenario}", "--no-sim", "--connect", "/dev/ttyUSB9:9600"],
     r"4 vehicle\(s\) on 9600 baud: even the minimum rates need"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    path = scenario_copy(tmp_path, 72)
    argv = [a.replace("{scenario}", str(path)) for a in args]
    done = subprocess.run([GCS, *argv], capture_output=True, text=True, timeout=20)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert re.search(message, lines[0])


def test_no_sim_refuses_bad_failsafes_then_flies_and_never_stops_vehicles_it_did_not_start(
        tmp_path):
    from gcs.clock import SharedClock
    from gcs.runtime.supervisor import FleetLaunch, SimSupervisor

    path = scenario_copy(tmp_path, 92, **{
        '  { kind = "formation", name = "arch", hold_s = 2.0 },\n': "",
        '  { kind = "waypoints", name = "beyond", hold_s = 1.0 },\n': ""})
    sc = load_scenario(path)
    ours = SimSupervisor(FleetLaunch(4, 92, sc.fleet.spawn_ned_m, 4), SharedClock())
    try:
        ours.start()
        refused = subprocess.run([GCS, "fly", str(path), "--no-sim"], capture_output=True,
                                 text=True, timeout=60, cwd=tmp_path)
        assert refused.returncode == 2, refused.stderr
        lines = refused.stderr.strip().splitlines()
        assert len(lines) == 1
        assert "preflight refused" in lines[0]
        assert "vehicle 93: COM_OBL_RC_ACT = 0" in lines[0]
        assert ours.alive()

        tlog = tmp_path / "nosim.tlog"
        flown = subprocess.run([GCS, "fly", str(path), "--no-sim", "--failsafe", "set",
                                "--tlog", str(tlog)], capture_output=True, text=True,
                               timeout=90, cwd=tmp_path)
        assert flown.returncode == 0, flown.stderr[-2000:]
        summary = json.loads(flown.stdout.strip().splitlines()[-1])
        assert summary["status"] == "ok"
        assert "sim_pid" not in summary
        assert [p["kind"] for p in summary["phases"]] == ["takeoff", "land"]
        time.sleep(0.5)
        assert ours.alive()  # sim-fleet exits when any of its vehicles dies
        tracks, armed = read_tlog(tlog)
        for sysid in sc.fleet.sysids:
            assert tracks[sysid][:, 2].min() < -1.7
            assert tracks[sysid][-1][2] > -0.15
            assert armed[sysid] is False
    finally:
        ours.stop()
    assert not ours.alive()
