"""Wire format, keys and bus config: round trips (hypothesis; the mission clock included),
refusal of bad values and bad bytes (only WireError, never another exception), key layout and
config errors."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.bus import wire
from gcs.bus.config import BusConfig, BusConfigError, BusMode
from gcs.bus.keys import InvalidKeyError, SwarmKeys, Topic, matches
from gcs.bus.wire import VehicleTrajectory, WireError
from gcs.model.mission_clock import MAX_EPOCH, MissionClock
from gcs.model.obstacle import ObstacleState
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import LandedState, VehicleState
from gcs.model.world import MovingObstacle

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec3 = st.lists(finite, min_size=3, max_size=3).map(np.array)
names = st.from_regex(r"[A-Za-z0-9_-]{1,20}", fullmatch=True)

states = st.builds(
    VehicleState, vehicle_id=st.integers(0, 0xFFFF), t_s=finite, pos_ned_m=vec3,
    vel_ned_m_s=vec3, yaw_rad=st.one_of(finite, st.just(float("nan"))), armed=st.booleans(),
    mode=st.text(max_size=40).filter(lambda m: len(m.encode()) <= 255),
    landed=st.sampled_from(LandedState))


@st.composite
def trajectories(draw: st.DrawFn) -> VehicleTrajectory:
    n = draw(st.integers(1, 20))
    start = draw(st.floats(-1e6, 1e6))
    steps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n - 1, max_size=n - 1))
    t = start + np.concatenate([[0.0], np.cumsum(steps)])
    if n > 1 and not np.all(np.diff(t) > 0):  # float cancellation at large start times
        t = start + np.arange(n, dtype=float)
    arr = st.lists(st.floats(-1e4, 1e4), min_size=3 * n, max_size=3 * n).map(
        lambda v: np.array(v).reshape(n, 3))
    yaw = draw(st.one_of(st.none(), st.lists(st.floats(-4, 4), min_size=n, max_size=n)))
    traj = Trajectory(t, draw(arr), draw(arr), draw(arr), None if yaw is None else np.array(yaw))
    return VehicleTrajectory(draw(st.integers(0, 0xFFFF)), traj)


obstacles = st.builds(
    ObstacleState, name=names, t_s=finite, pos_ned_m=vec3, vel_ned_m_s=vec3,
    radius_m=st.floats(1e-3, 100.0), height_m=st.one_of(st.none(), st.floats(1e-3, 100.0)))


def same_state(a: VehicleState, b: VehicleState) -> bool:
    return (a.vehicle_id == b.vehicle_id and a.t_s == b.t_s
            and np.array_equal(a.pos_ned_m, b.pos_ned_m)
            and np.array_equal(a.vel_ned_m_s, b.vel_ned_m_s)
            and np.array_equal(a.yaw_rad, b.yaw_rad, equal_nan=True)
            and (a.armed, a.mode, a.landed) == (b.armed, b.mode, b.landed))


@given(states)
def test_vehicle_state_round_trip_is_exact(state: VehicleState) -> None:
    payload = wire.encode(state)
    assert len(payload) == 73 + len(state.mode.encode())
    back = wire.decode(payload, expect=wire.Kind.VEHICLE_STATE)
    assert same_state(back, state)
    floats = struct.unpack_from("<8d", payload, 8)  # t_s, pos, vel, yaw as carried
    assert np.all(np.isfinite(floats))  # an unknown (NaN) yaw travels as a flag, not as NaN


@settings(max_examples=50)
@given(names, st.lists(states, min_size=1, max_size=12))
def test_state_batch_round_trip_is_exact(source: str, batch: list[VehicleState]) -> None:
    payload = wire.encode_states(source, batch)
    assert len(payload) == 7 + len(source) + sum(73 - 4 + len(s.mode.encode()) for s in batch)
    back = wire.decode(payload, expect=wire.Kind.STATE_BATCH)
    assert back.source == source
    assert len(back.states) == len(batch)
    assert all(same_state(a, b) for a, b in zip(back.states, batch, strict=True))


def test_state_batch_limits() -> None:
    with pytest.raises(WireError, match="0 states"):
        wire.encode_states("link", [])
    one = VehicleState(1, 0.0, np.zeros(3), np.zeros(3))
    with pytest.raises(WireError, match="1025 states"):
        wire.encode_states("link", [one] * 1025)
    with pytest.raises(WireError, match="pos_ned_m"):
        wire.encode_states("link", [one, VehicleState(2, 0.0, np.full(3, np.nan), np.zeros(3))])


@settings(max_examples=60)
@given(trajectories())
def test_trajectory_round_trip_is_exact(msg: VehicleTrajectory) -> None:
    payload = wire.encode(msg)
    n, has_yaw = len(msg.trajectory.t_s), msg.trajectory.yaw_rad is not None
    assert len(payload) == 9 + 80 * n + 8 * n * has_yaw
    back = wire.decode(payload)
    assert back.vehicle_id == msg.vehicle_id
    for field in ("t_s", "pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
        assert np.array_equal(getattr(back.trajectory, field), getattr(msg.trajectory, field))
    if has_yaw:
        assert np.array_equal(back.trajectory.yaw_rad, msg.trajectory.yaw_rad)
    else:
        assert back.trajectory.yaw_rad is None
    t_mid = 0.5 * (msg.trajectory.t_start_s + msg.trajectory.t_end_s)
    assert np.array_equal(back.trajectory.sample(t_mid).pos_ned_m,
                          msg.trajectory.sample(t_mid).pos_ned_m)


@given(obstacles)
def test_obstacle_round_trip_is_exact(obstacle: ObstacleState) -> None:
    back = wire.decode(wire.encode(obstacle), expect=wire.Kind.OBSTACLE_STATE)
    assert (back.name, back.t_s, back.radius_m, back.height_m) == (
        obstacle.name, obstacle.t_s, obstacle.radius_m, obstacle.height_m)
    assert np.array_equal(back.pos_ned_m, obstacle.pos_ned_m)
    assert np.array_equal(back.vel_ned_m_s, obstacle.vel_ned_m_s)


def test_obstacle_state_of_a_moving_cylinder_matches_its_script() -> None:
    mover = MovingObstacle("truck", 1.5, np.array([[0.0, 0, 0], [10.0, 0, 0]]), 2.0,
                           height_m=3.0)
    state = ObstacleState.of(mover, 2.0)
    assert np.allclose(state.pos_ned_m, [4.0, 0, 0])
    assert np.allclose(state.vel_ned_m_s, [2, 0, 0])
    shape = state.shape()
    assert shape.signed_distance(np.array([[4.0, 0.0, -1.0]]))[0] < 0  # inside, 1 m up
    assert shape.signed_distance(np.array([[4.0, 0.0, -3.5]]))[0] > 0  # above its top


@pytest.mark.parametrize(("field", "value"), [
    ("pos_ned_m", np.array([0.0, np.nan, 0.0])), ("vel_ned_m_s", np.array([np.inf, 0, 0])),
    ("t_s", float("nan")), ("yaw_rad", float("inf")), ("pos_ned_m", np.zeros(2)),
    ("vehicle_id", 70000), ("vehicle_id", -1), ("mode", "x" * 256)])
def test_encode_refuses_non_finite_and_out_of_range_state_fields(field: str, value) -> None:
    good = dict(vehicle_id=1, t_s=0.0, pos_ned_m=np.zeros(3), vel_ned_m_s=np.zeros(3))
    good[field] = value
    with pytest.raises(WireError, match=field):
        wire.encode_state(VehicleState(**good))


def test_encode_refuses_nan_in_trajectories_and_obstacles() -> None:
    traj = Trajectory(np.array([0.0, 1.0]), np.zeros((2, 3)), np.zeros((2, 3)),
                      np.zeros((2, 3)), np.array([0.0, np.nan]))
    with pytest.raises(WireError, match="yaw_rad=None"):
        wire.encode_trajectory(1, traj)
    with pytest.raises(WireError, match="t_s"):
        wire.encode_obstacle(ObstacleState("o", float("nan"), np.zeros(3), np.zeros(3), 1.0))
    with pytest.raises(WireError, match="cannot encode"):
        wire.encode("a string")  # type: ignore[arg-type]


def _good_payloads() -> list[bytes]:
    traj = Trajectory.hold(1.0, np.array([1.0, 2.0, -3.0]))
    return [wire.encode_state(VehicleState(7, 1.0, np.ones(3), np.zeros(3), mode="HOLD")),
            wire.encode_trajectory(7, traj),
            wire.encode_obstacle(ObstacleState("o1", 1.0, np.ones(3), np.zeros(3), 0.5, 2.0)),
            wire.encode_states("link0", [VehicleState(k, 1.0, np.ones(3), np.zeros(3),
                                                      mode="OFFBOARD") for k in range(3)]),
            wire.encode_mission_clock(MissionClock(1234.5, epoch=3))]


@settings(max_examples=200)
@given(st.sampled_from(_good_payloads()), st.data())
def test_decode_of_corrupted_bytes_raises_only_wire_error(payload: bytes, data) -> None:
    how = data.draw(st.sampled_from(["truncate", "extend", "flip", "random"]))
    if how == "truncate":
        bad = payload[:data.draw(st.integers(0, len(payload) - 1))]
    elif how == "extend":
        bad = payload + data.draw(st.binary(min_size=1, max_size=8))
    elif how == "flip":
        i = data.draw(st.integers(0, len(payload) - 1))
        bad = payload[:i] + bytes([payload[i] ^ data.draw(st.integers(1, 255))]) + payload[i + 1:]
    else:
        bad = data.draw(st.binary(max_size=200))
    try:
        message = wire.decode(bad)
    except WireError:
        return
    # A flip inside a float or the mode text can still be a valid message: re-encoding it
    # must give back exactly the bytes that were decoded.
    assert wire.encode(message) == bad


@pytest.mark.parametrize(("payload", "match"), [
    (b"", "shorter than its header"), (b"XX\x01\x01" + bytes(80), "bad magic"),
    (b"SB\x02\x01" + bytes(80), "wire version 2"), (b"SB\x01\x09", "unknown message kind 9"),
    (wire.encode_state(VehicleState(1, 0.0, np.zeros(3), np.zeros(3)))[:-1], "bytes, at least"),
])
def test_decode_names_what_is_wrong(payload: bytes, match: str) -> None:
    with pytest.raises(WireError, match=match):
        wire.decode(payload)


def test_decode_refuses_nan_reserved_flags_and_disorder_planted_in_valid_bytes() -> None:
    state = bytearray(wire.encode_state(VehicleState(1, 0.0, np.zeros(3), np.zeros(3))))
    struct.pack_into("<d", state, 8, float("nan"))  # t_s
    with pytest.raises(WireError, match="non-finite"):
        wire.decode(bytes(state))
    state = bytearray(wire.encode_state(VehicleState(1, 0.0, np.zeros(3), np.zeros(3))))
    state[6] |= 0x80  # flags
    with pytest.raises(WireError, match="reserved flag"):
        wire.decode(bytes(state))
    traj = bytearray(wire.encode_trajectory(1, Trajectory.hold(5.0, np.zeros(3))))
    struct.pack_into("<d", traj, 9 + 8, 4.0)  # second time before the first
    with pytest.raises(WireError, match="strictly increasing"):
        wire.decode(bytes(traj))
    with pytest.raises(WireError, match="expected a trajectory message, got vehicle_state"):
        wire.decode(wire.encode_state(VehicleState(1, 0.0, np.zeros(3), np.zeros(3))),
                    expect=wire.Kind.TRAJECTORY)


@given(st.builds(MissionClock, offset_s=finite, epoch=st.integers(0, MAX_EPOCH)))
def test_mission_clock_round_trip_is_exact(clock: MissionClock) -> None:
    payload = wire.encode(clock)
    assert len(payload) == 20
    back = wire.decode(payload, expect=wire.Kind.MISSION_CLOCK)
    assert back == clock
    assert struct.pack("<d", back.offset_s) == struct.pack("<d", clock.offset_s)  # -0.0 too


def test_mission_clock_bytes_that_are_wrong_are_refused_by_name() -> None:
    good = wire.encode_mission_clock(MissionClock(50.0, epoch=2))
    other_version = good[:2] + bytes([wire.VERSION + 1]) + good[3:]
    with pytest.raises(WireError, match=f"wire version {wire.VERSION + 1} is not supported"):
        wire.decode(other_version)
    with pytest.raises(WireError, match="mission clock: 19 bytes, expected 20"):
        wire.decode(good[:-1])
    with pytest.raises(WireError, match="mission clock: 21 bytes, expected 20"):
        wire.decode(good + b"\0")
    nan = bytearray(good)
    struct.pack_into("<d", nan, 12, float("nan"))
    with pytest.raises(WireError, match="offset_s nan must be finite"):
        wire.decode(bytes(nan))
    with pytest.raises(WireError, match="expected a mission_clock message, got vehicle_state"):
        wire.decode(wire.encode_state(VehicleState(1, 0.0, np.zeros(3), np.zeros(3))),
                    expect=wire.Kind.MISSION_CLOCK)


def test_keys_layout_parse_and_matching() -> None:
    keys = SwarmKeys("tud27")
    assert keys.vehicle_state(3) == "swarm/tud27/vehicle/3/state"
    assert keys.trajectory(12) == "swarm/tud27/vehicle/12/trajectory"
    assert keys.reference(12) == "swarm/tud27/vehicle/12/reference"
    assert keys.parse(keys.reference(12)).topic is Topic.REFERENCE
    assert keys.state_batch("link0") == "swarm/tud27/vehicles/link0/states"
    assert keys.parse(keys.state_batch("link0")).name == "link0"
    assert keys.obstacle_state("ball-1") == "swarm/tud27/obstacle/ball-1/state"
    assert keys.worker_alive("w0") == "swarm/tud27/worker/w0/alive"
    assert keys.all_of(Topic.VEHICLE_STATE) == "swarm/tud27/vehicle/*/state"
    assert keys.mission_clock() == "swarm/tud27/mission/clock"
    assert keys.all_of(Topic.MISSION_CLOCK) == keys.mission_clock()
    parsed_clock = keys.parse(keys.mission_clock())
    assert (parsed_clock.topic, parsed_clock.vehicle_id, parsed_clock.name) == (
        Topic.MISSION_CLOCK, None, None)
    assert matches("swarm/tud27/**", keys.mission_clock())
    assert not matches(keys.all_of(Topic.VEHICLE_STATE), keys.mission_clock())
    parsed = keys.parse("swarm/tud27/vehicle/12/trajectory")
    assert (parsed.topic, parsed.vehicle_id) == (Topic.TRAJECTORY, 12)
    assert keys.parse("swarm/tud27/worker/w0/alive").name == "w0"
    assert matches(keys.all_of(Topic.VEHICLE_STATE), keys.vehicle_state(3))
    assert not matches(keys.all_of(Topic.VEHICLE_STATE), keys.trajectory(3))
    assert matches("swarm/**", keys.trajectory(3))
    assert not matches("swarm/*", keys.trajectory(3))
    for bad in ("swarm/other/vehicle/3/state", "swarm/tud27/vehicle/03/state",
                "swarm/tud27/vehicle/x/state", "swarm/tud27/robot/3/state",
                "swarm/tud27/vehicle/70000/state", "swarm/tud27/mission/time",
                "swarm/tud27/clock/mission", "swarm/other/mission/clock"):
        with pytest.raises(InvalidKeyError):
            keys.parse(bad)
    for bad_name in ("", "a/b", "a*", "$x", "x" * 65):
        with pytest.raises(InvalidKeyError, match="letters, digits"):
            SwarmKeys(bad_name)
    with pytest.raises(InvalidKeyError, match="vehicle id True"):
        keys.vehicle_state(True)  # type: ignore[arg-type]


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"fleet": "a b"}, "fleet"), ({"listen": ("tcp/127.0.0.1",)}, "listen endpoint"),
    ({"connect": ("tcp/127.0.0.1:99999",)}, "port 99999"),
    ({"listen": "tcp/127.0.0.1:7447"}, "list of endpoints"), ({"lease_s": 0.0}, "lease_s"),
    ({"mode": BusMode.CLIENT}, "needs a router"),
    ({"mode": BusMode.CLIENT, "connect": ("tcp/127.0.0.1:1",), "listen": ("tcp/127.0.0.1:2",)},
     "does not listen"),
    ({"mode": BusMode.ROUTER}, "router needs a listen"), ({"mode": "peer"}, "mode 'peer'"),
])
def test_bus_config_errors_name_field_and_value(kwargs: dict, match: str) -> None:
    with pytest.raises(BusConfigError, match=match):
        BusConfig(**kwargs)


def test_bus_config_accepts_ipv6_and_unix_endpoints() -> None:
    cfg = BusConfig(listen=("tcp/[::1]:7447", "unixsock-stream//tmp/z.sock"))
    assert cfg.listen == ("tcp/[::1]:7447", "unixsock-stream//tmp/z.sock")
