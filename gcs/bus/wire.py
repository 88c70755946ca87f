"""The swarm bus wire format: compact, versioned, little-endian binary (struct + numpy bytes).

Every message starts with a 4-byte header ``b"SB"``, version (u8, :data:`VERSION`), kind (u8).
All floats are IEEE-754 float64, local NED, SI units. Non-finite numbers are refused on
encode and on decode: "unknown yaw" travels as a cleared flag bit, never as NaN.

=============  ==========================================================================
kind 1         VehicleState: ``<HBBd3d3dd B`` vehicle_id, flags (bit0 armed, bit1 yaw
               known), landed code, t_s, pos_ned_m, vel_ned_m_s, yaw_rad (0 when unknown),
               mode length, then the mode in UTF-8 (≤ 255 bytes). 73 + len(mode) bytes.
kind 2         Trajectory for one vehicle: ``<HBH`` vehicle_id, flags (bit0 has yaw), n
               samples (1..:data:`MAX_SAMPLES`), then n t_s, n×3 pos, n×3 vel, n×3 acc
               [, n yaw_rad], row-major float64 [, with flag bit1 the publishing worker's
               name: length u8, ASCII key chunk]. 9 + 80·n (+ 8·n) (+ 1 + len) bytes.
kind 3         ObstacleState: ``<BB d3d3ddd`` flags (bit0 cylinder), name length, t_s,
               pos_ned_m, vel_ned_m_s, radius_m, height_m (0 for a sphere), then the name
               in UTF-8. 78 + len(name) bytes.
kind 4         StateBatch: ``<BH`` source name length, count (1..:data:`MAX_BATCH`), the
               source name in UTF-8, then ``count`` kind-1 bodies (without header).
kind 5         MissionClock: ``<Qd`` epoch (u64), offset_s (shared s; plan time τ =
               shared time − offset_s). 20 bytes.
kinds 6, 7     WorkerTick, Assignment: :mod:`gcs.bus.wire_workers`.
=============  ==========================================================================

Reserved flag bits must be zero. :func:`decode` never raises anything but :class:`WireError`
(a ``ValueError``) on bad bytes, so a subscriber callback can reject a sample and go on.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np

from gcs.bus import wire_workers
from gcs.bus.messages import Assignment, Message, StateBatch, VehicleTrajectory, WorkerTick
from gcs.bus.wire_fields import (
    HEADER,
    MAGIC,
    MAX_TEXT_BYTES,
    VERSION,
    Kind,
    WireError,
    check_finite,
    check_flags,
    decode_text,
    decode_worker_name,
    expect_length,
    finite,
    is_plus_zero,
    text,
    vec3,
    vehicle_id,
    worker_name,
)
from gcs.bus.wire_workers import encode_assignment, encode_worker_tick
from gcs.model.mission_clock import MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import LandedState, VehicleState

MAX_SAMPLES = 4096
MAX_BATCH = 1024

__all__ = ["MAGIC", "MAX_BATCH", "MAX_SAMPLES", "MAX_TEXT_BYTES", "VERSION", "Assignment",
           "Kind", "Message", "StateBatch", "VehicleTrajectory", "WireError", "WorkerTick",
           "decode", "encode", "encode_assignment", "encode_mission_clock", "encode_obstacle",
           "encode_state", "encode_states", "encode_trajectory", "encode_worker_tick",
           "peek_kind"]


_HEADER = HEADER
_STATE = struct.Struct("<HBBd3d3ddB")
_TRAJ = struct.Struct("<HBH")
_OBST = struct.Struct("<BBd3d3dd d")
_BATCH = struct.Struct("<BH")
_CLOCK = struct.Struct("<Qd")
_F64 = np.dtype("<f8")

# Explicit codes, independent of the enum's declaration order.
_LANDED_CODE = {LandedState.UNKNOWN: 0, LandedState.ON_GROUND: 1, LandedState.IN_AIR: 2,
                LandedState.TAKEOFF: 3, LandedState.LANDING: 4}
_LANDED_OF_CODE = {v: k for k, v in _LANDED_CODE.items()}
_STATE_HEADER = _HEADER.pack(MAGIC, VERSION, Kind.VEHICLE_STATE)

_ARMED, _YAW_KNOWN = 0x01, 0x02
_HAS_YAW, _HAS_WORKER = 0x01, 0x02
_CYLINDER = 0x01


# ----------------------------------------------------------------------------------- encode

def encode_state(state: VehicleState) -> bytes:
    """Bytes of one :class:`VehicleState`; :class:`WireError` for NaN/inf or bad shapes."""
    return _STATE_HEADER + _state_body(state)


def _state_body(state: VehicleState) -> bytes:
    what = f"vehicle state {state.vehicle_id!r}"
    vid = vehicle_id(what, state.vehicle_id)
    pos = vec3(what, "pos_ned_m", state.pos_ned_m)
    vel = vec3(what, "vel_ned_m_s", state.vel_ned_m_s)
    t = finite(what, "t_s", state.t_s)
    yaw = float(state.yaw_rad)
    flags = _ARMED if state.armed else 0
    if math.isfinite(yaw):
        flags |= _YAW_KNOWN
    elif not math.isnan(yaw):
        raise WireError(f"{what}: yaw_rad is infinite ({yaw}); NaN means unknown")
    mode = text(what, "mode", state.mode)
    return _STATE.pack(vid, flags, _LANDED_CODE[state.landed], t, *pos, *vel,
                       yaw if flags & _YAW_KNOWN else 0.0, len(mode)) + mode


def encode_states(source: str, states: Sequence[VehicleState]) -> bytes:
    """Bytes of a batch of states from one ``source`` (e.g. the link), 1..MAX_BATCH."""
    what = f"state batch from {source!r}"
    if not 1 <= len(states) <= MAX_BATCH:
        raise WireError(f"{what}: {len(states)} states, 1..{MAX_BATCH} fit")
    name = text(what, "source", source)
    bodies = b"".join(_state_body(s) for s in states)
    return _HEADER.pack(MAGIC, VERSION, Kind.STATE_BATCH) + _BATCH.pack(
        len(name), len(states)) + name + bodies


def encode_trajectory(vid: int, trajectory: Trajectory, worker: str | None = None) -> bytes:
    """Bytes of a trajectory addressed to vehicle ``vid``, from planning worker ``worker``
    (None: not from a worker)."""
    what = f"trajectory for vehicle {vid!r}"
    vid = vehicle_id(what, vid)
    n = len(trajectory.t_s)
    if n > MAX_SAMPLES:
        raise WireError(f"{what}: {n} samples, at most {MAX_SAMPLES} fit")
    columns = [trajectory.t_s, trajectory.pos_ned_m, trajectory.vel_ned_m_s,
               trajectory.acc_ned_m_s2]
    flags = 0
    if trajectory.yaw_rad is not None:
        flags |= _HAS_YAW
        columns.append(trajectory.yaw_rad)
    tail = b""
    if worker is not None:
        flags |= _HAS_WORKER
        name = worker_name(what, worker)
        tail = bytes([len(name)]) + name
    floats = np.concatenate([np.asarray(c, dtype=_F64).reshape(-1) for c in columns])
    if not np.all(np.isfinite(floats)):
        raise WireError(f"{what}: non-finite values (use yaw_rad=None to keep the current yaw)")
    return _HEADER.pack(MAGIC, VERSION, Kind.TRAJECTORY) + _TRAJ.pack(vid, flags, n) + \
        floats.tobytes() + tail


def encode_obstacle(obstacle: ObstacleState) -> bytes:
    """Bytes of one :class:`ObstacleState`."""
    what = f"obstacle state {obstacle.name!r}"
    pos = vec3(what, "pos_ned_m", obstacle.pos_ned_m)
    vel = vec3(what, "vel_ned_m_s", obstacle.vel_ned_m_s)
    t = finite(what, "t_s", obstacle.t_s)
    radius = finite(what, "radius_m", obstacle.radius_m)
    height = 0.0 if obstacle.height_m is None else finite(what, "height_m", obstacle.height_m)
    name = text(what, "name", obstacle.name)
    flags = 0 if obstacle.height_m is None else _CYLINDER
    head = _HEADER.pack(MAGIC, VERSION, Kind.OBSTACLE_STATE)
    return head + _OBST.pack(flags, len(name), t, *pos, *vel, radius, height) + name


def encode_mission_clock(clock: MissionClock) -> bytes:
    """Bytes of a :class:`MissionClock`."""
    offset = finite(f"mission clock epoch {clock.epoch!r}", "offset_s", clock.offset_s)
    return _HEADER.pack(MAGIC, VERSION, Kind.MISSION_CLOCK) + _CLOCK.pack(clock.epoch, offset)


def encode(message: Message) -> bytes:
    """Bytes of any bus message."""
    if isinstance(message, VehicleState):
        return encode_state(message)
    if isinstance(message, VehicleTrajectory):
        return encode_trajectory(message.vehicle_id, message.trajectory, message.worker)
    if isinstance(message, ObstacleState):
        return encode_obstacle(message)
    if isinstance(message, StateBatch):
        return encode_states(message.source, message.states)
    if isinstance(message, MissionClock):
        return encode_mission_clock(message)
    if isinstance(message, WorkerTick):
        return encode_worker_tick(message)
    if isinstance(message, Assignment):
        return encode_assignment(message)
    raise WireError(f"cannot encode a {type(message).__name__}")


# ----------------------------------------------------------------------------------- decode

def _decode_state(payload: bytes) -> VehicleState:
    state, end = _decode_state_at(payload, _HEADER.size)
    expect_length(f"vehicle state {state.vehicle_id}", payload, end)
    return state


def _decode_state_at(payload: bytes, offset: int) -> tuple[VehicleState, int]:
    """The state whose body starts at ``offset``, and the offset after it."""
    what = "vehicle state"
    base = offset + _STATE.size
    if len(payload) < base:
        raise WireError(f"{what}: {len(payload) - offset} bytes, at least {_STATE.size} needed"
                        " after the header")
    vid, flags, landed, t, *rest = _STATE.unpack_from(payload, offset)
    pos, vel, yaw, mode_len = rest[0:3], rest[3:6], rest[6], rest[7]
    what = f"vehicle state {vid}"
    if len(payload) < base + mode_len:
        raise WireError(f"{what}: mode of {mode_len} bytes runs past the end")
    check_flags(what, flags, _ARMED | _YAW_KNOWN)
    if landed not in _LANDED_OF_CODE:
        raise WireError(f"{what}: landed code {landed} is not one of {sorted(_LANDED_OF_CODE)}")
    check_finite(what, "t_s/pos_ned_m/vel_ned_m_s/yaw_rad", (t, *pos, *vel, yaw))
    if not flags & _YAW_KNOWN and not is_plus_zero(yaw):
        raise WireError(f"{what}: yaw_rad {yaw} is carried while flagged unknown (must be 0)")
    mode = decode_text(what, "mode", payload[base:base + mode_len])
    state = VehicleState(vid, t, np.array(pos), np.array(vel),
                         yaw if flags & _YAW_KNOWN else float("nan"),
                         armed=bool(flags & _ARMED), mode=mode, landed=_LANDED_OF_CODE[landed])
    return state, base + mode_len


def _decode_batch(payload: bytes) -> StateBatch:
    what = "state batch"
    base = _HEADER.size + _BATCH.size
    if len(payload) < base:
        raise WireError(f"{what}: {len(payload)} bytes, at least {base} needed")
    name_len, count = _BATCH.unpack_from(payload, _HEADER.size)
    if not 1 <= count <= MAX_BATCH:
        raise WireError(f"{what}: state count {count} is not in 1..{MAX_BATCH}")
    if len(payload) < base + name_len:
        raise WireError(f"{what}: source name runs past the end")
    source = decode_text(what, "source", payload[base:base + name_len])
    offset, states = base + name_len, []
    for _ in range(count):
        state, offset = _decode_state_at(payload, offset)
        states.append(state)
    expect_length(f"state batch from {source!r}", payload, offset)
    return StateBatch(source, tuple(states))


def _decode_trajectory(payload: bytes) -> VehicleTrajectory:
    what = "trajectory"
    base = _HEADER.size + _TRAJ.size
    if len(payload) < base:
        raise WireError(f"{what}: {len(payload)} bytes, at least {base} needed")
    vid, flags, n = _TRAJ.unpack_from(payload, _HEADER.size)
    what = f"trajectory for vehicle {vid}"
    check_flags(what, flags, _HAS_YAW | _HAS_WORKER)
    if not 1 <= n <= MAX_SAMPLES:
        raise WireError(f"{what}: sample count {n} is not in 1..{MAX_SAMPLES}")
    columns = 11 if flags & _HAS_YAW else 10
    end = base + 8 * columns * n
    worker = None
    if flags & _HAS_WORKER:
        if len(payload) <= end:
            raise WireError(f"{what}: {len(payload)} bytes, the worker name runs past the end")
        expect_length(what, payload, end + 1 + payload[end])
        worker = decode_worker_name(what, payload[end + 1:])
    else:
        expect_length(what, payload, end)
    floats = np.frombuffer(payload, dtype=_F64, count=columns * n, offset=base)
    if not np.all(np.isfinite(floats)):
        raise WireError(f"{what}: samples have a non-finite value")
    t = floats[:n]
    pos, vel, acc = (floats[n * (1 + 3 * k):n * (4 + 3 * k)].reshape(n, 3) for k in range(3))
    yaw = floats[10 * n:] if flags & _HAS_YAW else None
    try:
        trajectory = Trajectory(t, pos, vel, acc, yaw)
    except ValueError as exc:
        raise WireError(f"{what}: {exc}") from None
    return VehicleTrajectory(vid, trajectory, worker)


def _decode_obstacle(payload: bytes) -> ObstacleState:
    what = "obstacle state"
    base = _HEADER.size + _OBST.size
    if len(payload) < base:
        raise WireError(f"{what}: {len(payload)} bytes, at least {base} needed")
    flags, name_len, t, *rest = _OBST.unpack_from(payload, _HEADER.size)
    expect_length(what, payload, base + name_len)
    name = decode_text(what, "name", payload[base:])
    what = f"obstacle state {name!r}"
    check_flags(what, flags, _CYLINDER)
    pos, vel, radius, height = rest[0:3], rest[3:6], rest[6], rest[7]
    check_finite(what, "t_s/pos_ned_m/vel_ned_m_s/radius_m/height_m", (t, *rest))
    cylinder = bool(flags & _CYLINDER)
    if cylinder and not height > 0:
        raise WireError(f"{what}: cylinder height_m {height} must be > 0")
    if not cylinder and not is_plus_zero(height):
        raise WireError(f"{what}: sphere carries height_m {height}, expected 0")
    try:
        return ObstacleState(name, t, np.array(pos), np.array(vel), radius,
                             height if cylinder else None)
    except ValueError as exc:
        raise WireError(f"{what}: {exc}") from None


def _decode_mission_clock(payload: bytes) -> MissionClock:
    expect_length("mission clock", payload, _HEADER.size + _CLOCK.size)
    epoch, offset = _CLOCK.unpack_from(payload, _HEADER.size)
    try:
        return MissionClock(offset, epoch)
    except ValueError as exc:
        raise WireError(str(exc)) from None


_DECODERS = {Kind.VEHICLE_STATE: _decode_state, Kind.TRAJECTORY: _decode_trajectory,
             Kind.OBSTACLE_STATE: _decode_obstacle, Kind.STATE_BATCH: _decode_batch,
             Kind.MISSION_CLOCK: _decode_mission_clock,
             Kind.WORKER_TICK: wire_workers.decode_worker_tick,
             Kind.ASSIGNMENT: wire_workers.decode_assignment}


_KIND_OF_CODE = {k.value: k for k in Kind}
_BYTES_TYPES = (bytes, bytearray, memoryview)


def peek_kind(payload: bytes) -> Kind:
    """The kind in a message header; :class:`WireError` for a bad magic/version/kind."""
    if not isinstance(payload, _BYTES_TYPES):
        raise WireError(f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) < _HEADER.size:
        raise WireError(f"message of {len(payload)} bytes is shorter than its header")
    magic, version, kind = _HEADER.unpack_from(payload, 0)
    if magic != MAGIC:
        raise WireError(f"bad magic {bytes(magic)!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise WireError(f"wire version {version} is not supported (this is version {VERSION})")
    found = _KIND_OF_CODE.get(kind)
    if found is None:
        raise WireError(f"unknown message kind {kind}")
    return found


def decode(payload: bytes, expect: Kind | None = None) -> Message:
    """The message in ``payload``; :class:`WireError` (only) for anything invalid, including
    a kind other than ``expect``."""
    kind = peek_kind(payload)
    if expect is not None and kind is not expect:
        raise WireError(f"expected a {expect.name.lower()} message, got {kind.name.lower()}")
    return _DECODERS[kind](payload if type(payload) is bytes else bytes(payload))
