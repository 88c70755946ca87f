"""sim-vehicle / sim-fleet option errors (one line, exit 2) and fleet layouts; in-process, < 2 s."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim_vehicle import fleet
from sim_vehicle.cli import fleet_main, vehicle_main


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--count", "2", "--home-ned", "1,2,3"], "--home-ned given 1 times for --count 2"),
    (["--home-ned", "1,x,3"], "--home-ned '1,x,3'"),
    (["--params", "/nonexistent/air.toml"], "/nonexistent/air.toml: cannot read"),
    (["--instance", "70000"], "instance 70000: bind port 100000"),
    (["--gcs", "tcp:somewhere"], "--gcs 'tcp:somewhere'"),
    (["--speedup", "0"], "--speedup = 0.0"),
    (["--origin", "100,0,0"], "--origin = 100.0,0.0,0.0"),
    (["--physics-hz", "100", "--control-hz", "200"], "control_hz = 200.0"),
    (["--epoch", "1e12"], "time.monotonic() reading, not time.time()"),
    (["--nice", "25"], "--nice 25: must be 0..19"),
    (["--nice", "-1"], "--nice -1: must be 0..19"),
])
def test_vehicle_option_errors_are_one_line(argv, fragment, capsys):
    assert vehicle_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sim-vehicle: error: ")
    assert fragment in err
    assert "\n" not in err


def test_fleet_option_errors_are_one_line(capsys, tmp_path):
    assert fleet_main(["--count", "0"]) == 2
    assert "--count 0" in capsys.readouterr().err
    bad = tmp_path / "spawn.csv"
    bad.write_text("north,east,down\n0,0,0\n1,oops,0\n")
    assert fleet_main(["--count", "2", "--layout", f"csv:{bad}"]) == 2
    assert f"{bad}: line 3" in capsys.readouterr().err


def test_layouts():
    grid = fleet.layout(5, "grid", 3.0)
    np.testing.assert_allclose(grid, [[0, 0, 0], [0, 3, 0], [0, 6, 0], [3, 0, 0], [3, 3, 0]])
    np.testing.assert_allclose(fleet.layout(3, "line", 2.0)[:, 1], [0, 2, 4])
    with pytest.raises(fleet.FleetError, match="--layout 'ring'"):
        fleet.layout(3, "ring", 2.0)


def test_csv_layout_and_plan(tmp_path):
    path = tmp_path / "spawn.csv"
    path.write_text("# north, east, down\nnorth,east,down\n0,0,0\n5,5,-1\n9,0,0\n")
    homes = fleet.layout(3, f"csv:{path}", 1.0)
    np.testing.assert_allclose(homes[1], [5, 5, -1])
    with pytest.raises(fleet.FleetError, match="3 spawn points for --count 4"):
        fleet.layout(4, f"csv:{path}", 1.0)
    plans = fleet.plan(3, 2, homes)
    assert [p.instances for p in plans] == [[0, 1], [2]]
    assert fleet.auto_per_process(4, cpus=2) == 1
    assert fleet.auto_per_process(27, cpus=2) == 7



def test_nice_lowers_the_vehicle_process_priority(instances):
    import json
    import os
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle.cli", "--nice", "7", "--instance",
         str(instances.take(1)),
         "--run-for", "20"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready["event"] == "ready"
        assert ready["pid"] == proc.pid
        stat = Path(f"/proc/{proc.pid}/stat").read_text()
        nice = int(stat.rsplit(")", 1)[1].split()[16])  # field 19 of proc(5)
        assert nice == min(19, os.nice(0) + 7)
    finally:
        proc.terminate()
        proc.wait(10)


def test_stats_json_path_names_the_instance(tmp_path, instances):
    import json

    first = instances.take(2)
    assert vehicle_main(["--instance", str(first), "--count", "2", "--run-for", "0.4",
                         "--stats-json", str(tmp_path / "sim-{instance}.json")]) == 0
    report = json.loads((tmp_path / f"sim-{first}.json").read_text())
    assert report["loop"]["vehicles"] == 2
    assert report["loop"]["ticks"] > 0
    assert "behind_p99_s" in report["loop"]
