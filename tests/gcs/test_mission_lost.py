"""A lost vehicle, end to end with real processes (hello4, one vehicle per sim process).

One vehicle process is frozen (SIGSTOP) during the formation leg: it goes silent as a vehicle
whose radio died. The link declares it lost after its liveness timeout (3 s), and

* with ``on_vehicle_lost = "continue"`` (the default) the other three fly the rest of the
  mission and land; the frozen vehicle, continued later, is heard again and is commanded to
  hold, then land; the run ends ``vehicle_lost`` (exit 5) with every figure of the flown record
  (the lost vehicle held at its last position while silent) at ratio ≥ 1;
* with ``"land_all"`` the mission stops and the three others land; status ``vehicle_lost``.

The tlog is read independently (pymavlink) for the landings and disarms.
"""

import json
import os
import re
import signal
import subprocess
import time

import pytest

from gcs.config import load_scenario
from tests.gcs.link_testing import LOSS_REPORTED_WITHIN_S, LOST_AFTER_S
from tests.gcs.test_fly_cli import (
    GCS,
    STDERR_POLL_S,
    StderrLines,
    _children,
    pid_gone,
    read_tlog,
    scenario_copy,
)

pytestmark = pytest.mark.integration


def _fly_and_freeze(tmp_path, first_instance: int, extra_toml: str = "",
                    frozen_s: float = 0.0):
    """hello4, one vehicle per process; one process frozen in the formation leg. The loss is
    reported within the link's timeout + its check period + the stated slack (link_testing)."""
    path = scenario_copy(tmp_path, first_instance)
    if extra_toml:
        text = path.read_text().replace("[mission]\n", f"[mission]\n{extra_toml}\n")
        path.write_text(text)
    tlog = tmp_path / "lost.tlog"
    proc = subprocess.Popen([GCS, "fly", str(path), "--per-process", "1", "--tlog", str(tlog),
                             "--run-dir", str(tmp_path / "run"), "-v"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    stderr = StderrLines(proc)
    frozen = None
    try:
        line = stderr.wait_for(r"simulated fleet up: sim-fleet pid \d+", 30)
        sim_pid = int(re.search(r"pid (\d+)", line).group(1))
        stderr.wait_for(r"phase 1: formation", 60)
        frozen = min(_children(sim_pid))  # one vehicle process of our fleet: it goes silent
        os.kill(frozen, signal.SIGSTOP)
        t_stop = time.monotonic()
        lost_line = stderr.wait_for(r"vehicle \d+ lost \(", LOSS_REPORTED_WITHIN_S)
        assert time.monotonic() - t_stop <= LOSS_REPORTED_WITHIN_S + STDERR_POLL_S
        silent_s = float(re.search(r"lost \((\d+\.\d) s silent\)", lost_line).group(1))
        assert LOST_AFTER_S <= silent_s <= LOSS_REPORTED_WITHIN_S + 0.05  # printed to 0.1 s
        if frozen_s:
            stderr.wait_for(r"phase 2: waypoints", 60)  # the others fly on meanwhile
        os.kill(frozen, signal.SIGCONT)
        frozen = None
        out, _ = proc.communicate(timeout=120)
    finally:
        if frozen is not None and not pid_gone(frozen):
            os.kill(frozen, signal.SIGCONT)  # let it stop normally
        if proc.poll() is None:
            proc.terminate()
            proc.wait(40)
    summary = json.loads(out.strip().splitlines()[-1])
    lost = int(re.search(r"vehicle (\d+) lost", lost_line).group(1))
    return path, tlog, proc.returncode, summary, lost, stderr


def test_a_lost_vehicle_leaves_the_mission_the_others_complete_and_it_lands_when_heard(
        tmp_path, instances):
    path, tlog, rc, summary, lost, stderr = _fly_and_freeze(tmp_path, instances.take(4),
                                                            frozen_s=1.0)
    assert rc == 5, stderr.text()[-2000:]
    assert summary["status"] == "vehicle_lost"
    assert summary["problems"][0].startswith(f"vehicle_lost: vehicle {lost} lost")
    assert list(summary["lost_vehicles"]) == [str(lost)]
    # The mission went on without it: every phase flown, the others landed.
    assert [p["kind"] for p in summary["phases"]] == ["takeoff", "formation", "waypoints",
                                                     "land"]
    assert summary["landed"] is True
    assert summary["recovered"] == {str(lost): "landed"}
    assert pid_gone(summary["sim_pid"])
    flown = summary["flown"]
    assert flown["min_separation_ratio"] >= 1.0, flown
    assert flown["min_contact_ratio"] >= 1.0, flown
    tracks, armed = read_tlog(tlog)
    sysids = list(load_scenario(path).fleet.sysids)
    for s in sysids:  # all four on the ground and disarmed at the end, the lost one too
        assert tracks[s][:, 2].min() < -1.7
        assert tracks[s][-1][2] > -0.15
        assert armed[s] is False
    # The run directory has the same summary (written as each phase ended, and at the end).
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["status"] == "vehicle_lost"
    assert on_disk["phase"] == "done"


def test_land_all_policy_stops_the_mission_and_the_others_land(tmp_path, instances):
    path, tlog, rc, summary, lost, stderr = _fly_and_freeze(
        tmp_path, instances.take(4), extra_toml='on_vehicle_lost = "land_all"')
    assert rc == 5, stderr.text()[-2000:]
    assert summary["status"] == "vehicle_lost"
    assert f"vehicle {lost} lost" in summary["error"]
    assert any(p.startswith("aborted:") for p in summary["problems"])
    assert "waypoints" not in [p["kind"] for p in summary["phases"]]
    tracks, armed = read_tlog(tlog)
    others = [s for s in load_scenario(path).fleet.sysids if s != lost]
    assert len(others) == 3
    for s in others:  # the rest of the fleet landed and disarmed
        assert tracks[s][:, 2].min() < -1.7
        assert tracks[s][-1][2] > -0.15
        assert armed[s] is False
