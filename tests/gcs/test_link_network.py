"""Transports, routing, liveness, telemetry and tlog over real loopback sockets, against raw
pymavlink peers (plain sockets packing frames with pymavlink; nothing of gcs.link)."""

import asyncio
import os
import time

import numpy as np
import pytest
from link_testing import RawPeer, run

from gcs.clock import SharedClock
from gcs.errors import UserError
from gcs.link import codec
from gcs.link.autopilots import PX4Profile
from gcs.link.frames import FrameOffsets
from gcs.link.mavlink_env import mavlink, mavutil, new_parser
from gcs.link.network import (
    DuplicateSysid,
    Network,
    NetworkConfig,
    VehicleBack,
    VehicleDiscovered,
    VehicleLost,
)
from gcs.link.telemetry import Telemetry
from gcs.link.tlog import TlogWriter
from gcs.link.transport import Scheme, UdpTransport, make_transport, parse_url
from gcs.model.trajectory import Setpoint
from gcs.model.vehicle import LandedState

PX4 = PX4Profile()


async def shared_port(config: NetworkConfig | None = None, tlog=None):
    net = Network(config or NetworkConfig(), tlog)
    transport = await net.add("udpin:127.0.0.1:0")
    events = []
    net.on_event(events.append)
    return net, transport, events


async def until(predicate, timeout_s=2.0):
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise TimeoutError("condition not met")
        await asyncio.sleep(0.005)


def setpoint_msg(x):
    return codec.encode_setpoint(Setpoint(0, np.array([x, 0, -1.0]), np.zeros(3), np.zeros(3)),
                                 0, 1, 0)


def test_url_parsing_and_errors():
    assert parse_url("udpin:0.0.0.0:14550").scheme is Scheme.UDPIN
    assert parse_url("udpout:127.0.0.1:14557").port == 14557
    assert parse_url("tcp:127.0.0.1:5760").scheme is Scheme.TCP
    assert parse_url("tcpin:0.0.0.0:5760").scheme is Scheme.TCPIN
    spec = parse_url("/dev/ttyACM0:57600")
    assert (spec.scheme, spec.device, spec.baud) == (Scheme.SERIAL, "/dev/ttyACM0", 57600)
    assert parse_url("/dev/ttyUSB0").baud == 115200  # pymavlink's default
    for bad in ("udpin:14550", "tcp:host:http", "/dev/ttyACM0:fast", "bogus:1:2"):
        with pytest.raises(UserError, match=bad.replace("/", ".")):
            parse_url(bad)


def test_shared_port_sends_each_frame_only_to_its_vehicle():
    async def scenario():
        net, transport, events = await shared_port()
        gcs_addr = transport.local_address
        a, b = RawPeer(sysid=1), RawPeer(sysid=2)
        try:
            a.heartbeat(gcs_addr)
            b.heartbeat(gcs_addr)
            await until(lambda: net.vehicles() == [1, 2])
            assert {e.sysid for e in events if isinstance(e, VehicleDiscovered)} == {1, 2}
            for k in range(5):
                assert net.send(setpoint_msg(float(k)), 1)
            assert not net.send(setpoint_msg(9.0), 42)  # unknown vehicle: no route, not sent
            got = await a.wait_for("SET_POSITION_TARGET_LOCAL_NED", count=5)
            assert [m.x for m in got] == [0.0, 1.0, 2.0, 3.0, 4.0]
            net.send_heartbeat()
            hb_a = await a.wait_for("HEARTBEAT")
            hb_b = await b.wait_for("HEARTBEAT")
            assert hb_a[0].get_srcSystem() == hb_b[0].get_srcSystem() == 255
            assert hb_a[0].type == mavlink.MAV_TYPE_GCS
            await asyncio.sleep(0.05)
            b.drain()
            assert [m.get_type() for m in b.inbox] == ["HEARTBEAT"]  # no setpoint reached B
        finally:
            a.close()
            b.close()
            await net.close()

    run(scenario())


def test_duplicate_sysid_on_another_address_or_link_is_reported_not_merged():
    async def scenario():
        net, transport, events = await shared_port()
        second = await net.add("udpin:127.0.0.1:0")
        tel = Telemetry(net, SharedClock(), FrameOffsets(), lambda s: PX4)
        a, twin, other_link_twin = RawPeer(1), RawPeer(1), RawPeer(1)
        try:
            a.heartbeat(transport.local_address)
            a.send(mavlink.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0),
                   transport.local_address)
            await until(lambda: tel.snapshot(1) is not None and tel.snapshot(1).has_position)
            twin.heartbeat(transport.local_address)
            twin.send(mavlink.MAVLink_local_position_ned_message(0, 9, 9, -9, 0, 0, 0),
                      transport.local_address)
            other_link_twin.heartbeat(second.local_address)
            await until(lambda: len([e for e in events if isinstance(e, DuplicateSysid)]) == 2)
            dups = [e for e in events if isinstance(e, DuplicateSysid)]
            assert {e.sysid for e in dups} == {1}
            assert all(str(a.port) in e.first_link for e in dups)
            assert net.dropped_duplicates >= 3
            np.testing.assert_allclose(tel.snapshot(1).pos_ned_m, [1, 2, -3])  # A's, not merged
            net.send(setpoint_msg(1.0), 1)
            await a.wait_for("SET_POSITION_TARGET_LOCAL_NED")
            await asyncio.sleep(0.05)
            assert not [m for m in twin.drain() if m.get_type() != "HEARTBEAT"]
        finally:
            for p in (a, twin, other_link_twin):
                p.close()
            await net.close()

    run(scenario())


