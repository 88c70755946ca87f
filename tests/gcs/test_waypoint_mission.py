"""WaypointMission (the ``--planner straight`` runner): its leg check and targets, refusal
before anything is sent, the WaitTimeout / MissionError / LandingError paths, and hello4 flown
end to end by ``gcs fly --planner straight`` with real sim-vehicle processes, checked from the
tlog.

Oracles are written here from the spec (docs/scenarios.md): two vehicles are separated when
``max(d_h / horizontal_m, |d_z| / vertical_m) ≥ 1``; straight legs in step move every vehicle
by the same fraction σ of its own leg, so a pair's offset is linear in σ.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from link_testing import RawPeer, run

from gcs.config import load_scenario
from gcs.errors import UserError
from gcs.link import GroundLink, LinkConfig, WaitTimeout
from gcs.link.mavlink_env import mavlink, mavutil
from gcs.runtime import operator as operator_mod
from gcs.runtime.operator import LandingError, plan_landing_spots
from gcs.runtime.waypoints import MissionError, WaypointMission
from tests.gcs.test_fly_cli import SLOT_TOL_M, check_hello4_flown, pid_gone, scenario_copy

ROOT = Path(__file__).resolve().parents[2]
GCS = str(Path(sys.executable).with_name("gcs"))
HELLO4 = ROOT / "scenarios" / "hello4.toml"
BEYOND_NEH = [[12.0, -1.0, 3.0], [12.0, 1.0, 3.0], [14.0, -1.0, 3.0], [14.0, 1.0, 3.0]]
BEYOND_TOML = ("positions_neh_m = [\n  [12.0, -1.0, 3.0],\n  [12.0, 1.0, 3.0],\n"
               "  [14.0, -1.0, 3.0],\n  [14.0, 1.0, 3.0],\n]")


def ratio(a: np.ndarray, b: np.ndarray, h_m: float, v_m: float) -> float:
    """The spec's normalised separation of two points (NED)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    return max(float(np.hypot(d[0], d[1])) / h_m, abs(float(d[2])) / v_m)


def leg_min_ratio(starts: list, goals: list, h_m: float, v_m: float, n: int = 2001) -> float:
    """Smallest pairwise ratio along straight legs in step (σ sampled finely)."""
    sigma = np.linspace(0.0, 1.0, n)[:, None]
    worst = np.inf
    for i, j in itertools.combinations(range(len(starts)), 2):
        d0 = np.asarray(starts[i], float) - np.asarray(starts[j], float)
        d1 = np.asarray(goals[i], float) - np.asarray(goals[j], float)
        d = d0 + sigma * (d1 - d0)
        r = np.maximum(np.hypot(d[:, 0], d[:, 1]) / h_m, np.abs(d[:, 2]) / v_m)
        worst = min(worst, float(r.min()))
    return worst


def neh_to_ned(p) -> np.ndarray:
    return np.array([p[0], p[1], -p[2]], float)


def mission_for(path: Path, sysids: list[int] | None = None) -> WaypointMission:
    sc = load_scenario(path)
    return WaypointMission(None, sc, sysids or list(sc.fleet.sysids))  # check() needs no link


def hello4_with(tmp_path: Path, beyond_neh: list[list[float]], name: str = "h.toml") -> Path:
    text = HELLO4.read_text()
    assert BEYOND_TOML in text
    rows = ",\n".join(f"  [{n!r}, {e!r}, {h!r}]" for n, e, h in beyond_neh)
    text = text.replace(BEYOND_TOML, f"positions_neh_m = [\n{rows},\n]")
    path = tmp_path / name
    path.write_text(text)
    (tmp_path / "patterns").mkdir(exist_ok=True)
    for f in (ROOT / "scenarios" / "patterns").iterdir():
        (tmp_path / "patterns" / f.name).write_bytes(f.read_bytes())
    return path


