"""A ground station killed mid-mission: the simulated vehicles run their own failsafes.

``gcs fly hello4`` (real processes: ground station, sim-fleet, vehicle processes, workers) is
SIGKILLed once the fleet flies towards the arch in Offboard. A passive listener then binds the
ground station's ports (the vehicles keep sending to them; it never sends anything, so no GCS
heartbeat reaches them) and measures, per vehicle, from its HEARTBEATs and LOCAL_POSITION_NED:

- Offboard → Hold (COM_OBL_RC_ACT 5, set by preflight) after COM_OF_LOSS_T, then Hold → Land
  (NAV_DLL_ACT 3) after COM_DL_LOSS_T without a GCS heartbeat, then disarmed on the ground;
- disarmed within COM_OF_LOSS_T + COM_DL_LOSS_T + its landing time of the kill, where the
  landing time is h / MPC_LAND_SPEED (h its greatest height after the kill; hello4 flies below
  MPC_LAND_ALT2 = 5 m, where Land descends at MPC_LAND_SPEED) + COM_DISARM_LAND + 1 s for
  the HEARTBEAT period (the disarm is seen at the next 1 Hz HEARTBEAT) + 1 s for touchdown
  (the descent starts from the Hold's rest and the land detector needs the vehicle still;
  measured 0.3-0.6 s in this test's runs);
- no contact: the pairwise contact ratio max(d_h / (2 vehicle_radius), |dz| / vertical) ≥ 1 on
  the listener's positions, aligned on their shared time base (time_boot_ms is the fleet's
  simulated time);
- sim-fleet then exits by itself (ORPHAN_AFTER_WALL_S without a GCS heartbeat, every vehicle
  disarmed for 2 s), within 5 s of the last disarm.
Simulated time = wall time here (speedup 1). Budget ~60 s."""

import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.config import load_scenario
from gcs.link.mavlink_env import mavlink
from gcs.runtime.supervisor import ORPHAN_AFTER_WALL_S
from tests.gcs.test_fly_cli import StderrLines, pid_gone, scenario_copy

pytestmark = pytest.mark.integration

