"""Wire kinds 6 and 7: a planning worker's tick report, and the vehicle → worker assignment.

=============  ==========================================================================
kind 6         WorkerTick: ``<BBQdQH`` flags (bit0 t_s known), name length, ticks (u64),
               t_s (shared s; +0.0 when unknown), assignment epoch (u64), vehicle count
               (0..:data:`MAX_VEHICLES`), then the worker name (ASCII key chunk), then the
               vehicle ids (u16 each, strictly increasing). 32 + len(name) + 2·count bytes.
kind 7         Assignment: ``<QHB`` epoch (u64), vehicle count (0..:data:`MAX_VEHICLES`),
               worker count (0..255), then per worker its name (length u8 + ASCII key
               chunk; names strictly increasing), then per vehicle ``<HB`` vehicle id
               (strictly increasing) and its worker's index. Every worker listed owns at
               least one vehicle. 15 + Σ(1 + len(name)) + 3·count bytes.
=============  ==========================================================================

Encodings are canonical (sorted, no unused names), so bytes that decode re-encode to
themselves.
"""

from __future__ import annotations

import itertools
import math
import struct

from gcs.bus.messages import Assignment, WorkerTick
from gcs.bus.wire_fields import (
    HEADER,
    Kind,
    WireError,
    check_flags,
    decode_worker_name,
    expect_length,
    finite,
    header,
    is_plus_zero,
    vehicle_id,
    worker_name,
)

MAX_VEHICLES = 4096
MAX_WORKERS = 255
MAX_U64 = 2**64 - 1
_TICK = struct.Struct("<BBQdQH")
_ASSIGN = struct.Struct("<QHB")
_OWNER = struct.Struct("<HB")
_T_KNOWN = 0x01


def _u64(what: str, field: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_U64:
        raise WireError(f"{what}: {field} {value!r} is not an int in 0..{MAX_U64}")
    return value


def _ids(what: str, ids: tuple[int, ...] | list[int]) -> list[int]:
    out = [vehicle_id(what, v) for v in ids]
    if len(out) > MAX_VEHICLES:
        raise WireError(f"{what}: {len(out)} vehicles, at most {MAX_VEHICLES} fit")
    if any(b <= a for a, b in itertools.pairwise(out)):
        raise WireError(f"{what}: vehicle ids {out} are not strictly increasing")
    return out


def encode_worker_tick(tick: WorkerTick) -> bytes:
    """Bytes of a :class:`WorkerTick`."""
    what = f"tick report of worker {tick.worker!r}"
    name = worker_name(what, tick.worker)
    flags = 0 if tick.t_s is None else _T_KNOWN
    t = 0.0 if tick.t_s is None else finite(what, "t_s", tick.t_s)
    ids = _ids(what, tick.vehicles)
    return (header(Kind.WORKER_TICK)
            + _TICK.pack(flags, len(name), _u64(what, "ticks", tick.ticks), t,
                         _u64(what, "epoch", tick.epoch), len(ids))
            + name + struct.pack(f"<{len(ids)}H", *ids))


def decode_worker_tick(payload: bytes) -> WorkerTick:
    what = "worker tick report"
    base = HEADER.size + _TICK.size
    if len(payload) < base:
        raise WireError(f"{what}: {len(payload)} bytes, at least {base} needed")
    flags, name_len, ticks, t, epoch, count = _TICK.unpack_from(payload, HEADER.size)
    check_flags(what, flags, _T_KNOWN)
    if count > MAX_VEHICLES:
        raise WireError(f"{what}: vehicle count {count} is not in 0..{MAX_VEHICLES}")
    expect_length(what, payload, base + name_len + 2 * count)
    name = decode_worker_name(what, payload[base:base + name_len])
    what = f"tick report of worker {name!r}"
    if not math.isfinite(t):
        raise WireError(f"{what}: t_s is not finite")
    if not flags & _T_KNOWN and not is_plus_zero(t):
        raise WireError(f"{what}: t_s {t} is carried while flagged unknown (must be 0)")
    ids = _ids(what, list(struct.unpack_from(f"<{count}H", payload, base + name_len)))
    return WorkerTick(name, ticks, t if flags & _T_KNOWN else None, epoch, tuple(ids))


def encode_assignment(assignment: Assignment) -> bytes:
    """Bytes of an :class:`Assignment`."""
    what = f"assignment epoch {assignment.epoch!r}"
    epoch = _u64(what, "epoch", assignment.epoch)
    ids = _ids(what, list(assignment.owners))  # Assignment keeps its owners sorted
    names = sorted(set(assignment.owners.values()))
    if len(names) > MAX_WORKERS:
        raise WireError(f"{what}: {len(names)} workers, at most {MAX_WORKERS} fit")
    raw = [worker_name(what, n) for n in names]
    index = {n: k for k, n in enumerate(names)}
    return (header(Kind.ASSIGNMENT) + _ASSIGN.pack(epoch, len(ids), len(names))
            + b"".join(bytes([len(r)]) + r for r in raw)
            + b"".join(_OWNER.pack(v, index[assignment.owners[v]]) for v in ids))


def decode_assignment(payload: bytes) -> Assignment:
    what = "assignment"
    offset = HEADER.size + _ASSIGN.size
    if len(payload) < offset:
        raise WireError(f"{what}: {len(payload)} bytes, at least {offset} needed")
    epoch, count, n_names = _ASSIGN.unpack_from(payload, HEADER.size)
    what = f"assignment epoch {epoch}"
    if count > MAX_VEHICLES:
        raise WireError(f"{what}: vehicle count {count} is not in 0..{MAX_VEHICLES}")
    names: list[str] = []
    for _ in range(n_names):
        if offset >= len(payload) or offset + 1 + payload[offset] > len(payload):
            raise WireError(f"{what}: worker names run past the end")
        names.append(decode_worker_name(what, payload[offset + 1:offset + 1 + payload[offset]]))
        offset += 1 + payload[offset]
    if any(b <= a for a, b in itertools.pairwise(names)):
        raise WireError(f"{what}: worker names {names} are not strictly increasing")
    expect_length(what, payload, offset + _OWNER.size * count)
    pairs = [_OWNER.unpack_from(payload, offset + _OWNER.size * k) for k in range(count)]
    _ids(what, [v for v, _ in pairs])
    if any(k >= n_names for _, k in pairs):
        raise WireError(f"{what}: a worker index is not below the {n_names} names")
    if len({k for _, k in pairs}) != n_names:
        raise WireError(f"{what}: a listed worker owns no vehicle")
    return Assignment(epoch, {v: names[k] for v, k in pairs})
