"""The vehicle's parameters: PX4 names, types and defaults for what the simulation models.

Defaults are PX4's (``src/modules/commander/commander_params.yaml``, ``mc_pos_control``,
``navigator`` parameter files), except the MPC_* limits, which come from the airframe TOML so
that one file describes the vehicle. On the wire PX4 encodes INT32 values *bytewise* in the
float field of PARAM_VALUE/PARAM_SET (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); so does
this store. Unlike PX4, a value outside the documented range, or NaN, is refused (never
clamped); the caller reports it in a STATUSTEXT.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from sim_vehicle.autopilot.mav import mavlink
from sim_vehicle.control.limits import ControlLimits


class ParamType(enum.IntEnum):
    """MAV_PARAM_TYPE values PX4 uses."""

    INT32 = mavlink.MAV_PARAM_TYPE_INT32
    REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4 name, type, default, inclusive range, unit and meaning."""

    name: str
    kind: ParamType
    default: float
    minimum: float
    maximum: float
    unit: str
    meaning: str
    allowed: tuple[int, ...] = ()  # INT32 enums: the values PX4 defines


def _f(name: str, default: float, lo: float, hi: float, unit: str, meaning: str) -> ParamSpec:
    return ParamSpec(name, ParamType.REAL32, default, lo, hi, unit, meaning)


def _i(name: str, default: int, allowed: tuple[int, ...], unit: str, meaning: str) -> ParamSpec:
    return ParamSpec(name, ParamType.INT32, default, min(allowed), max(allowed), unit, meaning,
                     allowed)


def param_specs(limits: ControlLimits) -> tuple[ParamSpec, ...]:
    """Every parameter, in PARAM_VALUE index order; MPC_* defaults from ``limits``."""
    return (
        _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoints older than this = lost"),
        _i("COM_OBL_RC_ACT", 0, tuple(range(8)), "",
           "offboard loss: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, "
           "6 Terminate, 7 Disarm"),
        _i("NAV_DLL_ACT", 0, (0, 1, 2, 3, 5, 6), "",
           "GCS link loss: 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm"),
        ParamSpec("COM_DL_LOSS_T", ParamType.INT32, 10, 5, 300, "s",
                  "no GCS heartbeat for this long = link lost"),
        _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "disarm after landing (<= 0: never)"),
        _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s",
           "disarm if no takeoff this long after arming (<= 0: never)"),
        _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m", "takeoff altitude above home"),
        _f("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "altitude acceptance radius (takeoff done)"),
        _f("MPC_TKO_SPEED", 1.5, 0.5, 5.0, "m/s", "takeoff climb speed"),
        _f("MPC_LAND_SPEED", 0.7, 0.2, 4.0, "m/s", "landing descent speed below MPC_LAND_ALT2"),
        _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "m", "above this, descend at MPC_Z_VEL_MAX_DN"),
        _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "m", "below this, descend at MPC_LAND_SPEED"),
        _f("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s", "horizontal speed in Return mode"),
        _f("MPC_XY_VEL_MAX", limits.xy_vel_max_m_s, 0.5, 20.0, "m/s",
           "horizontal velocity limit"),
        _f("MPC_Z_VEL_MAX_UP", limits.z_vel_max_up_m_s, 0.5, 8.0, "m/s", "climb rate limit"),
        _f("MPC_Z_VEL_MAX_DN", limits.z_vel_max_dn_m_s, 0.5, 4.0, "m/s", "descent rate limit"),
        _f("MPC_TILTMAX_AIR", math.degrees(limits.tilt_max_rad), 20.0, 89.0, "deg",
           "tilt limit"),
        _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "m", "Return mode cruise altitude above home"),
        _f("BAT_LOW_THR", 0.15, 0.12, 0.5, "", "battery low warning (fraction left)"),
        _f("BAT_CRIT_THR", 0.07, 0.05, 0.5, "", "battery critical: arming refused"),
        _i("SYS_FAILURE_EN", 0, (0, 1), "", "allow MAV_CMD_INJECT_FAILURE"),
    )


