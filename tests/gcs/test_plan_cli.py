"""`gcs plan`: JSON + PNG output, content checked against the scenario; bad input → exit 2.

Runs the CLI in-process (gcs.cli.main). Budget: about 4 s.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from gcs.cli import main
from gcs.model.geometry import Cylinder, segment_min_distance

SCENARIO = """
[scenario]
name = "plan_cli"
version = 1

[fleet]
count = 2

[fleet.spawn]
layout = "grid"
rows = 1
cols = 2
spacing_m = 2.0
origin_ne_m = [0.0, -1.0]

[world]
north_m = [-2.0, 10.0]
east_m = [-4.0, 4.0]
ceiling_m = 4.0

[[obstacles.cylinders]]
name = "tree"
centre_ne_m = [4.0, 0.0]
radius_m = 0.4
height_m = 6.0

[planning]
seed = 3
margin_m = 0.15

[[waypoints]]
name = "far"
positions_neh_m = [[8.0, -1.0, 2.0], [8.0, 1.0, 2.0]]

[mission]
phases = [
  { kind = "takeoff", height_m = 2.0 },
  { kind = "waypoints", name = "far" },
  { kind = "land", spots = "below" },
]
"""
CLEARANCE_M = 0.25 + 0.15  # default vehicle radius + margin_m
TREE = Cylinder(np.array([4.0, 0.0]), 0.4, z_top_ned_m=-6.0)


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    return path


@pytest.mark.parametrize("planner", ["mrrt", "astar-smooth"])
def test_plan_writes_json_and_png_for_a_vehicle(scenario, tmp_path, planner, capsys):
    out = tmp_path / "out"
    rc = main(["plan", str(scenario), "--planner", planner, "--vehicle", "1", "--out",
               str(out)])
    assert rc == 0
    doc = json.loads((out / "plan.json").read_text())
    png = (out / "plan.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(png) > 10_000
    assert doc["status"] == "exact"
    assert doc["planner"] == planner
    # Vehicle 1 spawns at (0, 1), takes off to 2 m and flies to waypoint row 1.
    np.testing.assert_allclose(doc["start_ned_m"], [0.0, 1.0, -2.0])
    np.testing.assert_allclose(doc["goal_ned_m"], [8.0, 1.0, -2.0])
    path = np.array(doc["path_ned_m"])
    np.testing.assert_allclose(path[0], doc["start_ned_m"])
    np.testing.assert_allclose(path[-1], doc["goal_ned_m"])
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert doc["cost_m"] == pytest.approx(length)
    assert doc["straight_line_m"] == pytest.approx(8.0)
    assert doc["cost_m"] >= 8.0
    assert doc["clearance_m"] == pytest.approx(CLEARANCE_M)
    for a, b in itertools.pairwise(path):
        assert segment_min_distance(TREE, a, b, tol_m=1e-3) >= CLEARANCE_M - 1e-3
    assert doc["stats"]["time_s"] > 0
    if planner == "mrrt":
        assert doc["seed"] == 3
        assert doc["stats"]["iterations"] == doc["params"]["iterations"] == 500
    assert "exact" in capsys.readouterr().out


def test_plan_is_reproducible_with_explicit_points(scenario, tmp_path):
    args = ["plan", str(scenario), "--planner", "rrt", "--start", "0,0,-1.5", "--goal",
            "8,0,-1.5", "--iterations", "200", "--seed", "5"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "plan.json").read_text())
    b = json.loads((tmp_path / "b" / "plan.json").read_text())
    assert a["path_ned_m"] == b["path_ned_m"]
    assert a["params"]["iterations"] == 200


@pytest.mark.parametrize(("argv", "needle"), [
    (["--start", "1,2", "--goal", "8,0,-1.5"], "--start: expected N,E,D"),
    (["--start", "0,0,-1.5", "--goal", "8,0,nan"], "--goal: expected N,E,D"),
    (["--start", "4,0,-1.5", "--goal", "8,0,-1.5"], "start [4.0, 0.0, -1.5] is inside"),
    (["--start", "0,0,-1.5", "--goal", "30,0,-1.5"], "goal [30.0, 0.0, -1.5] is outside"),
    (["--vehicle", "7"], "--vehicle: 7 is not a vehicle"),
    (["--start", "0,0,-1.5"], "give --start N,E,D and --goal N,E,D"),
])
def test_bad_input_is_one_line_and_exit_2(scenario, tmp_path, argv, needle, capsys):
    rc = main(["plan", str(scenario), "--planner", "rrt", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err
    assert err.count("\n") == 1
    assert not (tmp_path / "o" / "plan.json").exists()


def test_missing_scenario_file_is_exit_2(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    rc = main(["plan", str(missing), "--vehicle", "0", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert str(missing) in err
    assert "cannot read" in err


def test_no_path_within_budget_writes_json_and_exits_1(scenario, tmp_path):
    out = tmp_path / "o"
    rc = main(["plan", str(scenario), "--planner", "mrrt", "--start", "0,0,-1.5", "--goal",
               "8,0,-1.5", "--iterations", "3", "--out", str(out)])
    assert rc == 1
    doc = json.loads((out / "plan.json").read_text())
    assert doc["status"] == "timeout"
    assert doc["cost_m"] is None
    assert doc["path_ned_m"] == []


def test_plan_without_a_query_plans_the_whole_mission(tmp_path, capsys):
    """`gcs plan SCENARIO --out DIR` = the multi-UAV mission plan (issue 5's command)."""
    from pathlib import Path

    hello4 = Path(__file__).parents[2] / "scenarios" / "hello4.toml"
    rc = main(["plan", str(hello4), "--out", str(tmp_path)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "verified"
    assert summary["verification"]["conflicts"] == 0
    assert len(json.loads((tmp_path / "plans.json").read_text())["vehicles"]) == 4
    assert json.loads((tmp_path / "verification.json").read_text())["chosen"]["ok"] is True
    assert (tmp_path / "mission.png").exists()
    assert not (tmp_path / "plan.json").exists()


def test_single_vehicle_options_without_a_query_are_refused(scenario, tmp_path, capsys):
    rc = main(["plan", str(scenario), "--planner", "astar", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--planner applies to one vehicle's plan" in err
