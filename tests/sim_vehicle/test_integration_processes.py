"""Integration: sim-vehicle processes, ports and fleets over loopback UDP (pymavlink client).

Instances on their default port schemes, port clashes, batched processes, the shared clock,
sim-fleet start/stop, the example client and COMMAND_INT/TIMESYNC/PING. Every process is
started and stopped by PID in the fixtures. Budget: about 25 s wall on a 2-core machine.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time

import pytest
from pymavlink import mavutil
from sim_integration_helpers import (
    ACCEPTED,
    ARMED,
    HOLD,
    NAN,
    POSCTL,
    connect,
    custom_mode,
    mavlink,
)

pytestmark = pytest.mark.integration


def test_instances_above_9_use_their_own_swarm_ports(vehicle, client, instances):
    # docs/sim_vehicle.md: instance i ≥ 10 binds 30000+i, sends to 20000+i, sysid i+1.
    # Two instances of this run's block (their default ports are this run's alone).
    ia, ib = instances.take(1), instances.take(1)
    a = vehicle("--instance", str(ia))
    b = vehicle("--instance", str(ib))
    assert a.ready["vehicles"][0]["bind"] == f"127.0.0.1:{30000 + ia}"
    assert a.ready["vehicles"][0]["peers"] == [f"127.0.0.1:{20000 + ia}"]
    assert b.ready["vehicles"][0]["bind"] == f"127.0.0.1:{30000 + ib}"
    for port, sysid in ((20000 + ia, ia + 1), (20000 + ib, ib + 1)):
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        try:
            beats = [conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3) for _ in range(2)]
            assert all(hb is not None and hb.get_srcSystem() == sysid for hb in beats)
            conn.mav.command_long_send(sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                       0, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack.get_srcSystem() == sysid
            assert ack.result == ACCEPTED
        finally:
            conn.close()


def test_port_clash_is_a_clear_startup_error(vehicle, spawn):
    first = vehicle("--bind-port", "0", "--peer-port", "9")
    port = first.bind_port()
    proc = spawn(["--bind-port", str(port), "--peer-port", "9"])
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 2
    assert f"UDP port {port}" in err
    assert "already in use" in err
    assert "Traceback" not in err


def test_batched_process_vehicles_answer_on_their_own_ports(vehicle, client):
    clients = [client() for _ in range(3)]
    args = ["--instance", "20", "--count", "3", "--speedup", "2"]
    for k, c in enumerate(clients):
        args += ["--bind-port", "0", "--peer-port", str(c.port), "--home-ned", f"0,{4 * k},0"]
    vp = vehicle(*args)
    assert len({v["bind"] for v in vp.ready["vehicles"]}) == 3
    for k, c in enumerate(clients):
        for _ in range(2):
            hb = c.heartbeat()
            assert hb.get_srcSystem() == 21 + k
        pos = c.position(21 + k)
        assert (pos.x, pos.y, pos.z) == pytest.approx((0.0, 4.0 * k, 0.0), abs=1e-3)
    c1 = clients[1]
    assert c1.command(22, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert c1.command(22, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED
    assert c1.recv("LOCAL_POSITION_NED", 5, lambda m: m.z < -2.0) is not None
    for k in (0, 2):
        hb = clients[k].heartbeat(21 + k)
        assert not hb.base_mode & ARMED
        assert clients[k].position(21 + k).z == pytest.approx(0.0, abs=1e-3)
    # A command for sysid 22 sent to vehicle 21's port is ignored by 21 and not seen by 22.
    c0 = clients[0]
    c0.mav.command_long_send(22, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    assert c0.recv("COMMAND_ACK", 1.0) is None
    assert c1.heartbeat(22).custom_mode == HOLD


def test_shared_epoch_gives_one_clock_across_processes(vehicle, client):
    epoch = time.monotonic() - 5.0
    ca, cb = client(), client()
    vehicle("--bind-port", "0", "--peer-port", str(ca.port), "--epoch", repr(epoch),
            "--speedup", "1.5")
    vehicle("--bind-port", "0", "--peer-port", str(cb.port), "--epoch", repr(epoch),
            "--speedup", "1.5", "--instance", "1")
    assert ca.heartbeat(1) is not None  # the clients learn where the vehicles are
    assert cb.heartbeat(2) is not None
    for k, (c, sysid) in enumerate(((ca, 1), (cb, 2), (ca, 1), (cb, 2))):
        # A TIMESYNC request is answered with the vehicle's clock at reception, which lies
        # between our send and our receive: on the shared clock, 1.5 x (wall - epoch).
        sent = time.monotonic()
        c.mav.timesync_send(0, 1000 + k)
        reply = c.recv("TIMESYNC", 3, lambda m, k=k: m.ts1 == 1000 + k)
        got = time.monotonic()
        assert reply is not None
        assert 1.5 * (sent - epoch) - 1e-3 <= reply.tc1 * 1e-9 <= 1.5 * (got - epoch) + 1e-3
        # Telemetry is stamped with the simulated time the bank reached: never ahead of it.
        m = c.position(sysid)
        assert m.time_boot_ms / 1000.0 <= 1.5 * (time.monotonic() - epoch) + 1e-3


def _free_block(n: int, start: int) -> int:
    """First of n consecutive free loopback UDP ports at or above ``start``."""
    for base in range(start, start + 9000, 97):
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise AssertionError("no free block of UDP ports")


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def test_sim_fleet_starts_n_vehicles_and_stops_them_all(spawn):
    bind_base = _free_block(4, 41000)
    peer_base = _free_block(4, 51000)
    proc = spawn(["--count", "4", "--per-process", "2", "--speedup", "2", "--",
                  "--api-bind-base", str(bind_base), "--api-peer-base", str(peer_base)],
                 module="sim_vehicle.fleet")
    ready = [json.loads(proc.stdout.readline()) for _ in range(4)]
    assert [v["sysid"] for v in ready] == [1, 2, 3, 4]
    assert {v["bind"] for v in ready} == {f"127.0.0.1:{bind_base + k}" for k in range(4)}
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{peer_base + 3}")
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
    finally:
        conn.close()
    assert hb is not None
    assert hb.get_srcSystem() == 4
    children = _children(proc.pid)
    assert len(children) == 2
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(15) == 0
    for pid in children:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_example_client_flies_its_square(vehicle, client, spawn):
    from pathlib import Path

    port = _free_block(1, 45000)
    vehicle("--bind-port", "0", "--peer-port", str(port), "--speedup", "2")
    example = Path(__file__).parents[2] / "examples" / "offboard_position_ned.py"
    proc = spawn([str(example), "--connect", f"udpin:127.0.0.1:{port}", "--side", "3"],
                 module=None)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, out + err
    assert out.count("reached") == 5
    assert "landed and disarmed" in out


def test_command_int_timesync_ping_and_an_extra_gcs_peer(vehicle, client):
    gcs = client(source_system=254)
    c, _, sysid = connect(vehicle, client, "--gcs", f"udpout:127.0.0.1:{gcs.port}")
    assert gcs.heartbeat() is not None  # the --gcs peer gets the telemetry too
    assert gcs.position(sysid) is not None
    c.drain()
    c.mav.command_int_send(sysid, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_SET_MODE, 0,
                           0, 1, 3, 0, 0, 0, 0, 0)
    ack = c.recv("COMMAND_ACK", 2, lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
    assert ack.result == ACCEPTED
    assert custom_mode(c, sysid, POSCTL) is not None
    c.mav.timesync_send(0, 123456789)
    reply = c.recv("TIMESYNC", 2, lambda m: m.ts1 == 123456789)
    assert reply is not None
    assert reply.tc1 > 0
    c.mav.ping_send(777, 5, 0, 0)
    pong = c.recv("PING", 2, lambda m: m.seq == 5)
    assert (pong.time_usec, pong.target_system) == (777, 255)
