"""Wire kinds 6 (worker tick report) and 7 (assignment), and the worker name a trajectory
carries: exact round trips (hypothesis), refusal of bad values and bad bytes by name, only
WireError on corrupted bytes (canonical: what decodes re-encodes to the same bytes), the
keys, and both on a bus (ordering of the caches, a payload for another worker rejected).

Budget: < 10 s.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.bus import Assignment, MemoryBus, MemoryNetwork, WorkerTick, wire
from gcs.bus.keys import SwarmKeys, Topic
from gcs.bus.wire import VehicleTrajectory, WireError
from gcs.model.trajectory import Trajectory

names = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
ids = st.lists(st.integers(0, 0xFFFF), unique=True, max_size=50).map(lambda v: tuple(sorted(v)))
ticks = st.builds(WorkerTick, worker=names, ticks=st.integers(0, 2**64 - 1),
                  t_s=st.one_of(st.none(), st.floats(allow_nan=False, allow_infinity=False)),
                  epoch=st.integers(0, 2**64 - 1), vehicles=ids)
assignments = st.builds(Assignment, epoch=st.integers(0, 2**64 - 1),
                        owners=st.dictionaries(st.integers(0, 0xFFFF), names, max_size=40))


@given(ticks)
def test_worker_tick_round_trip_is_exact(tick: WorkerTick) -> None:
    payload = wire.encode(tick)
    assert len(payload) == 4 + 28 + len(tick.worker) + 2 * len(tick.vehicles)
    back = wire.decode(payload, expect=wire.Kind.WORKER_TICK)
    assert back == tick
    if tick.t_s is not None:  # -0.0 too
        assert struct.pack("<d", back.t_s) == struct.pack("<d", tick.t_s)


@given(assignments)
def test_assignment_round_trip_is_exact(assignment: Assignment) -> None:
    payload = wire.encode(assignment)
    workers = set(assignment.owners.values())
    assert len(payload) == 4 + 11 + sum(1 + len(n) for n in workers) + 3 * len(
        assignment.owners)
    assert wire.decode(payload, expect=wire.Kind.ASSIGNMENT) == assignment


@given(names)
def test_a_trajectory_carries_its_workers_name(name: str) -> None:
    traj = Trajectory.hold(3.0, np.array([1.0, 2.0, -3.0]), 2.0)
    plain = wire.encode_trajectory(7, traj)
    signed = wire.encode_trajectory(7, traj, name)
    assert len(signed) == len(plain) + 1 + len(name)
    back = wire.decode(signed)
    assert (back.vehicle_id, back.worker) == (7, name)
    np.testing.assert_array_equal(back.trajectory.pos_ned_m, traj.pos_ned_m)
    assert wire.decode(plain).worker is None


@pytest.mark.parametrize(("message", "match"), [
    (WorkerTick("bad name", 1, 0.0, 0), "worker name 'bad name' must be"),
    (WorkerTick("w", -1, 0.0, 0), "ticks -1 is not an int"),
    (WorkerTick("w", 1, float("nan"), 0), "t_s is not finite"),
    (WorkerTick("w", 1, 0.0, 0, (3, 2)), r"vehicle ids \[3, 2\] are not strictly increasing"),
    (WorkerTick("w", 1, 0.0, 0, (70000,)), "vehicle_id 70000 is not an int"),
    (Assignment(-1), "epoch -1 is not an int"),
    (Assignment(1, {1: "a/b"}), "worker name 'a/b' must be"),
    (Assignment(1, {k: f"w{k}" for k in range(256)}), "256 workers, at most 255 fit"),
    (VehicleTrajectory(1, Trajectory.hold(0.0, np.zeros(3)), "x" * 65), "worker name"),
])
def test_encode_refuses_bad_values_by_name(message, match: str) -> None:
    with pytest.raises(WireError, match=match):
        wire.encode(message)


def _good_payloads() -> list[bytes]:
    return [wire.encode(WorkerTick("w0", 12, 3.5, 2, (1, 4, 9))),
            wire.encode(WorkerTick("w1-r1", 1, None, 0, ())),
            wire.encode(Assignment(3, {1: "w0", 2: "w1", 5: "w0"})),
            wire.encode(VehicleTrajectory(4, Trajectory.hold(1.0, np.ones(3), 0.5), "w0"))]


@settings(max_examples=300)
@given(st.sampled_from(_good_payloads()), st.data())
def test_decode_of_corrupted_bytes_raises_only_wire_error(payload: bytes, data) -> None:
    how = data.draw(st.sampled_from(["truncate", "extend", "flip"]))
    if how == "truncate":
        bad = payload[:data.draw(st.integers(0, len(payload) - 1))]
    elif how == "extend":
        bad = payload + data.draw(st.binary(min_size=1, max_size=8))
    else:
        i = data.draw(st.integers(0, len(payload) - 1))
        bad = payload[:i] + bytes([payload[i] ^ data.draw(st.integers(1, 255))]) + payload[i + 1:]
    try:
        message = wire.decode(bad)
    except WireError:
        return
    assert wire.encode(message) == bad  # canonical: a valid flip re-encodes to itself


def _assignment_bytes(epoch: int, names: list[bytes], pairs: list[tuple[int, int]]) -> bytes:
    """Kind-7 bytes written from docs/bus.md's layout, independently of the encoder."""
    body = struct.pack("<QHB", epoch, len(pairs), len(names))
    body += b"".join(bytes([len(n)]) + n for n in names)
    body += b"".join(struct.pack("<HB", v, k) for v, k in pairs)
    return b"SB\x01\x07" + body