# ------------------------------------------------------------------ targets and check
def test_targets_map_vehicle_k_to_point_k_and_other_phases_to_none():
    sc = load_scenario(HELLO4)
    sysids = [7, 3, 5, 9]  # any order: sysids[k] is vehicle k
    m = WaypointMission(None, sc, sysids)
    phases = sc.mission.phases
    assert [p.kind.value for p in phases] == ["takeoff", "formation", "waypoints", "land"]
    assert m.targets(phases[0]) is None
    assert m.targets(phases[3]) is None
    beyond = m.targets(phases[2])
    assert list(beyond) == sysids
    for k, s in enumerate(sysids):
        np.testing.assert_array_equal(beyond[s], neh_to_ned(BEYOND_NEH[k]))
    arch = m.targets(phases[1])
    slots = sc.formation("arch").slots_ned_m
    assert all(np.array_equal(arch[s], slots[k]) for k, s in enumerate(sysids))


def test_targets_with_more_vehicles_than_points_is_a_mission_error():
    m = mission_for(HELLO4, [1, 2, 3, 4, 5])
    with pytest.raises(MissionError, match=r"hello4\.toml: 'beyond' has 4 points for 5 vehicles"):
        m.targets(m.scenario.mission.phases[2])


def test_hello4_legs_are_accepted_and_really_separated():
    m = mission_for(HELLO4)
    m.check()  # no MissionError
    sc = m.scenario
    sep = sc.separation
    takeoff = [np.asarray(p, float) for p in sc.mission.phases[0].targets_ned_m]
    arch = list(sc.formation("arch").slots_ned_m)
    beyond = [neh_to_ned(p) for p in BEYOND_NEH]
    for a, b in ((takeoff, arch), (arch, beyond)):
        assert leg_min_ratio(a, b, sep.horizontal_m, sep.vertical_m) >= 1.0


def test_crossing_legs_are_refused_naming_file_phase_and_pair(tmp_path):
    # Vehicles 0 and 3 swap ends: their straight legs cross in the middle.
    swapped = [BEYOND_NEH[3], BEYOND_NEH[1], BEYOND_NEH[2], BEYOND_NEH[0]]
    path = hello4_with(tmp_path, swapped)
    m = mission_for(path)
    sc = m.scenario
    arch = list(sc.formation("arch").slots_ned_m)
    assert leg_min_ratio(arch, [neh_to_ned(p) for p in swapped], sc.separation.horizontal_m,
                         sc.separation.vertical_m) < 1.0  # the oracle agrees it is unsafe
    with pytest.raises(MissionError) as info:
        m.check()
    text = str(info.value)
    assert text.startswith(f"{path}: mission.phases[2] (waypoints) 'beyond': the straight leg")
    assert "separation ratio" in text
    assert "needs the planners" in text
    assert "\n" not in text


@settings(max_examples=24, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(range(4)))
def test_check_refuses_exactly_the_unseparated_permutations(tmp_path_factory, order):
    """Every assignment of the "beyond" points: check() refuses for separation exactly when
    the independent oracle finds a pair below ratio 1 (a 2 % band around 1 is skipped: the
    checker samples 101 points per leg)."""
    tmp = tmp_path_factory.mktemp("perm")
    beyond = [BEYOND_NEH[k] for k in order]
    path = hello4_with(tmp, beyond)
    m = mission_for(path)
    sep = m.scenario.separation
    arch = list(m.scenario.formation("arch").slots_ned_m)
    truth = leg_min_ratio(arch, [neh_to_ned(p) for p in beyond], sep.horizontal_m,
                          sep.vertical_m)
    assume(abs(truth - 1.0) > 0.02)
    try:
        m.check()
        refused = ""
    except MissionError as exc:
        refused = str(exc)
    if truth < 1.0:
        assert "separation ratio" in refused, (order, truth)
    else:
        assert "separation ratio" not in refused, (order, truth, refused)


