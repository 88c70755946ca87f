"""Airframe parameters: loaded from a TOML file, validated, frozen.

The default file is ``sim_vehicle/airframe_450.toml`` (a 450 mm-class quad X with PX4 iris
numbers; the sources are listed in that file and in docs/sim_vehicle_dynamics.md). Every bad
value raises :class:`ParamsError` naming the file, the field and the value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from sim_vehicle.control.limits import ControlLimits

DEFAULT_AIRFRAME = Path(__file__).with_name("airframe_450.toml")


class ParamsError(ValueError):
    """A bad airframe file: the message names the file, the field and the value."""


@dataclass(frozen=True)
class ControlGains:
    """Gains of the onboard cascade (see sim_vehicle/control/). Units per field in the TOML."""

    pos_p_xy: float
    pos_p_z: float
    pos_acc_xy_m_s2: float
    pos_acc_z_m_s2: float
    vel_p_xy: float
    vel_i_xy: float
    vel_d_xy: float
    vel_p_z: float
    vel_i_z: float
    vel_d_z: float
    vel_i_max_m_s2: float
    thrust_min_frac: float
    thrust_max_frac: float
    att_p_rp: float
    att_p_yaw: float
    rate_max_rp_rad_s: float
    rate_max_yaw_rad_s: float
    rate_p_rp: float
    rate_i_rp: float
    rate_p_yaw: float
    rate_i_yaw: float
    rate_i_max_rad_s2: float


@dataclass(frozen=True)
class BatteryParams:
    """Battery capacity [mAh] and nominal voltage [V]."""

    capacity_mah: float
    voltage_v: float


@dataclass(frozen=True)
class AirframeParams:
    """Physical airframe, propeller/motor model, default limits and controller gains (SI)."""

    name: str
    mass_kg: float
    arm_length_m: float
    radius_m: float
    inertia_kg_m2: tuple[float, float, float]
    gravity_m_s2: float
    k_f_n_s2: float
    k_tau_n_m_s2: float
    omega_min_rad_s: float
    omega_max_rad_s: float
    motor_time_constant_s: float
    rotor_inertia_kg_m2: float
    gyroscopic: bool
    battery: BatteryParams
    limits: ControlLimits
    gains: ControlGains
    source: str = "<built-in>"

    @property
    def hover_omega_rad_s(self) -> float:
        """Motor speed at which the four rotors carry the weight (eq.1 with U1 = m g)."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.k_f_n_s2))

    @property
    def thrust_max_n(self) -> float:
        """Collective thrust with all motors at omega_max [N]."""
        return 4.0 * self.k_f_n_s2 * self.omega_max_rad_s**2


# Field kinds: "pos" (> 0), "nonneg" (>= 0), "frac" ([0, 1]), "bool", "str", "vec3pos".
_POS = "pos"
_SCHEMA: dict[str, dict[str, str]] = {
    "airframe": {
        "name": "str",
        "mass_kg": _POS,
        "arm_length_m": _POS,
        "radius_m": _POS,
        "inertia_kg_m2": "vec3pos",
        "gravity_m_s2": _POS,
    },
    "propeller": {
        "k_f_n_s2": _POS,
        "k_tau_n_m_s2": _POS,
        "omega_min_rad_s": "nonneg",
        "omega_max_rad_s": _POS,
        "motor_time_constant_s": _POS,
        "rotor_inertia_kg_m2": "nonneg",
        "gyroscopic": "bool",
    },
    "battery": {"capacity_mah": _POS, "voltage_v": _POS},
    "limits": {
        "xy_vel_max_m_s": _POS,
        "z_vel_max_up_m_s": _POS,
        "z_vel_max_dn_m_s": _POS,
        "tilt_max_rad": _POS,
    },
    "gains": {
        f.name: (
            "frac" if f.name.startswith("thrust_")
            else _POS if f.name.startswith(("pos_", "att_p", "rate_max", "rate_p", "vel_p"))
            else "nonneg"
        )
        for f in fields(ControlGains)
    },
}


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check(path: str, key: str, kind: str, value: Any) -> Any:
    def bad(why: str) -> ParamsError:
        return ParamsError(f"{path}: field '{key}' = {value!r}: {why}")

    if kind == "str":
        if not isinstance(value, str):
            raise bad("must be a string")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise bad("must be true or false")
        return value
    if kind == "vec3pos":
        if not (isinstance(value, list) and len(value) == 3 and all(map(_is_number, value))):
            raise bad("must be a list of 3 finite numbers")
        if min(value) <= 0.0:
            raise bad("every element must be > 0")
        return tuple(float(v) for v in value)
    if not _is_number(value):
        raise bad("must be a finite number")
    if kind == _POS and value <= 0.0:
        raise bad("must be > 0")
    if kind == "nonneg" and value < 0.0:
        raise bad("must be >= 0")
    if kind == "frac" and not 0.0 <= value <= 1.0:
        raise bad("must be in [0, 1]")
    return float(value)


