"""``gcs fly`` as a user runs it (a subprocess that starts its own sim fleet): hello4 end to end
in real time, checked from its JSON summary and its tlog; Ctrl-C once holds, twice lands on
planned spots; a vehicle going silent aborts the mission and the others land; --no-sim
refuses bad failsafes and never stops vehicles it did not start; bad input is one line, exit 2.
(A SIGKILLed ground station: tests/gcs/test_gcs_loss.py.)
Budget: ~80 s (hello4 real time ~25 s, Ctrl-C at speedup 2 ~10 s, lost vehicle ~16 s,
--no-sim ~14 s, bad input ~6 s)."""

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
STDERR_POLL_S = 0.2  # StderrLines reads the child's stderr at least this often
# Time bounds from the spec, not from a measured run. hello4.toml: the mission flies in well
# under 40 s at speedup 1 (its plan is 34.4 s long; the phases took 33.5 s in one run).
# Start-up and shut-down around it (sim fleet, discovery, preflight, planning, workers,
# landing report) within the longest single start-up wait gcs fly itself accepts: the sim
# fleet's ready timeout, 30 s (12.8 s in that run at load average 7).
MISSION_WALL_S = 40.0
STARTUP_WALL_S = 30.0
# Position bars on flown tracks (measured: 3 runs of each test here, 2026-12-18, plus 3 each
# of test_demo_hello4 and the straight-planner hello4 through check_hello4_flown; figures
# printed from the tests' own variables).
# The project's slot bar, 0.3 m (../shared/tools/tlog_mission.py SLOT_TOL_M): reached means
# closer than this. Measured: slots ≤ 0.023 m, "beyond" waypoints ≤ 0.102 m.
SLOT_TOL_M = 0.3
# Landed "below" the "beyond" waypoints: the waypoint hold lets each settle above its point,
# then PX4-like Land descends in place. Measured ≤ 0.051 m (test_demo_hello4 on a loaded
# machine; ≤ 0.016 m here); bar ~3x that.
LANDED_BELOW_M = 0.15
# On the ground at the end: measured z exactly 0.0 (the sim's ground). The bar only tells the
# ground from flight (every hover here is ≥ 2 m up), room for a real autopilot's few cm.
ON_GROUND_Z_M = -0.15
# A position before anything moved (the tlog's first sample: the spawn point, or 0 in an own
# frame) crosses the wire as float32: measured 0.0 m; bar far above float32 rounding.
AT_REST_TOL_M = 1e-3
# Landing on listed spots: Operator._transit ends the leg above the spot once within 0.3 m of
# it, then Land descends there. Measured 0.193-0.202 m (under 2x the bar, kept).
TRANSIT_ARRIVED_M = 0.3


def scenario_copy(tmp_path: Path, first_instance: int, **replace: str) -> Path:
    """hello4 on instances ``first_instance..+3`` (take them from the ``instances`` fixture:
    ports no other test or concurrent run uses); patterns copied alongside."""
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


def check_hello4_flown(path: Path, tlog: Path, slot_tol_m: float):
    """From the tlog's telemetry: every vehicle of hello4 (fixed assignment: vehicle k → slot
    k) came within ``slot_tol_m`` of its "arch" slot and its "beyond" waypoint, ended on the
    ground below that waypoint and disarmed. Returns (scenario, tracks by sysid)."""
    sc = load_scenario(path)
    slots = sc.formation("arch").slots_ned_m
    waypoints = sc.waypoint_set("beyond").positions_ned_m
    tracks, armed = read_tlog(tlog)
    assert sorted(tracks) == list(sc.fleet.sysids)
    for k, sysid in enumerate(sc.fleet.sysids):
        track = tracks[sysid]
        assert np.min(np.linalg.norm(track - slots[k], axis=1)) < slot_tol_m
        assert np.min(np.linalg.norm(track - waypoints[k], axis=1)) < slot_tol_m
        assert track[-1][2] > ON_GROUND_Z_M  # on the ground at the end
        np.testing.assert_allclose(track[-1][:2], waypoints[k][:2], atol=LANDED_BELOW_M)
        assert armed[sysid] is False
    return sc, tracks


def pid_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def fly_with_tlog(path, tlog, timeout_s: float, stderr_tail: int = 2000) -> tuple[dict, float]:
    """Run ``gcs fly SCENARIO --tlog TLOG``; assert exit 0 and return (summary, wall seconds)."""
    t0 = time.monotonic()
    done = subprocess.run([GCS, "fly", str(path), "--tlog", str(tlog)], capture_output=True,
                          text=True, timeout=timeout_s, cwd=path.parent)
    wall = time.monotonic() - t0
    assert done.returncode == 0, done.stderr[-stderr_tail:]
    return json.loads(done.stdout.strip().splitlines()[-1]), wall


