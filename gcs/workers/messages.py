"""What the workers exchange on the bus, and its binary encoding (little-endian float64).

Keys (``fleet`` is the scenario name)::

    swarm/<fleet>/vehicle/<id>/state        VehicleState   (bridge → workers, 20 Hz)
    swarm/<fleet>/vehicle/<id>/trajectory   Trajectory     (worker → bridge + other workers)
    swarm/<fleet>/vehicle/<id>/reference    Trajectory     (mission → worker: the global plan)
    swarm/<fleet>/obstacle/<name>/state     ObstacleState  (obstacle publisher → workers)
    swarm/<fleet>/mission                   MissionWindow  (mission → workers, 1 Hz)

Every payload starts with a 4-byte tag; a payload that is truncated, has the wrong tag or
non-finite numbers raises :class:`WireError` (a worker drops it and counts it, never plans
from it). Units and frames as in :mod:`gcs.model`: local NED metres, m/s, m/s², shared-clock
seconds.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import LandedState, VehicleState

_STATE = struct.Struct("<4sId3d3ddB?")  # tag, id, t, pos, vel, yaw, landed index, armed
_TRAJ_HEAD = struct.Struct("<4sII")  # tag, vehicle id, sample count
_OBST = struct.Struct("<4sd3d3ddd")  # tag, t, pos, vel, radius, height (NaN = sphere)
_WINDOW = struct.Struct("<4sdddd")  # tag, plan→shared offset, begin, end, speedup
_LANDED = list(LandedState)
MAX_SAMPLES = 100_000


class WireError(ValueError):
    """A payload that cannot be decoded (wrong tag, length or non-finite numbers)."""


def state_key(fleet: str, vehicle_id: int | str) -> str:
    return f"swarm/{fleet}/vehicle/{vehicle_id}/state"


def trajectory_key(fleet: str, vehicle_id: int | str) -> str:
    return f"swarm/{fleet}/vehicle/{vehicle_id}/trajectory"


def reference_key(fleet: str, vehicle_id: int | str) -> str:
    return f"swarm/{fleet}/vehicle/{vehicle_id}/reference"


def obstacle_key(fleet: str, name: str) -> str:
    return f"swarm/{fleet}/obstacle/{name}/state"


def mission_key(fleet: str) -> str:
    return f"swarm/{fleet}/mission"


def key_vehicle_id(key: str) -> int:
    """The vehicle id in ``swarm/<fleet>/vehicle/<id>/...`` (WireError otherwise)."""
    parts = str(key).split("/")
    try:
        return int(parts[parts.index("vehicle") + 1])
    except (ValueError, IndexError):
        raise WireError(f"key {key!r} names no vehicle id") from None


def _tag(payload: bytes, tag: bytes, size: int | None = None) -> memoryview:
    view = memoryview(payload)
    if len(view) < 4 or bytes(view[:4]) != tag:
        raise WireError(f"payload is not a {tag.decode()} message")
    if size is not None and len(view) != size:
        raise WireError(f"{tag.decode()} payload has {len(view)} bytes, expected {size}")
    return view


def _finite(values, what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise WireError(f"{what} has non-finite values")


# ------------------------------------------------------------ vehicle state
def encode_state(s: VehicleState) -> bytes:
    return _STATE.pack(b"VST1", s.vehicle_id, s.t_s, *np.asarray(s.pos_ned_m, float),
                       *np.asarray(s.vel_ned_m_s, float), s.yaw_rad, _LANDED.index(s.landed),
                       bool(s.armed))


def decode_state(payload: bytes) -> VehicleState:
    view = _tag(payload, b"VST1", _STATE.size)
    _, vid, t, px, py, pz, vx, vy, vz, yaw, landed, armed = _STATE.unpack(view)
    _finite((t, px, py, pz, vx, vy, vz), "vehicle state")
    if landed >= len(_LANDED):
        raise WireError(f"vehicle state landed index {landed} unknown")
    return VehicleState(vid, t, np.array([px, py, pz]), np.array([vx, vy, vz]), yaw, armed,
                        "", _LANDED[landed])


# ------------------------------------------------------------ trajectories
def encode_trajectory(vehicle_id: int, traj: Trajectory) -> bytes:
    n = len(traj.t_s)
    block = np.column_stack([traj.t_s, traj.pos_ned_m, traj.vel_ned_m_s, traj.acc_ned_m_s2])
    return _TRAJ_HEAD.pack(b"TRJ1", vehicle_id, n) + np.ascontiguousarray(block, "<f8").tobytes()


def decode_trajectory(payload: bytes) -> tuple[int, Trajectory]:
    view = _tag(payload, b"TRJ1")
    if len(view) < _TRAJ_HEAD.size:
        raise WireError("trajectory payload too short")
    _, vid, n = _TRAJ_HEAD.unpack(view[:_TRAJ_HEAD.size])
    if not 1 <= n <= MAX_SAMPLES or len(view) != _TRAJ_HEAD.size + n * 10 * 8:
        raise WireError(f"trajectory payload of {len(view)} bytes does not hold {n} samples")
    block = np.frombuffer(view[_TRAJ_HEAD.size:], "<f8").reshape(n, 10)
    try:
        return vid, Trajectory(block[:, 0].copy(), block[:, 1:4], block[:, 4:7], block[:, 7:10])
    except ValueError as exc:  # non-finite, times not increasing
        raise WireError(f"trajectory of vehicle {vid}: {exc}") from None


# ------------------------------------------------------------ moving obstacles
@dataclass(frozen=True)
class ObstacleState:
    """A moving obstacle at ``t_s``: sphere centre or cylinder base centre (NED)."""

    name: str
    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    radius_m: float
    height_m: float | None = None


def encode_obstacle(o: ObstacleState) -> bytes:
    height = math.nan if o.height_m is None else o.height_m
    name = o.name.encode()
    return _OBST.pack(b"OBS1", o.t_s, *np.asarray(o.pos_ned_m, float),
                      *np.asarray(o.vel_ned_m_s, float), o.radius_m, height) + name


def decode_obstacle(payload: bytes) -> ObstacleState:
    view = _tag(payload, b"OBS1")
    if len(view) < _OBST.size:
        raise WireError("obstacle payload too short")
    _, t, px, py, pz, vx, vy, vz, radius, height = _OBST.unpack(view[:_OBST.size])
    _finite((t, px, py, pz, vx, vy, vz, radius), "obstacle state")
    if not radius > 0:
        raise WireError(f"obstacle radius {radius} must be > 0")
    return ObstacleState(bytes(view[_OBST.size:]).decode(errors="replace"), t,
                         np.array([px, py, pz]), np.array([vx, vy, vz]), radius,
                         None if math.isnan(height) else height)


# ------------------------------------------------------------ the mission window
@dataclass(frozen=True)
class MissionWindow:
    """Plan time τ is shared time ``τ + offset_s``; workers plan in [begin_s, end_s] (shared)."""

    offset_s: float
    begin_s: float
    end_s: float
    speedup: float = 1.0

    def active(self, t_s: float) -> bool:
        return self.begin_s <= t_s <= self.end_s


def encode_window(w: MissionWindow) -> bytes:
    return _WINDOW.pack(b"MSN1", w.offset_s, w.begin_s, w.end_s, w.speedup)


def decode_window(payload: bytes) -> MissionWindow:
    view = _tag(payload, b"MSN1", _WINDOW.size)
    _, offset, begin, end, speedup = _WINDOW.unpack(view)
    _finite((offset, begin, end, speedup), "mission window")
    if not (end >= begin and speedup > 0):
        raise WireError(f"mission window [{begin}, {end}] speedup {speedup} is invalid")
    return MissionWindow(offset, begin, end, speedup)