def test_a_leg_into_an_obstacle_is_refused(tmp_path):
    # The pole stands at N 5, E 4 (radius 0.4, taller than the ceiling): vehicle 1's leg from
    # its arch slot (N 6, E 1.5) to N 4, E 6.5 has its midpoint on the pole's axis.
    beyond = [list(p) for p in BEYOND_NEH]
    beyond[1] = [4.0, 6.5, 3.0]
    sc = load_scenario(HELLO4)
    mid = (sc.formation("arch").slots_ned_m[1][:2] + np.array([4.0, 6.5])) / 2
    np.testing.assert_allclose(mid, [5.0, 4.0])
    path = hello4_with(tmp_path, beyond)
    with pytest.raises(MissionError, match=r"mission\.phases\[2\] \(waypoints\) 'beyond': .*"
                                           r"of an obstacle or bound"):
        mission_for(path).check()


def test_a_formation_before_any_takeoff_is_refused_by_the_loader(tmp_path):
    """WaypointMission.check() also refuses it ("no takeoff before it"), but the loader stops
    such a scenario first, naming the phase: that is what a user sees."""
    text = HELLO4.read_text()
    old = '  { kind = "takeoff", height_m = 2.0, hold_s = 1.0 },\n'
    assert old in text
    path = hello4_with(tmp_path, BEYOND_NEH)
    path.write_text(text.replace(old, ""))
    with pytest.raises(UserError, match=r'mission\.phases\[0\]\.kind = "formation": the fleet '
                                        r"is on the ground here: add a takeoff phase before"):
        load_scenario(path)


def test_run_refuses_before_anything_is_sent(tmp_path):
    """An unsafe mission raises MissionError from run() and no command reaches the vehicle."""
    swapped = [BEYOND_NEH[3], BEYOND_NEH[1], BEYOND_NEH[2], BEYOND_NEH[0]]
    sc = load_scenario(hello4_with(tmp_path, swapped))

    async def scenario():
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",)))
        await link.start()
        peers = [RawPeer(s) for s in sc.fleet.sysids]
        to = link.network.transports[0].local_address
        try:
            for p in peers:
                p.heartbeat(to)
            await link.wait_for_vehicles(sysids=list(sc.fleet.sysids), timeout_s=5)
            with pytest.raises(MissionError):
                await WaypointMission(link, sc, list(sc.fleet.sysids)).run()
            await asyncio.sleep(0.3)
            sent = [m.get_type() for p in peers for m in p.drain()]
        finally:
            await link.close()
            for p in peers:
                p.close()
        return sent

    sent = run(scenario())
    assert "COMMAND_LONG" not in sent
    assert "SET_POSITION_TARGET_LOCAL_NED" not in sent


# ------------------------------------------------------------------ WaitTimeout, LandingError
def test_wait_timeouts_name_the_vehicle_the_condition_and_the_wait():
    async def scenario():
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",)))
        await link.start()
        peer = RawPeer(1)
        to = link.network.transports[0].local_address
        loop = asyncio.get_running_loop()

        async def telemetry():
            while True:
                peer.heartbeat(to)
                peer.send(mavlink.MAVLink_local_position_ned_message(0, 1, 2, -3, 0, 0, 0), to)
                await asyncio.sleep(0.05)

        task = asyncio.create_task(telemetry())
        try:
            with pytest.raises(WaitTimeout, match=r"waited 0\.3 s for \[1, 2\]; heard \[1\]"):
                await link.wait_for_vehicles(sysids=[1, 2], timeout_s=0.3)
            await link.vehicle(1).wait_for(lambda t: t.has_position, 5, "a position")
            t0 = loop.time()
            with pytest.raises(WaitTimeout, match=r"vehicle 1: climbed not met within 0\.4 s"):
                await link.vehicle(1).wait_for(lambda t: t.pos_ned_m[2] < -5.0, 0.4, "climbed")
            waited = loop.time() - t0
            result = await link.fleet([1]).wait_for(lambda t: t.pos_ned_m[2] < -5.0, 0.2,
                                                    "climbed")
            assert not result.ok
            with pytest.raises(WaitTimeout):
                result.raise_first()
            ok = await link.fleet([1]).wait_for(lambda t: t.pos_ned_m[2] < -2.0, 1.0, "up")
            assert ok.ok
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await link.close()
            peer.close()
        return waited

    waited = run(scenario())
    assert 0.4 <= waited < 1.0  # not before the timeout; the upper bound only catches a hang