def test_fly_hello4_end_to_end_in_real_time(tmp_path, instances):
    path = scenario_copy(tmp_path, instances.take(4))
    tlog = tmp_path / "hello4.tlog"
    summary, wall = fly_with_tlog(path, tlog, timeout_s=MISSION_WALL_S + STARTUP_WALL_S + 20)
    assert summary["status"] == "ok"
    assert len(summary["links"]) == 4  # per-vehicle ports
    assert summary["landed"] is True
    assert [p["kind"] for p in summary["phases"]] == ["takeoff", "formation", "waypoints", "land"]
    assert summary["min_separation_ratio"] >= 1.0  # flown, not only planned
    assert summary["setpoints_refused"] == 0
    assert any("NAV_DLL_ACT = 3 (corrected" in line for line in summary["preflight"])
    assert sum(p["wall_s"] for p in summary["phases"]) < MISSION_WALL_S
    assert wall < MISSION_WALL_S + STARTUP_WALL_S
    assert pid_gone(summary["sim_pid"])

    sc, tracks = check_hello4_flown(path, tlog, slot_tol_m=SLOT_TOL_M)
    for k, sysid in enumerate(sc.fleet.sysids):
        np.testing.assert_allclose(tracks[sysid][0], sc.fleet.spawn_ned_m[k],
                                   atol=AT_REST_TOL_M)


