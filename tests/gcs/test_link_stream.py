"""The setpoint stream on the virtual clock, against a scripted pymavlink peer on the
in-memory network (gcs.testing): sampling at send time (oracle: Trajectory.sample), hold on
expiry, refusal of bad values, frames, rate limits, and the timer's exact send instants.
The same stream over real loopback UDP is proven in test_link_integration.py."""

import asyncio
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.clock import SharedClock
from gcs.link import codec
from gcs.link.autopilots import PX4Profile
from gcs.link.frames import FrameMode, FrameOffsets
from gcs.link.mavlink_env import mavlink
from gcs.link.network import Network
from gcs.link.stream import (
    PointReference,
    SetpointRejectedError,
    SetpointStream,
    StreamRateError,
)
from gcs.link.telemetry import Telemetry
from gcs.model.trajectory import Trajectory
from gcs.model.world import Bounds
from gcs.testing import MemoryNetwork, MemoryPeer, run, virtual_clock

FENCE = Bounds([-20, -20, -10], [20, 20, 0.5])
SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"
DELIVERY_S = 0.001  # a virtual pause after sends: zero-latency datagrams are delivered in it


async def rig(frames=None, rate_hz=20.0, geofence=FENCE, sysid=1):
    memnet = MemoryNetwork()
    clock = virtual_clock()
    net = Network(monotonic=clock.time_source, transport_factory=memnet.transport_factory)
    transport = await net.add("udpin:127.0.0.1:14550")
    frames = frames or FrameOffsets()
    tel = Telemetry(net, clock, frames, lambda s: PX4Profile())
    stream = SetpointStream(net, tel, frames, clock, rate_hz, geofence)
    peer = MemoryPeer(memnet, sysid)
    to = transport.local_address
    peer.heartbeat(to)
    refused = []
    stream.on_refused(refused.append)
    return net, stream, tel, peer, to, refused


async def report_position(peer, to, tel, pos, yaw=0.3):
    peer.send(mavlink.MAVLink_attitude_message(0, 0, 0, yaw, 0, 0, 0), to)
    peer.send(mavlink.MAVLink_local_position_ned_message(0, *pos, 0, 0, 0), to)
    await asyncio.sleep(DELIVERY_S)
    np.testing.assert_allclose(tel.snapshot(peer.sysid).pos_own_ned_m, pos, atol=1e-6)


async def next_setpoints(peer, n=1):
    before = len(peer.of_type(SETPOINT))
    got = await peer.wait_for(SETPOINT, count=before + n)
    return [r.msg for r in got[before:]]


def xyz(m):
    return np.array([m.x, m.y, m.z])


def test_rate_below_2_hz_is_refused():
    async def scenario():
        net = Network()
        frames = FrameOffsets()
        tel = Telemetry(net, SharedClock(), frames, lambda s: PX4Profile())
        for bad in (1.99, 0.0, math.nan):
            with pytest.raises(StreamRateError, match=r"2\.0 Hz"):
                SetpointStream(net, tel, frames, SharedClock(), bad)
        assert SetpointStream(net, tel, frames, SharedClock(), 2.0).period_s == 0.5

    run(scenario())


