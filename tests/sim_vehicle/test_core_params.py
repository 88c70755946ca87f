"""Airframe TOML loading: documented defaults, and errors naming file, field and value.

Budget: < 1 s.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from sim_vehicle.params import DEFAULT_AIRFRAME, ParamsError, load_airframe

TEXT = DEFAULT_AIRFRAME.read_text(encoding="utf-8")


def test_default_airframe_has_the_documented_numbers():
    p = load_airframe()
    assert p.source == str(DEFAULT_AIRFRAME)
    assert p.mass_kg == 1.5
    assert p.radius_m == 0.25
    assert p.arm_length_m == 0.225
    assert p.inertia_kg_m2 == (0.029125, 0.029125, 0.055225)
    assert p.k_f_n_s2 == 5.84e-6
    assert p.k_tau_n_m_s2 == pytest.approx(0.06 * p.k_f_n_s2)
    assert p.omega_max_rad_s == 1100.0
    assert p.gyroscopic is False
    # Hover sits well inside the motor range: thrust-to-weight ~1.9.
    assert p.omega_min_rad_s < p.hover_omega_rad_s < 0.8 * p.omega_max_rad_s
    assert p.thrust_max_n / (p.mass_kg * p.gravity_m_s2) == pytest.approx(1.92, abs=0.01)
    assert p.limits.tilt_max_rad == pytest.approx(math.radians(45.0))


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _set(text: str, key: str, value: str) -> str:
    new, n = re.subn(rf"^{key} = [^\n#]*", f"{key} = {value}", text, count=1, flags=re.M)
    assert n == 1, key
    return new


@pytest.mark.parametrize(
    ("key", "value", "field", "why"),
    [
        ("mass_kg", "-1.5", "airframe.mass_kg", "must be > 0"),
        ("mass_kg", '"heavy"', "airframe.mass_kg", "must be a finite number"),
        ("inertia_kg_m2", "[0.03, 0.03]", "airframe.inertia_kg_m2", "list of 3"),
        ("k_f_n_s2", "nan", "propeller.k_f_n_s2", "finite number"),
        ("gyroscopic", "1", "propeller.gyroscopic", "true or false"),
        ("omega_min_rad_s", "2000.0", "propeller.omega_min_rad_s", "below"),
        ("omega_max_rad_s", "500.0", "propeller.omega_max_rad_s", "cannot lift"),
        ("thrust_max_frac", "1.5", "gains.thrust_max_frac", "in [0, 1]"),
        ("pos_p_xy", "0.0", "gains.pos_p_xy", "must be > 0"),
    ],
)
def test_bad_values_name_file_field_and_value(tmp_path, key, value, field, why):
    path = _write(tmp_path, _set(TEXT, key, value))
    with pytest.raises(ParamsError) as info:
        load_airframe(path)
    msg = str(info.value)
    assert str(path) in msg
    assert field in msg
    assert why in msg


def test_tilt_limit_out_of_range_names_the_field(tmp_path):
    path = _write(tmp_path, _set(TEXT, "tilt_max_rad", "2.0"))
    with pytest.raises(ParamsError, match=r"bad\.toml.*tilt_max_rad = 2\.0"):
        load_airframe(path)


def test_missing_and_unknown_fields(tmp_path):
    missing = re.sub(r"^radius_m = .*\n", "", TEXT, flags=re.M)
    with pytest.raises(ParamsError, match=r"'airframe\.radius_m' is missing"):
        load_airframe(_write(tmp_path, missing))
    with pytest.raises(ParamsError, match=r"'battery\.colour': unknown field"):
        load_airframe(_write(tmp_path, TEXT.replace("[battery]\n", "[battery]\ncolour = 1\n")))
    with pytest.raises(ParamsError, match="unknown section 'wings'"):
        load_airframe(_write(tmp_path, TEXT + "\n[wings]\nspan_m = 1.0\n"))
    with pytest.raises(ParamsError, match=r"missing section \[gains\]"):
        load_airframe(_write(tmp_path, TEXT[: TEXT.index("[gains]")]))


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(ParamsError, match="cannot read airframe file"):
        load_airframe(tmp_path / "nope.toml")
    with pytest.raises(ParamsError, match="not valid TOML"):
        load_airframe(_write(tmp_path, "mass_kg = = 1"))