GCS = str(Path(sys.executable).with_name("gcs"))
COM_OF_LOSS_T_S = 1.0  # the sim's default, within the preflight policy (not changed)
COM_DL_LOSS_T_S = 10.0
MPC_LAND_SPEED_M_S = 0.7
COM_DISARM_LAND_S = 2.0
HEARTBEAT_PERIOD_S = 1.0
# A mode change is seen at the next 1 Hz HEARTBEAT, which a late vehicle tick can delay: 0.5 s
# covers the tick stalls of a loaded 2-core box (late-tick p99 13-56 ms in docs/sim_vehicle.md;
# measured here: Hold seen 1.91-1.92 s and Land 9.93 s after the kill, load ~7).
LATE_TICK_S = 0.5
TOUCHDOWN_SLACK_S = 1.0
FLEET_EXIT_S = 5.0
GCS_GONE_S = 5.0  # the killed ground station is reaped (SIGKILL within 1 ms by
# PR_SET_PDEATHSIG; its threads' exit and the reaping took up to ~1.5 s)
# PX4 custom_mode = main << 16 | sub << 24 (px4_custom_mode.h)
OFFBOARD = 6 << 16
HOLD = (4 << 16) | (3 << 24)
LAND = (4 << 16) | (6 << 24)


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = [int(c) for c in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
        except OSError:
            continue
        out += kids
        todo += kids
    return out


class Listener:
    """Passive: one socket per ground-station port, pymavlink parsing, nothing ever sent."""

    def __init__(self, ports: list[int]) -> None:
        self.sel = selectors.DefaultSelector()
        self.socks = []
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", port))
            s.setblocking(False)
            self.sel.register(s, selectors.EVENT_READ, mavlink.MAVLink(None))
            self.socks.append(s)
        self.heartbeats: dict[int, list[tuple[float, int, bool]]] = {}  # wall, mode, armed
        self.positions: dict[int, list[tuple[float, float, float, float]]] = {}  # t_sim, NED

    def poll(self, timeout_s: float) -> None:
        for key, _ in self.sel.select(timeout_s):
            try:
                data = key.fileobj.recv(65535)
            except OSError:
                continue
            now = time.monotonic()
            for msg in key.data.parse_buffer(data) or []:
                s = msg.get_srcSystem()
                if msg.get_type() == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS:
                    armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.heartbeats.setdefault(s, []).append((now, msg.custom_mode, armed))
                elif msg.get_type() == "LOCAL_POSITION_NED":
                    self.positions.setdefault(s, []).append(
                        (msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))

    def disarmed_at(self, sysid: int) -> float | None:
        for t, _, armed in self.heartbeats.get(sysid, []):
            if not armed:
                return t
        return None

    def first_mode_at(self, sysid: int, mode: int) -> float | None:
        return next((t for t, m, _ in self.heartbeats.get(sysid, []) if m == mode), None)

    def close(self) -> None:
        for s in self.socks:
            s.close()
        self.sel.close()


def contact_ratio(positions: dict[int, list], radius_m: float, vertical_m: float) -> float:
    """Smallest pairwise max(d_h / 2r, |dz| / vertical) on a common 20 Hz grid of simulated
    time, each track linearly interpolated (written here, independent of gcs.workers.report)."""
    tracks = {s: np.array(p) for s, p in positions.items()}
    t0 = max(tr[0, 0] for tr in tracks.values())
    t1 = min(tr[-1, 0] for tr in tracks.values())
    grid = np.arange(t0, t1, 0.05)
    at = {s: np.stack([np.interp(grid, tr[:, 0], tr[:, k]) for k in (1, 2, 3)], axis=1)
          for s, tr in tracks.items()}
    worst = np.inf
    ids = sorted(at)
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            d = at[ids[a]] - at[ids[b]]
            ratio = np.maximum(np.hypot(d[:, 0], d[:, 1]) / (2 * radius_m),
                               np.abs(d[:, 2]) / vertical_m)
            worst = min(worst, float(ratio.min()))
    return worst


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killed_ground_station_vehicles_hold_then_land_and_disarm_without_contact(tmp_path,
                                                                                   instances):
    first = instances.take(4)  # this run's own ports (per_vehicle scheme, instances >= 10)
    path = scenario_copy(tmp_path, first)
    sc = load_scenario(path)
    sysids = list(sc.fleet.sysids)
    ports = [20000 + first + k for k in range(len(sysids))]  # the GCS's (docs/sim_vehicle.md)
    proc = subprocess.Popen([GCS, "fly", str(path), "-v"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    stderr = StderrLines(proc)
    sim_pid, others, listener = None, [], None
    try:
        line = stderr.wait_for(r"simulated fleet up: sim-fleet pid \d+", 30)
        sim_pid = int(re.search(r"pid (\d+)", line).group(1))
        vehicle_pids = _descendants(sim_pid)
        assert vehicle_pids
        stderr.wait_for(r"phase 1: formation", 40)
        time.sleep(1.0)  # mid-leg towards the arch, in Offboard
        others = [p for p in _descendants(proc.pid) if p != sim_pid and p not in vehicle_pids]
        station = [int(c) for c in  # the launcher's child: the ground station that binds
                   Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
                   if int(c) != sim_pid]
        proc.kill()  # no chance to clean up
        t_kill = time.monotonic()
        proc.wait(10)
        # `gcs fly` is a launcher; the ground station is its child in a session of its own,
        # killed by the kernel when the launcher dies (gcs/runtime/session.py). Its ports are
        # free once it has exited and been reaped (its workers hold none).
        gone_by = time.monotonic() + GCS_GONE_S
        while not all(pid_gone(p) for p in station):
            assert time.monotonic() < gone_by, "the ground station outlived its launcher"
            time.sleep(0.02)
        listener = Listener(ports)
        t_listen = time.monotonic()
        deadline = t_kill + COM_OF_LOSS_T_S + COM_DL_LOSS_T_S + 30.0
        while not all(listener.disarmed_at(s) for s in sysids):
            assert time.monotonic() < deadline, f"not all disarmed: {listener.heartbeats}"
            listener.poll(0.1)
        t_all_disarmed = max(listener.disarmed_at(s) for s in sysids)
        exit_by = max(t_all_disarmed, t_kill + ORPHAN_AFTER_WALL_S) + FLEET_EXIT_S
        while not pid_gone(sim_pid):
            assert time.monotonic() < exit_by, "sim-fleet did not exit by itself"
            listener.poll(0.1)
        t_fleet_exit = time.monotonic()
        assert all(pid_gone(p) for p in vehicle_pids)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if sim_pid is not None and not pid_gone(sim_pid):
            os.kill(sim_pid, signal.SIGTERM)  # the fleet our gcs fly started (it stops its own)
        for p in others:  # workers of the killed ground station, should any be left
            if not pid_gone(p):
                os.kill(p, signal.SIGTERM)
        if listener is not None:
            listener.close()

    figures = {}
    for s in sysids:
        beats = listener.heartbeats[s]
        heights = [-z for _, _, _, z in listener.positions[s]]
        t_hold, t_land = listener.first_mode_at(s, HOLD), listener.first_mode_at(s, LAND)
        t_disarm = listener.disarmed_at(s)
        assert t_hold is not None, beats
        assert t_land is not None, beats
        # Offboard loss: Hold after COM_OF_LOSS_T, seen at the next HEARTBEAT the listener can
        # hear: it binds the ground station's ports only once the killed process has let
        # them go (its exit took up to ~1.5 s: zenoh's threads), and heartbeats sent before
        # that are lost to it.
        assert t_hold - max(t_kill + COM_OF_LOSS_T_S, t_listen) <= (HEARTBEAT_PERIOD_S
                                                                     + LATE_TICK_S)
        before = [m for t, m, _ in beats if t < t_kill + COM_OF_LOSS_T_S - LATE_TICK_S]
        assert HOLD not in before, beats  # and not before COM_OF_LOSS_T
        # Link loss: Land after COM_DL_LOSS_T of no GCS heartbeat (the last one came at most
        # a heartbeat period before the kill), not earlier; Hold until then.
        assert t_land - t_kill >= COM_DL_LOSS_T_S - HEARTBEAT_PERIOD_S
        assert t_land - t_kill <= COM_DL_LOSS_T_S + HEARTBEAT_PERIOD_S + LATE_TICK_S
        between = [m for t, m, _ in beats if t_hold <= t < t_land]
        assert set(between) == {HOLD}, between
        assert not any(m == OFFBOARD for t, m, armed in beats if t >= t_hold and armed)
        landing_s = max(heights) / MPC_LAND_SPEED_M_S + COM_DISARM_LAND_S
        bound = (COM_OF_LOSS_T_S + COM_DL_LOSS_T_S + landing_s + HEARTBEAT_PERIOD_S
                 + TOUCHDOWN_SLACK_S)
        assert t_disarm - t_kill <= bound, (s, t_disarm - t_kill, bound)
        assert heights[-1] < 0.15  # on the ground
        figures[s] = (round(t_hold - t_kill, 2), round(t_land - t_kill, 2),
                      round(t_disarm - t_kill, 2), round(bound, 2))
    ratio = contact_ratio(listener.positions, sc.separation.vehicle_radius_m,
                          sc.separation.vertical_m)
    print(f"hold/land/disarm after kill, bound [s]: {figures}; contact ratio {ratio:.2f}; "
          f"sim-fleet gone {t_fleet_exit - t_all_disarmed:.2f} s after the last disarm")
    assert ratio >= 1.0