def test_lost_then_back_reported_and_drops_counted():
    async def scenario():
        net, transport, events = await shared_port(NetworkConfig(lost_after_s=0.3))
        net.start()
        peer = RawPeer(3)
        try:
            peer.heartbeat(transport.local_address)
            await until(lambda: net.vehicles() == [3])
            await until(lambda: any(isinstance(e, VehicleLost) for e in events), 2.0)
            lost = next(e for e in events if isinstance(e, VehicleLost))
            assert lost.sysid == 3
            assert 0.3 <= lost.silence_s < 0.3 + 0.5  # reported within 0.5 s of the timeout
            peer.mav.seq = (peer.mav.seq + 4) % 256  # 4 frames "lost" on the way
            peer.heartbeat(transport.local_address)
            await until(lambda: any(isinstance(e, VehicleBack) for e in events))
            back = next(e for e in events if isinstance(e, VehicleBack))
            assert back.silence_s >= 0.3
            assert net.route(3).sequence.dropped == 4
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_telemetry_snapshot_and_async_updates():
    async def scenario():
        net, transport, _ = await shared_port()
        clock = SharedClock()
        tel = Telemetry(net, clock, FrameOffsets(), lambda s: PX4)
        peer = RawPeer(5)
        to = transport.local_address
        try:
            updates = tel.updates(5)
            peer.heartbeat(to, base_mode=1 | 128, custom_mode=6 << 16)
            peer.send(mavlink.MAVLink_extended_sys_state_message(0, 2), to)
            peer.send(mavlink.MAVLink_attitude_message(0, 0.1, -0.2, 1.5, 0, 0, 0), to)
            peer.send(mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 15800, 0, 87, 0, 0, 0, 0,
                                                         0, 0), to)
            peer.send(mavlink.MAVLink_local_position_ned_message(2500, 1, 2, -3, .5, 0, 0), to)
            snap = None
            while snap is None or not snap.has_position:
                snap = await asyncio.wait_for(updates.__anext__(), 2.0)
            assert (snap.mode, snap.armed, snap.landed) == ("OFFBOARD", True, LandedState.IN_AIR)
            np.testing.assert_allclose(snap.pos_ned_m, [1, 2, -3])
            np.testing.assert_allclose(snap.vel_ned_m_s, [.5, 0, 0])
            assert snap.time_boot_s == 2.5
            assert (snap.roll_rad, snap.yaw_rad) == pytest.approx((0.1, 1.5))
            assert (snap.battery_v, snap.battery_frac) == pytest.approx((15.8, 0.87))
            assert snap.t_s <= clock.now_s()
            assert snap.last_heard_s == pytest.approx(clock.now_s(), abs=0.5)
            assert snap.link_drop_ratio == 0.0
            state = snap.to_vehicle_state()
            assert (state.vehicle_id, state.mode) == (5, "OFFBOARD")
            await updates.aclose()
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_garbage_and_truncated_datagrams_do_not_disturb_parsing():
    async def scenario():
        net, transport, _ = await shared_port()
        peer = RawPeer(6)
        to = transport.local_address
        try:
            peer.sock.sendto(os.urandom(200), to)
            frame = peer.pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
            peer.sock.sendto(frame[:9], to)  # truncated
            peer.heartbeat(to)
            await until(lambda: net.vehicles() == [6])
            assert transport.stats.bad_frames + transport.stats.dropped_bytes > 0
        finally:
            peer.close()
            await net.close()

    run(scenario())