def test_trajectory_sampled_at_send_time_with_feed_forward_and_yaw():
    async def scenario():
        net, stream, tel, peer, to, refused = await rig()
        try:
            await report_position(peer, to, tel, [0, 0, 0])
            t0 = stream.clock.now_s()
            ts = t0 + np.array([0.0, 1.0, 2.0])
            pos = np.array([[0, 0, -1], [1, 0.5, -2], [2, 2, -2]], float)
            vel = np.array([[0, 0, -1], [1, 1, 0], [0, 0, 0]], float)
            acc = np.array([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3]], float)
            traj = Trajectory(ts, pos, vel, acc, yaw_rad=np.array([0.0, 0.5, 1.0]))
            stream.set_reference(1, traj)
            stream.enable(1)
            for t in (t0 + 0.25, t0 + 1.5):
                stream.tick(t)
                (m,) = await next_setpoints(peer)
                want = traj.sample(t)
                np.testing.assert_allclose(xyz(m), want.pos_ned_m, atol=1e-5)
                np.testing.assert_allclose([m.vx, m.vy, m.vz], want.vel_ned_m_s, atol=1e-5)
                np.testing.assert_allclose([m.afx, m.afy, m.afz], want.acc_ned_m_s2, atol=1e-5)
                assert m.yaw == pytest.approx(want.yaw_rad, abs=1e-6)
                assert m.type_mask == codec.MASK_POS_VEL_ACC_YAW
                assert m.time_boot_ms == int(t * 1000)
                assert (m.target_system, m.target_component) == (1, 1)
            assert not refused
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_expired_reference_becomes_a_latched_hold_at_current_position():
    async def scenario():
        net, stream, tel, peer, to, _ = await rig()
        try:
            await report_position(peer, to, tel, [3, 4, -5])
            now = stream.clock.now_s()
            stream.enable(1)  # before any reference (and before offboard): a hold
            stream.tick(now)
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [3, 4, -5], atol=1e-6)
            assert [m.vx, m.vy, m.vz, m.afx] == [0, 0, 0, 0]
            assert m.yaw == pytest.approx(0.3, abs=1e-6)
            stream.set_reference(1, PointReference(np.array([8.0, 0, -5]), t_end_s=now + 1.0))
            stream.tick(now + 0.5)
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [8, 0, -5], atol=1e-6)
            assert not stream.is_holding(1)
            await report_position(peer, to, tel, [6, 1, -5])  # on its way to the target
            stream.tick(now + 1.5)  # the target expired: hold where it is, not at [8, 0, -5]
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [6, 1, -5], atol=1e-6)
            assert stream.is_holding(1)
            await report_position(peer, to, tel, [6.3, 1, -5])  # drifts: the hold stays put
            stream.tick(now + 1.6)
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [6, 1, -5], atol=1e-6)
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_bad_points_rejected_and_fence_leaving_trajectory_refused_for_a_hold():
    async def scenario():
        net, stream, tel, peer, to, refused = await rig()
        try:
            with pytest.raises(SetpointRejectedError, match="non-finite"):
                stream.set_point(1, [0, math.nan, -1])
            with pytest.raises(SetpointRejectedError, match="geofence"):
                stream.set_point(1, [0, 0, -30])
            await report_position(peer, to, tel, [18, 0, -2])
            t0 = stream.clock.now_s()
            traj = Trajectory(np.array([t0, t0 + 1]), np.array([[18.0, 0, -2], [24.0, 0, -2]]),
                              np.zeros((2, 3)), np.zeros((2, 3)))
            stream.set_reference(1, traj)
            stream.enable(1)
            stream.tick(t0 + 0.1)  # inside: x ≈ 18.2
            stream.tick(t0 + 0.8)  # x ≈ 22.7: outside, refused
            stream.tick(t0 + 0.9)
            sent = await next_setpoints(peer, 3)
            xs = [m.x for m in sent]
            assert xs[0] == pytest.approx(traj.sample(t0 + 0.1).pos_ned_m[0], abs=1e-5)
            assert xs[1] == xs[2] == 18.0  # hold at the reported position instead
            assert all(x <= 20.0 for x in xs)
            assert len(refused) == 1
            assert "geofence" in refused[0].reason
            assert stream.stats.refused == 1
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_setpoints_go_out_in_each_vehicles_own_frame():
    async def scenario():
        frames = FrameOffsets(FrameMode.CONFIGURED, {1: np.array([10.0, -2.0, 0.0])})
        net, stream, tel, peer, to, refused = await rig(frames=frames)
        other = MemoryPeer(peer.endpoint.network, 2)
        other.heartbeat(to)
        try:
            await report_position(peer, to, tel, [0, 0, -1])  # own frame
            np.testing.assert_allclose(tel.snapshot(1).pos_ned_m, [10, -2, -1])  # fleet frame
            stream.set_point(1, [12.0, 0.0, -3.0])
            stream.enable(1)
            stream.set_point(2, [1.0, 1.0, -1.0])  # vehicle 2 has no offset
            stream.enable(2)
            stream.tick()
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [2, 2, -3], atol=1e-6)
            await asyncio.sleep(0.05)
            assert [r.msg.get_type() for r in other.inbox] == []
            assert [(r.sysid, "frame offset" in r.reason) for r in refused] == [(2, True)]
        finally:
            peer.close()
            other.close()
            await net.close()

    run(scenario())


PERIOD_S = 0.05  # 20 Hz
GRID_ABS_S = 1e-12  # the stream's grid t0 + index·period/sub_ticks and this test's
# t_start + k·period round differently: a few ulps (measured: at most 5.6e-17 s)


async def _streaming_rig():
    """Vehicle 1 (phase slot 0) with a position and a point; the stream started at
    ``t_start``: its period k is served at t_start + k·PERIOD_S (k ≥ 1)."""
    net, stream, tel, peer, to, _ = await rig(rate_hz=1 / PERIOD_S)
    await report_position(peer, to, tel, [0, 0, -1])
    stream.set_point(1, [0, 0, -2])
    t_start = asyncio.get_running_loop().time()
    stream.start()
    return net, stream, peer, t_start