def test_the_documented_layout_decodes_and_wrong_ones_are_refused_by_name() -> None:
    assert wire.decode(_assignment_bytes(5, [b"a", b"b"], [(1, 1), (2, 0)])) == \
        Assignment(5, {1: "b", 2: "a"})
    for names_, pairs, match in [
            ([b"b", b"a"], [(1, 0), (2, 1)], "not strictly increasing"),
            ([b"a", b"b"], [(1, 0), (2, 0)], "a listed worker owns no vehicle"),
            ([b"a"], [(1, 1)], "worker index is not below"),
            ([b"a"], [(2, 0), (1, 0)], r"vehicle ids \[2, 1\] are not strictly increasing"),
            ([b"a b"], [(1, 0)], "worker name 'a b' must be")]:
        with pytest.raises(WireError, match=match):
            wire.decode(_assignment_bytes(1, names_, pairs))
    tick = bytearray(wire.encode(WorkerTick("w", 1, None, 0)))
    struct.pack_into("<d", tick, 4 + 10, 1.5)  # t_s carried while flagged unknown
    with pytest.raises(WireError, match="flagged unknown"):
        wire.decode(bytes(tick))


def test_keys_of_ticks_and_the_assignment() -> None:
    keys = SwarmKeys("tud27")
    assert keys.worker_tick("w0") == "swarm/tud27/worker/w0/tick"
    assert keys.assignment() == "swarm/tud27/mission/assignment"
    assert keys.all_of(Topic.ASSIGNMENT) == keys.assignment()
    assert keys.all_of(Topic.WORKER_TICK) == "swarm/tud27/worker/*/tick"
    assert keys.parse("swarm/tud27/worker/w0/tick").name == "w0"
    assert keys.parse("swarm/tud27/mission/assignment").topic is Topic.ASSIGNMENT


def test_on_a_bus_ticks_keep_arrival_order_assignments_the_highest_epoch() -> None:
    net = MemoryNetwork()
    ground, worker = MemoryBus(net), MemoryBus(net)
    seen: list[Assignment] = []
    ground.subscribe_worker_ticks()
    worker.subscribe_assignment(seen.append)
    worker.publish_worker_tick(WorkerTick("w0", 5, 1.0, 1))
    worker.publish_worker_tick(WorkerTick("w0", 1, 2.0, 1))  # restarted under the same name
    assert ground.latest_worker_ticks()["w0"].ticks == 1
    ground.publish_assignment(Assignment(2, {1: "w0"}))
    ground.publish_assignment(Assignment(1, {1: "w1"}))
    assert worker.latest_assignment() == Assignment(2, {1: "w0"})
    assert [a.epoch for a in seen] == [2, 1]  # callbacks see every sample
    # A report on w0's key that names another worker is rejected.
    worker._put(worker.keys.worker_tick("w0"), wire.encode(WorkerTick("w1", 1, 0.0, 0)),
                Topic.WORKER_TICK)
    assert ground.stats().rejected == 1
    assert ground.latest_worker_ticks()["w0"].ticks == 1