def _read(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamsError(f"{path}: cannot read airframe file: {exc.strerror}") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"{path}: not valid TOML: {exc}") from exc


def parse_airframe(data: dict[str, Any], path: str = "<dict>") -> AirframeParams:
    """Validate a parsed TOML document and build the params; errors name ``path`` and field."""
    unknown = sorted(set(data) - set(_SCHEMA))
    if unknown:
        raise ParamsError(f"{path}: unknown section '{unknown[0]}' (known: {sorted(_SCHEMA)})")
    values: dict[str, dict[str, Any]] = {}
    for section, spec in _SCHEMA.items():
        table = data.get(section)
        if not isinstance(table, dict):
            raise ParamsError(f"{path}: missing section [{section}]")
        extra = sorted(set(table) - set(spec))
        if extra:
            raise ParamsError(f"{path}: field '{section}.{extra[0]}': unknown field")
        values[section] = {}
        for key, kind in spec.items():
            if key not in table:
                raise ParamsError(f"{path}: field '{section}.{key}' is missing")
            values[section][key] = _check(path, f"{section}.{key}", kind, table[key])
    prop = values["propeller"]
    if prop["omega_min_rad_s"] >= prop["omega_max_rad_s"]:
        raise ParamsError(
            f"{path}: field 'propeller.omega_min_rad_s' = {prop['omega_min_rad_s']!r}: "
            f"must be below propeller.omega_max_rad_s = {prop['omega_max_rad_s']!r}"
        )
    try:
        limits = ControlLimits(**values["limits"]).validated()
    except ValueError as exc:
        raise ParamsError(f"{path}: section [limits]: {exc}") from exc
    gains = ControlGains(**values["gains"])
    if gains.thrust_min_frac >= gains.thrust_max_frac:
        raise ParamsError(
            f"{path}: field 'gains.thrust_min_frac' = {gains.thrust_min_frac!r}: "
            f"must be below gains.thrust_max_frac = {gains.thrust_max_frac!r}"
        )
    params = AirframeParams(
        **values["airframe"],
        **prop,
        battery=BatteryParams(**values["battery"]),
        limits=limits,
        gains=gains,
        source=path,
    )
    if params.thrust_max_n * gains.thrust_max_frac <= params.mass_kg * params.gravity_m_s2:
        raise ParamsError(
            f"{path}: field 'propeller.omega_max_rad_s' = {params.omega_max_rad_s!r}: "
            f"maximum usable thrust {params.thrust_max_n * gains.thrust_max_frac:.2f} N "
            f"cannot lift the weight {params.mass_kg * params.gravity_m_s2:.2f} N"
        )
    return params


def load_airframe(path: Path | None = None) -> AirframeParams:
    """Load and validate an airframe TOML (default: airframe_450.toml next to this module)."""
    path = DEFAULT_AIRFRAME if path is None else Path(path)
    return parse_airframe(_read(path), str(path))