def test_timer_sends_on_the_period_grid_only_to_enabled_vehicles():
    """Enabled 0.225 s after the start (between two periods), closed at 0.725 s: exactly
    the ten sends at t_start + 0.05·k, k = 5..14, each stamped with its shared-clock time."""

    async def scenario():
        net, stream, peer, t_start = await _streaming_rig()
        try:
            await asyncio.sleep(0.225)
            assert stream.stats.sent == 0  # not enabled yet
            stream.enable(1)
            await asyncio.sleep(0.5)
            stream.close()
            await asyncio.sleep(0.3)  # nothing after close
            sent = peer.of_type(SETPOINT)
            want_s = [t_start + PERIOD_S * k for k in range(5, 15)]
            assert [r.t_s for r in sent] == pytest.approx(want_s, abs=GRID_ABS_S)
            for r in sent:  # time_boot_ms: the send's shared-clock time in whole ms (truncated)
                assert 0 <= 1000 * (r.t_s - stream.clock.epoch_s) - r.msg.time_boot_ms < 1
            assert stream.stats.ticks == 14  # periods 1..14, the first four sending nothing
            assert stream.stats.sent == 10
            assert max(stream.stats.lateness_s) == 0.0  # virtual time: no callback is late
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_a_stall_of_2_4_periods_is_served_late_once_and_the_skipped_period_is_not_bunched():
    """A callback at t_start + 0.26 blocks the loop for 0.12 s: the send due at 0.30 wakes
    at 0.38 (0.08 s late, more than a period), so it serves the 0.35 deadline instead and
    the 0.30 one is skipped; then the grid resumes at 0.40. One setpoint per period, never
    two."""

    async def scenario():
        net, stream, peer, t_start = await _streaming_rig()
        loop = asyncio.get_running_loop()
        try:
            stream.enable(1)
            loop.call_at(t_start + 0.26, loop.advance, 0.12)
            await asyncio.sleep(0.475)
            stream.close()
            got_s = [r.t_s for r in peer.of_type(SETPOINT)]
            want_s = [t_start + d for d in (0.05, 0.10, 0.15, 0.20, 0.25, 0.38, 0.40, 0.45)]
            assert got_s == pytest.approx(want_s, abs=GRID_ABS_S)
            assert stream.stats.skipped_ticks == 1
            assert max(stream.stats.lateness_s) == pytest.approx(0.08, abs=GRID_ABS_S)
            assert stream.stats.ticks == 8
        finally:
            peer.close()
            await net.close()

    run(scenario())


# ------------------------------------------------------------ property: never stale, never out


class _CaptureNetwork:
    """Pure-logic stand-in for the network: records what the stream would send."""

    def __init__(self):
        self.sent = []

    def route(self, sysid):
        return None

    def send(self, msg, sysid):
        self.sent.append(msg)
        return True


class _FixedTelemetry:
    def __init__(self):
        self.pos = np.zeros(3)

    def snapshot(self, sysid):
        from types import SimpleNamespace

        return SimpleNamespace(has_position=True, pos_ned_m=self.pos.copy(), yaw_rad=0.0)


coord = st.floats(-30, 30, allow_nan=False)


@settings(max_examples=120, deadline=None)
@given(pts=st.lists(st.tuples(coord, coord, st.floats(-9, 0)), min_size=2, max_size=5),
       ticks=st.lists(st.floats(-1.0, 6.0), min_size=1, max_size=25),
       here=st.tuples(st.floats(-19, 19), st.floats(-19, 19), st.floats(-9, 0)))
def test_stream_sends_the_sample_or_a_latched_hold_never_stale_never_outside(pts, ticks, here):
    net, tel = _CaptureNetwork(), _FixedTelemetry()
    tel.pos = np.array(here)
    stream = SetpointStream(net, tel, FrameOffsets(), SharedClock(), 20.0, FENCE)
    n = len(pts)
    traj = Trajectory(np.linspace(0.0, 4.0, n), np.array(pts, float), np.zeros((n, 3)),
                      np.zeros((n, 3)))
    stream.set_reference(1, traj)
    stream.enable(1)
    held = None
    for k, t in enumerate(sorted(ticks)):
        tel.pos = np.array(here) + 0.01 * k  # the vehicle drifts; a hold must not follow it
        stream.tick(t)
        m = net.sent[-1]
        got = np.array([m.x, m.y, m.z])
        assert FENCE.contains(got)[0]
        want = traj.sample(t).pos_ned_m
        if held is None and not traj.expired(t) and FENCE.contains(want)[0]:
            np.testing.assert_allclose(got, want, atol=1e-4)
            continue
        if held is None:
            held = tel.pos.copy()  # the hold latches the position of this tick
        np.testing.assert_allclose(got, held, atol=1e-4)
        assert (m.vx, m.vy, m.vz, m.afx, m.afy, m.afz) == (0, 0, 0, 0, 0, 0)
