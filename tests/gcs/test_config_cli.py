"""`gcs check`: valid files summarised, a bad one reported as one line with exit 2 (< 1 s)."""

from pathlib import Path

from gcs.cli import main

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_check_valid_scenarios(capsys):
    assert main(["check", str(SCENARIOS / "hello4.toml"), str(SCENARIOS / "tud27.toml")]) == 0
    out = capsys.readouterr().out
    assert "scenario 'hello4' v1: 4 vehicles" in out
    assert "formation '18': 27 slots, x along +E, min separation ratio 1.060" in out
    assert "60 static obstacles, 3 moving" in out


def test_check_bad_scenario_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    text = (SCENARIOS / "hello4.toml").read_text().replace("radius_m = 0.4\nheight_m = 12.0",
                                                           "radius_m = -0.4\nheight_m = 12.0")
    bad.write_text(text)
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"gcs: error: {bad}: obstacles.cylinders[0].radius_m = -0.4: "
                          "must be > 0")
