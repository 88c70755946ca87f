"""Every validation rule of the scenario loader, with a failing example (budget < 3 s).

Each bad scenario is written to tmp_path from a small valid document; the error must name the
file, the dotted field path and the offending value, on one line.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from gcs.config import ScenarioError, load_scenario
from gcs.config.toml_out import dumps
from gcs.errors import UserError

PATTERN4 = "# square\nx_m,z_m\n-1,3\n1,3\n-1,5\n1,5\n"

BASE: dict = {
    "scenario": {"name": "tiny", "version": 1},
    "fleet": {
        "count": 4,
        "spawn": {"layout": "grid", "rows": 2, "cols": 2, "spacing_m": 2.0,
                  "origin_ne_m": [0.0, -1.0]},
    },
    "world": {"north_m": [-5.0, 30.0], "east_m": [-10.0, 10.0], "ceiling_m": 10.0},
    "obstacles": {
        "boxes": [{"north_m": [20.0, 22.0], "east_m": [-2.0, 2.0], "height_m": [0.0, 3.0]}],
        "cylinders": [{"centre_ne_m": [10.0, 6.0 + k], "radius_m": 0.3, "height_m": 12.0}
                      for k in range(4)],
        "spheres": [{"centre_neh_m": [15.0, -6.0, 4.0], "radius_m": 1.0}],
    },
    "moving_obstacles": [{"name": "ball", "shape": "sphere", "radius_m": 0.5,
                          "waypoints_neh_m": [[12.0, -8.0, 6.0], [12.0, 8.0, 6.0]],
                          "speed_m_s": 1.0}],
    "formations": [{"name": "sq", "pattern": "sq.csv", "x_axis": "+E",
                    "origin_neh_m": [6.0, 0.0, 0.0]}],
    "waypoints": [{"name": "wp", "positions_neh_m": [[8.0, -1.0, 3.0], [8.0, 1.0, 3.0],
                                                     [9.0, -1.0, 5.0], [9.0, 1.0, 5.0]]}],
    "mission": {"phases": [{"kind": "takeoff", "height_m": 2.0},
                           {"kind": "formation", "name": "sq", "hold_s": 1.0},
                           {"kind": "waypoints", "name": "wp"},
                           {"kind": "land"}]},
}


def write(tmp_path: Path, doc: dict, pattern: str = PATTERN4) -> Path:
    (tmp_path / "sq.csv").write_text(pattern)
    path = tmp_path / "bad.toml"
    path.write_text(dumps(doc))
    return path


def doc_with(**changes) -> dict:
    """A copy of BASE with dotted-path changes; the value ``DELETE`` removes the key."""
    doc = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        node = doc
        for p in parents:
            node = node[int(p)] if p.isdigit() else node[p]
        key = int(last) if last.isdigit() else last
        if value is DELETE:
            del node[key]
        else:
            node[key] = value
    return doc


DELETE = object()


def error_of(tmp_path: Path, doc: dict, pattern: str = PATTERN4) -> ScenarioError:
    path = write(tmp_path, doc, pattern)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    text = str(err)
    assert text.startswith(f"{path}: ")
    assert "\n" not in text
    assert "Traceback" not in text
    return err


def assert_names(err: ScenarioError, field: str, value: str | None = None) -> None:
    text = str(err)
    assert field in text, text
    if value is not None:
        assert value in text, text
    assert any(i.path == field or i.path.startswith(field) for i in err.issues), err.issues


def test_base_document_is_valid(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    assert s.fleet.count == 4
    np.testing.assert_array_equal(s.formation("sq").slots_ned_m[0], [6, -1, -3])


def test_scenario_error_is_a_user_error():
    assert issubclass(ScenarioError, UserError)


# --- stage 1: syntax and schema -------------------------------------------------------------

@pytest.mark.parametrize(("changes", "field", "value", "reason"), [
    ({"fleet__count": "four"}, "fleet.count", '"four"', "expected an integer"),
    ({"fleet__count": True}, "fleet.count", "true", "expected an integer"),
    ({"fleet__count": 0}, "fleet.count", "0", "≥ 1"),
    ({"obstacles__cylinders__3__radius_m": -0.5}, "obstacles.cylinders[3].radius_m", "-0.5",
     "> 0"),
    ({"obstacles__spheres__0__radius_m": float("nan")}, "obstacles.spheres[0].radius_m", "nan",
     "finite"),
    ({"planning": {"planner": "dijkstra"}}, "planning.planner", '"dijkstra"', "one of"),
    ({"planning": {"voxel_m": 0.6}}, "planning.voxel_m", "0.6", "≤ 0.5"),
    ({"scenario__version": 2}, "scenario.version", "2", "≤ 1"),
    ({"clock": {"speedup": 1000.0}}, "clock.speedup", "1000.0", "≤ 100"),
    ({"fleet__spawn__origin_ne_m": [1.0, 2.0, 3.0]}, "fleet.spawn.origin_ne_m", "[1.0, 2.0, 3.0]",
     "exactly 2"),
    ({"formations__0__x_axis": "+Z"}, "formations[0].x_axis", '"+Z"', "+N, -N, +E, -E"),
    ({"moving_obstacles__0__mode": "bounce"}, "moving_obstacles[0].mode", '"bounce"', "one of"),
    ({"mission__phases__1__kind": "loiter"}, "mission.phases[1].kind", '"loiter"', "one of"),
    ({"separation": {"vertical_m": -1.5}}, "separation.vertical_m", "-1.5", "> 0"),
    ({"world__ceiling_m": DELETE}, "world.ceiling_m", None, "required field is missing"),
    ({"fleet__cuont": 4}, "fleet.cuont", None, "did you mean 'count'"),
    ({"obstacles__cylinders__1__colour": "green"}, "obstacles.cylinders[1].colour", None,
     "unknown field"),
])
def test_schema_rule(tmp_path, changes, field, value, reason):
    err = error_of(tmp_path, doc_with(**changes))
    assert_names(err, field, value)
    assert reason in str(err)


def test_several_errors_are_reported_together(tmp_path):
    err = error_of(tmp_path, doc_with(fleet__count=-1, world__ceiling_m="high",
                                      obstacles__cylinders__2__radius_m=0.0))
    paths = {i.path for i in err.issues}
    assert {"fleet.count", "world.ceiling_m", "obstacles.cylinders[2].radius_m"} <= paths
    assert "3 problems" in str(err)


def test_toml_syntax_error_names_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[scenario]\nname = "x"\nversion = = 1\n')
    with pytest.raises(ScenarioError, match=r"broken\.toml: TOML syntax error.*line 3"):
        load_scenario(path)


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match=r"nope\.toml: cannot read the file"):
        load_scenario(tmp_path / "nope.toml")


# --- stage 2: fields that depend on each other ----------------------------------------------

@pytest.mark.parametrize(("changes", "field", "value", "reason"), [
    ({"fleet__spawn__rows": 1}, "fleet.spawn.rows", "1", "fewer than the fleet's 4"),
    ({"fleet__spawn__spacing_m": DELETE}, "fleet.spawn.spacing_m", None, "required for a grid"),
    ({"fleet__spawn__layout": "list"}, "fleet.spawn.rows", "2",
     'only allowed with layout = "grid"'),
    ({"fleet__spawn": {"layout": "list", "points_neh_m": [[0.0, 0.0, 0.0]]}},
     "fleet.spawn.points_neh_m", "[[0.0, 0.0, 0.0]]", "one point per vehicle (4), got 1"),
    ({"fleet__sysids": [1, 2, 2, 4]}, "fleet.sysids[2]", "2", "repeats vehicle 1"),
    ({"fleet__sysids": [1, 2, 3]}, "fleet.sysids", "[1, 2, 3]", "one sysid per vehicle"),
    ({"fleet__link": {"gcs_sysid": 3}}, "fleet.link.first_instance", "3", "ground station"),
    ({"fleet__link": {"first_instance": 252}}, "fleet.link.first_instance", "255",
     "outside 1..254"),
    ({"fleet__link": {"scheme": "explicit"}}, "fleet.link.urls", None, "required"),
    ({"fleet__link": {"scheme": "explicit", "urls": ["udpin:127.0.0.1:1"] * 4}},
     "fleet.link.urls", '"udpin:127.0.0.1:1"', "duplicate URL"),
    ({"fleet__link": {"scheme": "explicit",
                      "urls": ["udpin:127.0.0.1:1", "udpin:127.0.0.1:2", "tcp:h:70000",
                               "/dev/ttyACM0:57600"]}},
     "fleet.link.urls[2]", '"tcp:h:70000"', "outside 1..65535"),
    ({"fleet__link": {"scheme": "shared", "shared_url": "udp 14550"}}, "fleet.link.shared_url",
     '"udp 14550"', "not a pymavlink URL"),
    ({"fleet__link": {"scheme": "shared", "urls": ["udpin:127.0.0.1:1"] * 4}}, "fleet.link.urls",
     None, 'only allowed with scheme = "explicit"'),
    ({"fleet__link": {"shared_url": "udpin:0.0.0.0:14550"}}, "fleet.link.shared_url",
     '"udpin:0.0.0.0:14550"', 'only allowed with scheme = "shared"'),
    ({"fleet__link": {"host": "bad host:1"}}, "fleet.link.host", '"bad host:1"',
     "not a pymavlink URL"),
    ({"fleet__spawn": {"layout": "list", "height_m": 1.0, "points_neh_m": [[0.0, 0.0, 0.0]] * 4}},
     "fleet.spawn.height_m", "1.0", 'only allowed with layout = "grid"'),
    ({"world__north_m": [5.0, -5.0]}, "world.north_m", "[5.0, -5.0]", "max must exceed min"),
    ({"obstacles__boxes__0__height_m": [3.0, 1.0]}, "obstacles.boxes[0].height_m", "[3.0, 1.0]",
     "must exceed the first"),
    ({"obstacles__cylinders__0__base_m": 13.0}, "obstacles.cylinders[0].height_m", "12.0",
     "top must be above base_m 13"),
    ({"moving_obstacles__0__shape": "cylinder"}, "moving_obstacles[0].height_m", None,
     'required with shape = "cylinder"'),
    ({"moving_obstacles__0__height_m": 2.0}, "moving_obstacles[0].height_m", "2.0",
     'only allowed with shape = "cylinder"'),
    ({"separation": {"horizontal_m": 0.4}}, "separation.horizontal_m", "0.4",
     "below two vehicle radii"),
    ({"formations__0__pattern": "missing.csv"}, "formations[0].pattern", '"missing.csv"',
     "cannot read pattern file"),
    ({"waypoints__0__positions_neh_m": [[8.0, 0.0, 3.0]]}, "waypoints[0].positions_neh_m",
     "[[8.0, 0.0, 3.0]]", "one position per vehicle (4), got 1"),
    ({"mission__phases__3": {"kind": "land", "spots": "list"}}, "mission.phases[3].points_ne_m",
     None, 'required with spots = "list"'),
    ({"mission__phases__3": {"kind": "land", "spots": "below", "rows": 2}},
     "mission.phases[3].rows", "2", 'only allowed with spots = "grid"'),
])
def test_dependent_field_rule(tmp_path, changes, field, value, reason):
    err = error_of(tmp_path, doc_with(**changes))
    assert_names(err, field, value)
    assert reason in str(err)


def test_duplicate_formation_names(tmp_path):
    doc = copy.deepcopy(BASE)
    doc["formations"].append(dict(doc["formations"][0]))
    err = error_of(tmp_path, doc)
    assert_names(err, "formations[1].name", '"sq"')
    assert "duplicate formations name" in str(err)


@pytest.mark.parametrize(("pattern", "reason"), [
    ("x,z\n1,2\n", "line 1: expected the header x_m,z_m"),
    ("x_m,z_m\n1,2\n3\n", "line 3: expected 2 values"),
    ("# c\nx_m,z_m\n1,two\n", "line 3: not a number"),
    ("x_m,z_m\n", "no points"),
])
def test_bad_pattern_file(tmp_path, pattern, reason):
    err = error_of(tmp_path, BASE, pattern)
    assert_names(err, "formations[0].pattern", '"sq.csv"')
    assert "sq.csv" in str(err)
    assert reason in str(err)


@pytest.mark.parametrize(("link", "urls", "sysids"), [
    ({"first_instance": 8}, ["udpin:127.0.0.1:14548", "udpin:127.0.0.1:14549",
                             "udpin:127.0.0.1:20010", "udpin:127.0.0.1:20011"], (9, 10, 11, 12)),
    ({"scheme": "shared"}, ["udpin:0.0.0.0:14550"] * 4, (1, 2, 3, 4)),
    ({"scheme": "explicit", "urls": ["udpin:127.0.0.1:1", "tcp:10.0.0.2:5760",
                                     "/dev/ttyACM0:57600", "udpout:127.0.0.1:2"]},
     ["udpin:127.0.0.1:1", "tcp:10.0.0.2:5760", "/dev/ttyACM0:57600", "udpout:127.0.0.1:2"],
     (1, 2, 3, 4)),
])
def test_link_schemes(tmp_path, link, urls, sysids):
    s = load_scenario(write(tmp_path, doc_with(fleet__link=link)))
    assert list(s.fleet.urls) == urls
    assert s.fleet.sysids == sysids
    assert s.fleet.gcs_sysid == 255


def test_explicit_sysids(tmp_path):
    s = load_scenario(write(tmp_path, doc_with(fleet__sysids=[11, 12, 13, 14],
                                               fleet__autopilot="ardupilot")))
    assert s.fleet.sysids == (11, 12, 13, 14)
    assert s.fleet.autopilot.value == "ardupilot"