def test_udpout_and_tcp_and_serial_transports_carry_frames():
    async def scenario():
        # udpout: we send first, to a fixed address.
        net = Network()
        peer = RawPeer(7)
        out = await net.add(f"udpout:127.0.0.1:{peer.port}")
        net.send_heartbeat()
        await peer.wait_for("HEARTBEAT")
        peer.heartbeat(peer.sources[0])  # answer to where it came from
        await until(lambda: net.vehicles() == [7])
        assert out.stats.messages_in == 1

        # tcp: a server peer that writes a frame in two pieces.
        received = []

        async def serve(reader, writer):
            frame = RawPeer(8).pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
            writer.write(frame[:5])
            await writer.drain()
            await asyncio.sleep(0.02)
            writer.write(frame[5:])
            await writer.drain()
            received.append(await reader.read(1024))
            writer.close()

        server = await asyncio.start_server(serve, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        await net.add(f"tcp:127.0.0.1:{port}")
        await until(lambda: 8 in net.vehicles())
        net.send_heartbeat()
        await until(lambda: received)
        parsed = new_parser().parse_buffer(received[0])
        assert parsed[0].get_type() == "HEARTBEAT"
        server.close()

        # tcpin: we listen; a raw pymavlink client connects and speaks first.
        server_side = await net.add("tcpin:127.0.0.1:0")
        reader, writer = await asyncio.open_connection(*server_side.local_address)
        writer.write(RawPeer(10).pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)))
        await writer.drain()
        await until(lambda: 10 in net.vehicles())
        net.send(setpoint_msg(3.0), 10)
        data = await asyncio.wait_for(reader.read(4096), 2.0)
        assert [m.x for m in new_parser().parse_buffer(data)] == [3.0]
        writer.close()

        # serial: a pseudo-terminal stands in for the USB/radio device node.
        master, slave = os.openpty()
        await net.add(f"{os.ttyname(slave)}:57600")
        os.write(master, RawPeer(9).pack(mavlink.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3)))
        await until(lambda: 9 in net.vehicles())
        assert net.route(9).heartbeat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        net.send(setpoint_msg(2.0), 9)
        await asyncio.sleep(0.05)
        data = os.read(master, 4096)
        msgs = new_parser().parse_buffer(data)
        assert [m.get_type() for m in msgs] == ["SET_POSITION_TARGET_LOCAL_NED"]
        peer.close()
        await net.close()
        os.close(master)
        os.close(slave)

    run(scenario())


def test_port_in_use_is_a_clear_error():
    async def scenario():
        first = UdpTransport(parse_url("udpin:127.0.0.1:0"))
        await first.open()
        port = first.local_address[1]
        with pytest.raises(UserError, match=f"udpin:127.0.0.1:{port}"):
            await make_transport(f"udpin:127.0.0.1:{port}").open()
        first.close()

    run(scenario())


def test_tlog_holds_every_frame_in_and_out_readable_by_pymavlink(tmp_path):
    path = tmp_path / "run.tlog"

    async def scenario():
        net, transport, _ = await shared_port(tlog=TlogWriter(path))
        peer = RawPeer(11)
        try:
            peer.heartbeat(transport.local_address)
            for k in range(3):
                peer.send(mavlink.MAVLink_local_position_ned_message(k, k, 0, -1, 0, 0, 0),
                          transport.local_address)
            await until(lambda: net.route(11) is not None
                        and net.route(11).sequence.received == 4)
            net.send(setpoint_msg(5.0), 11)
            net.send_heartbeat()
        finally:
            peer.close()
            await net.close()

    t0 = time.time()
    run(scenario())
    log = mavutil.mavlink_connection(str(path))
    seen = []
    while (m := log.recv_match()) is not None:
        seen.append((m.get_srcSystem(), m.get_type(), m._timestamp))
    kinds = [(s, k) for s, k, _ in seen]
    assert kinds.count((11, "LOCAL_POSITION_NED")) == 3
    assert (11, "HEARTBEAT") in kinds
    assert (255, "SET_POSITION_TARGET_LOCAL_NED") in kinds
    assert (255, "HEARTBEAT") in kinds
    assert all(t0 - 1 <= t <= time.time() + 1 for _, _, t in seen)


def test_other_components_of_a_vehicle_do_not_steal_its_route_or_mode():
    async def scenario():
        net, transport, events = await shared_port()
        tel = Telemetry(net, SharedClock(), FrameOffsets(), lambda s: PX4)
        to = transport.local_address
        autopilot = RawPeer(12, compid=1)
        camera = RawPeer(12, compid=100)
        camera.sock.close()
        camera.sock = autopilot.sock  # same vehicle, same address, another component
        try:
            autopilot.heartbeat(to, base_mode=1 | 128, custom_mode=6 << 16)
            await until(lambda: tel.snapshot(12) is not None and tel.snapshot(12).armed)
            camera.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3), to)
            camera.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3), to)
            await until(lambda: net.component_route(12, 100) is not None
                        and net.component_route(12, 100).sequence.received == 2)
            assert net.route(12).compid == 1
            snap = tel.snapshot(12)
            assert (snap.mode, snap.armed) == ("OFFBOARD", True)
            assert [e.compid for e in events if isinstance(e, VehicleDiscovered)] == [1]
            assert not [e for e in events if isinstance(e, DuplicateSysid)]
        finally:
            autopilot.close()
            await net.close()

    run(scenario())
