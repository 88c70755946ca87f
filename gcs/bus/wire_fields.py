"""The swarm bus wire format's common parts: header, kinds, the error, and field checks.

Shared by :mod:`gcs.bus.wire` (vehicle states, trajectories, obstacles, batches, the mission
clock) and :mod:`gcs.bus.wire_workers` (worker tick reports, the vehicle → worker
assignment); docs/bus.md gives the layout of every kind.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum

import numpy as np

from gcs.bus.keys import InvalidKeyError, check_name

MAGIC = b"SB"
VERSION = 1
MAX_TEXT_BYTES = 255
HEADER = struct.Struct("<2sBB")


class Kind(IntEnum):
    VEHICLE_STATE = 1
    TRAJECTORY = 2
    OBSTACLE_STATE = 3
    STATE_BATCH = 4
    MISSION_CLOCK = 5
    WORKER_TICK = 6
    ASSIGNMENT = 7


class WireError(ValueError):
    """Bytes that are not a valid message, or a value that cannot be encoded."""


def header(kind: Kind) -> bytes:
    """The 4-byte header of a message of ``kind``."""
    return HEADER.pack(MAGIC, VERSION, kind)


def vec3(what: str, field: str, value: object) -> list[float]:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,):
        raise WireError(f"{what}: {field} must have shape (3,), got {a.shape}")
    xyz = a.tolist()
    if not all(map(math.isfinite, xyz)):
        raise WireError(f"{what}: {field} has a non-finite value {xyz}")
    return xyz


def finite(what: str, field: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise WireError(f"{what}: {field} is not finite ({v})")
    return v


def text(what: str, field: str, text: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) > MAX_TEXT_BYTES:
        raise WireError(f"{what}: {field} is {len(raw)} bytes of UTF-8, at most "
                        f"{MAX_TEXT_BYTES} fit")
    return raw


def vehicle_id(what: str, vehicle_id: int) -> int:
    if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, int | np.integer) or not (
            0 <= int(vehicle_id) <= 0xFFFF):
        raise WireError(f"{what}: vehicle_id {vehicle_id!r} is not an int in 0..65535")
    return int(vehicle_id)



def check_flags(what: str, flags: int, allowed: int) -> None:
    if flags & ~allowed:
        raise WireError(f"{what}: reserved flag bits set (flags=0x{flags:02x})")


def check_finite(what: str, field: str, values: tuple[float, ...]) -> None:
    if not all(map(math.isfinite, values)):
        raise WireError(f"{what}: {field} has a non-finite value")


def is_plus_zero(value: float) -> bool:
    return value == 0.0 and math.copysign(1.0, value) > 0


def decode_text(what: str, field: str, raw: bytes) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError(f"{what}: {field} is not UTF-8 ({exc.reason})") from None


def expect_length(what: str, payload: bytes, length: int) -> None:
    if len(payload) != length:
        raise WireError(f"{what}: {len(payload)} bytes, expected {length}")



def worker_name(what: str, name: str) -> bytes:
    """The UTF-8 bytes of a worker name, which must be a key chunk (1-64 of ``[A-Za-z0-9_-]``)."""
    try:
        return check_name("worker name", name).encode("ascii")
    except InvalidKeyError as exc:
        raise WireError(f"{what}: {exc}") from None


def decode_worker_name(what: str, raw: bytes) -> str:
    """A worker name from the wire (the checks of :func:`worker_name`)."""
    name = decode_text(what, "worker name", raw)
    worker_name(what, name)
    return name