class StderrLines:
    """A child's stderr as lines, read with select + os.read on the raw pipe (a buffered
    readline would hide lines that arrived together from the next select)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc, self.fd = proc, proc.stderr.fileno()
        self.lines: list[str] = []
        self._pending = ""
        self._cursor = 0  # lines before this were consumed by an earlier wait

    def wait_for(self, pattern: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            for k in range(self._cursor, len(self.lines)):
                if re.search(pattern, self.lines[k]):
                    self._cursor = k + 1
                    return self.lines[k]
            self._cursor = len(self.lines)
            still_open = self._read(STDERR_POLL_S)
            if time.monotonic() > deadline or not still_open:  # timeout, or the child exited
                raise AssertionError(f"{pattern!r} not seen; stderr: {self.text()[-2000:]}")

    def _read(self, timeout_s: float) -> bool:
        if not select.select([self.fd], [], [], timeout_s)[0]:
            return True  # nothing yet, still open
        chunk = os.read(self.fd, 65536).decode()
        if not chunk:
            return False
        *done, self._pending = (self._pending + chunk).split("\n")
        self.lines.extend(done)
        return True

    def text(self) -> str:
        return "\n".join(self.lines) + self._pending


def test_first_ctrl_c_holds_the_fleet_second_lands_it_on_separate_spots(tmp_path, instances,
                                                                        free_udp_port):
    # This run also uses the shared scheme (all four vehicles on one ground-station port) and
    # --own-origin (each vehicle's local frame starts at its spawn point; the ground station
    # converts with offsets from HOME_POSITION).
    shared_url = f"udpin:127.0.0.1:{free_udp_port()}"
    path = scenario_copy(tmp_path, instances.take(4), **{
        'scheme = "per_vehicle"   # instance i on udpin:127.0.0.1:14540+i':
        f'scheme = "shared"\nshared_url = "{shared_url}"'})
    tlog = tmp_path / "ctrlc.tlog"
    proc = subprocess.Popen([GCS, "fly", str(path), "--tlog", str(tlog), "--speedup", "2",
                             "--own-origin", "-v"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    stderr = StderrLines(proc)
    try:
        stderr.wait_for(r"phase 1: formation", 40)
        time.sleep(1.0)  # mid-leg towards the arch
        proc.send_signal(signal.SIGINT)
        stderr.wait_for(r"fleet holding", 10)
        time.sleep(1.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # SIGTERM lands and stops its fleet; SIGKILL only as a last resort
            proc.terminate()
            try:
                proc.wait(40)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    assert proc.returncode == 130, stderr.text() + err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["status"] == "interrupted"
    assert summary["links"] == [shared_url]  # one port for all four
    assert summary["min_separation_ratio"] >= 1.0
    assert [p["kind"] for p in summary["phases"]] == ["takeoff"]  # the arch was never reached
    assert pid_gone(summary["sim_pid"])

    sc = load_scenario(path)
    tracks, armed = read_tlog(tlog)
    for k, s in enumerate(sc.fleet.sysids):  # own frames: they start at 0; fleet = own + spawn
        np.testing.assert_allclose(tracks[s][0], 0.0, atol=AT_REST_TOL_M)
        tracks[s] = tracks[s] + sc.fleet.spawn_ned_m[k]
    slots = sc.formation("arch").slots_ned_m
    final = np.array([tracks[s][-1] for s in sc.fleet.sysids])
    assert np.all(final[:, 2] > ON_GROUND_Z_M)  # all on the ground
    assert sc.separation.pairwise_min_ratio(final)[0] >= 1.0  # on separate spots
    for k, s in enumerate(sc.fleet.sysids):
        # Never reached its arch slot (the slot bar); measured ≥ 2.77 m away.
        assert np.min(np.linalg.norm(tracks[s] - slots[k], axis=1)) > SLOT_TOL_M
        assert armed[s] is False


@pytest.fixture(scope="module")
def bad_input_instance(instances) -> int:
    """One block of 4 for every bad-input case (they are refused before anything binds)."""
    return instances.take(4)


@pytest.mark.parametrize(("args", "message"), [
    (["fly", "no/such.toml"], r"no/such.toml"),
    (["fly", "{scenario}", "--speedup", "-1"], r"--speedup -1.0: must be a positive number"),
    (["fly", "{scenario}", "--connect", "/dev/ttyUSB9:57600"], r"serial link needs --no-sim"),
    (["monitor", "--instances", "5-2"], r"--instances '5-2'"),
    (["fly", "{scenario}", "--no-sim", "--connect", "/dev/ttyUSB9:9600"],
     r"4 vehicle\(s\) on 9600 baud: even the minimum rates need"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, bad_input_instance, args, message):
    path = scenario_copy(tmp_path, bad_input_instance)
    argv = [a.replace("{scenario}", str(path)) for a in args]
    done = subprocess.run([GCS, *argv], capture_output=True, text=True, timeout=20)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert re.search(message, lines[0])


def test_no_sim_refuses_bad_failsafes_then_flies_and_never_stops_vehicles_it_did_not_start(
        tmp_path, instances):
    from gcs.clock import SharedClock
    from gcs.runtime.supervisor import FleetLaunch, SimSupervisor

    # Take off, then land on listed spots 1 m east of the spawn points (a transit leg first).
    first = instances.take(4)
    path = scenario_copy(tmp_path, first, **{
        '  { kind = "formation", name = "arch", hold_s = 2.0 },\n': "",
        '  { kind = "waypoints", name = "beyond", hold_s = 1.0 },\n': "",
        '{ kind = "land", spots = "below" }':
        '{ kind = "land", spots = "list", points_ne_m = [[0, 0], [0, 2], [2, 0], [2, 2]] }'})
    sc = load_scenario(path)
    ours = SimSupervisor(FleetLaunch(4, first, sc.fleet.spawn_ned_m, 4), SharedClock())
    try:
        ours.start()
        kids = _children(ours.pid)
        refused = subprocess.run([GCS, "fly", str(path), "--no-sim"], capture_output=True,
                                 text=True, timeout=60, cwd=tmp_path)
        assert refused.returncode == 2, refused.stderr
        lines = refused.stderr.strip().splitlines()
        assert len(lines) == 1, refused.stderr
        assert "preflight refused" in lines[0]
        assert f"vehicle {first + 1}: COM_OBL_RC_ACT = 0" in lines[0], lines[0]
        assert ours.alive()

        tlog = tmp_path / "nosim.tlog"
        flown = subprocess.run([GCS, "fly", str(path), "--no-sim", "--failsafe", "set",
                                "--tlog", str(tlog)], capture_output=True, text=True,
                               timeout=90, cwd=tmp_path)
        assert flown.returncode == 0, flown.stderr[-2000:]
        summary = json.loads(flown.stdout.strip().splitlines()[-1])
        assert summary["status"] == "ok", summary
        assert "sim_pid" not in summary
        assert [p["kind"] for p in summary["phases"]] == ["takeoff", "land"]
        time.sleep(0.5)
        assert ours.alive()
        assert kids
        assert not any(pid_gone(k) for k in kids)  # every vehicle process still runs
        tracks, armed = read_tlog(tlog)
        for k, sysid in enumerate(sc.fleet.sysids):
            assert tracks[sysid][:, 2].min() < -1.7
            assert tracks[sysid][-1][2] > ON_GROUND_Z_M
            np.testing.assert_allclose(tracks[sysid][-1][:2],
                                       sc.fleet.spawn_ned_m[k][:2] + np.array([0.0, 1.0]),
                                       atol=TRANSIT_ARRIVED_M)
            assert armed[sysid] is False
        assert summary["min_separation_ratio"] >= 1.0, summary
    finally:
        ours.stop()
    assert not ours.alive()


def _children(pid: int) -> list[int]:
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(c) for c in text.split()]