class ParamSetStatus(enum.Enum):
    """Outcome of a parameter write."""

    OK = "ok"
    UNKNOWN = "unknown param"
    TYPE_MISMATCH = "param types mismatch"
    OUT_OF_RANGE = "value out of range"


@dataclass(frozen=True)
class ParamSetResult:
    status: ParamSetStatus
    name: str
    detail: str = ""


def encode_wire(kind: ParamType, value: float) -> float:
    """The float PX4 puts in param_value: INT32 values bytewise, REAL32 as is."""
    if kind is ParamType.INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_wire(kind: ParamType, wire_value: float) -> float:
    """Inverse of :func:`encode_wire` (INT32: reinterpret the float's four bytes)."""
    if kind is ParamType.INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
    return float(wire_value)


class ParamStore:
    """Current values by name (REAL32 stored as float32, as on the wire)."""

    def __init__(self, specs: tuple[ParamSpec, ...]) -> None:
        self._specs = {s.name: s for s in specs}
        self._order = [s.name for s in specs]
        self._values = {s.name: _as_stored(s, s.default) for s in specs}
        self.revision = 0  # bumped on every successful change

    def __len__(self) -> int:
        return len(self._order)

    def __iter__(self) -> Iterator[ParamSpec]:
        return (self._specs[n] for n in self._order)

    def spec(self, name: str) -> ParamSpec | None:
        return self._specs.get(name)

    def index_of(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def get(self, name: str) -> float:
        """Current value (KeyError for a name this store does not have)."""
        return self._values[name]

    def set(self, name: str, value: float) -> ParamSetResult:
        """Change a value after checking its range (and, for enums, the allowed values)."""
        spec = self._specs.get(name)
        if spec is None:
            return ParamSetResult(ParamSetStatus.UNKNOWN, name)
        if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
            return ParamSetResult(ParamSetStatus.OUT_OF_RANGE, name,
                                  f"{name} = {value!r}: allowed [{spec.minimum:g}, "
                                  f"{spec.maximum:g}] {spec.unit}".rstrip())
        if spec.kind is ParamType.INT32 and (value != int(value) or (
                spec.allowed and int(value) not in spec.allowed)):
            return ParamSetResult(ParamSetStatus.OUT_OF_RANGE, name,
                                  f"{name} = {value!r}: allowed {list(spec.allowed) or 'integers'}")
        self._values[name] = _as_stored(spec, value)
        self.revision += 1
        return ParamSetResult(ParamSetStatus.OK, name)

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> ParamSetResult:
        """PARAM_SET: the sender's type must match (PX4 refuses a mismatch), then decode."""
        spec = self._specs.get(name)
        if spec is None:
            return ParamSetResult(ParamSetStatus.UNKNOWN, name)
        if wire_type != spec.kind:
            return ParamSetResult(ParamSetStatus.TYPE_MISMATCH, name,
                                  f"{name} is {spec.kind.name}, PARAM_SET sent type {wire_type}")
        return self.set(name, decode_wire(spec.kind, wire_value))

    def wire_value(self, name: str) -> float:
        return encode_wire(self._specs[name].kind, self._values[name])


def _as_stored(spec: ParamSpec, value: float) -> float:
    if spec.kind is ParamType.INT32:
        return float(int(value))
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


def control_limits(store: ParamStore) -> ControlLimits:
    """The MPC_* parameters as the bank's ControlLimits (degrees -> radians)."""
    return ControlLimits(
        xy_vel_max_m_s=store.get("MPC_XY_VEL_MAX"),
        z_vel_max_up_m_s=store.get("MPC_Z_VEL_MAX_UP"),
        z_vel_max_dn_m_s=store.get("MPC_Z_VEL_MAX_DN"),
        tilt_max_rad=math.radians(store.get("MPC_TILTMAX_AIR")),
    ).validated()