def test_no_free_landing_spot_is_a_landing_error(monkeypatch):
    sc = load_scenario(HELLO4)
    monkeypatch.setattr(operator_mod, "MAX_RINGS", 1)  # capacity: the spot and one ring of 6
    gap = sc.separation.horizontal_m + operator_mod.SPOT_MARGIN_M
    # Seven fit: the centre and six on the ring, one gap apart (a hexagon).
    spots = plan_landing_spots(np.zeros((7, 3)), sc.separation)
    for a, b in itertools.combinations(spots, 2):
        assert np.hypot(*(a[:2] - b[:2])) >= gap
    # Eight never do: a disc of radius gap holds at most 7 points gap apart.
    with pytest.raises(LandingError, match=rf"no free landing spot within {gap:.1f} m") as info:
        plan_landing_spots(np.zeros((8, 3)), sc.separation)
    assert isinstance(info.value, UserError)  # gcs fly: one line, not a traceback


# ------------------------------------------------------------------ end to end
def read_tlog_timed(path: Path) -> dict[int, np.ndarray]:
    """Per sysid: (N, 4) rows of (tlog time s, north, east, down) from LOCAL_POSITION_NED."""
    reader = mavutil.mavlink_connection(str(path))
    rows: dict[int, list] = {}
    while (m := reader.recv_match(type="LOCAL_POSITION_NED")) is not None:
        rows.setdefault(m.get_srcSystem(), []).append((m._timestamp, m.x, m.y, m.z))
    return {s: np.array(r) for s, r in rows.items()}


def flown_min_ratio(tracks: dict[int, np.ndarray], h_m: float, v_m: float,
                    step_s: float = 0.02) -> float:
    """Smallest pairwise ratio over the common time span, each track linearly interpolated
    (30 Hz samples; the interpolation error is below a_max·dt²/8 = 2·0.033²/8 ≈ 0.3 mm)."""
    t0 = max(t[0, 0] for t in tracks.values())
    t1 = min(t[-1, 0] for t in tracks.values())
    grid = np.arange(t0, t1, step_s)
    pos = {s: np.column_stack([np.interp(grid, t[:, 0], t[:, k]) for k in (1, 2, 3)])
           for s, t in tracks.items()}
    worst = np.inf
    for a, b in itertools.combinations(sorted(pos), 2):
        d = pos[a] - pos[b]
        r = np.maximum(np.hypot(d[:, 0], d[:, 1]) / h_m, np.abs(d[:, 2]) / v_m)
        worst = min(worst, float(r.min()))
    return worst


@pytest.mark.integration
def test_fly_hello4_straight_end_to_end(tmp_path, instances):
    path = scenario_copy(tmp_path, instances.take(4))
    tlog = tmp_path / "straight.tlog"
    done = subprocess.run([GCS, "fly", str(path), "--planner", "straight", "--tlog", str(tlog)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["status"] == "ok"
    assert summary["landed"] is True
    assert [p["kind"] for p in summary["phases"]] == ["takeoff", "formation", "waypoints", "land"]
    assert summary["setpoints_refused"] == 0
    assert pid_gone(summary["sim_pid"])
    sc, _ = check_hello4_flown(path, tlog, SLOT_TOL_M)  # slots, waypoints, landed, disarmed
    tracks = read_tlog_timed(tlog)
    sep = sc.separation
    flown = flown_min_ratio(tracks, sep.horizontal_m, sep.vertical_m)
    assert flown >= 1.0, flown
    # The summary's own figure agrees with the tlog's to the interpolation step.
    assert summary["min_separation_ratio"] == pytest.approx(flown, abs=0.02)
