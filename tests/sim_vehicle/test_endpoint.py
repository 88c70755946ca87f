"""Endpoint (UDP socket of one vehicle) in-process, with real loopback sockets and a real bank.

Bundling of frames into datagrams, replies to the requester only, learned peers, the port-clash
error. Budget < 2 s."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_vehicle.autopilot.autopilot import Autopilot, VehicleConfig
from sim_vehicle.autopilot.endpoint import MAX_LEARNED, MTU_BYTES, Endpoint
from sim_vehicle.autopilot.ports import PortError
from sim_vehicle.core import VehicleBank
from sim_vehicle.params import load_airframe


@pytest.fixture
def endpoint():
    airframe = load_airframe()
    bank = VehicleBank(airframe, np.zeros((1, 3)))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(1.0)
    ap = Autopilot(VehicleConfig(4, np.zeros(3)), airframe, bank.snapshot(0), 0.0)
    ep = Endpoint(ap, ("127.0.0.1", 0), [sink.getsockname()])
    yield ep, sink, bank
    ep.close()
    sink.close()


def _parse_all(data: bytes) -> list:
    mav = mavlink.MAVLink(None)
    return mav.parse_buffer(data) or []


def test_one_tick_of_telemetry_leaves_in_few_datagrams_below_the_mtu(endpoint):
    ep, sink, _ = endpoint
    ep.flush()  # the boot tick queued one of every stream
    sizes, kinds = [], []
    sink.settimeout(0.2)
    while True:
        try:
            data = sink.recv(65535)
        except TimeoutError:
            break
        sizes.append(len(data))
        kinds += [m.get_type() for m in _parse_all(data)]
    assert len(kinds) >= 12  # HEARTBEAT, SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED, ...
    assert "HEARTBEAT" in kinds
    assert "LOCAL_POSITION_NED" in kinds
    assert len(sizes) < len(kinds)  # several frames per datagram
    assert max(sizes) <= MTU_BYTES


def test_replies_go_to_the_requester_and_requesters_become_peers(endpoint):
    ep, sink, bank = endpoint
    ep.flush()
    sink.settimeout(0.2)
    while True:
        try:
            sink.recv(65535)
        except TimeoutError:
            break
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.settimeout(1.0)
    try:
        gcs = mavlink.MAVLink(None, 255, 190)
        req = gcs.param_request_read_encode(5, 1, b"COM_OF_LOSS_T", -1).pack(gcs)
        other.sendto(req, ep.bound)
        deadline = time.monotonic() + 1.0
        while ep.receive(0.1) == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        ep.flush()
        reply = _parse_all(other.recv(65535))
        assert [m.get_type() for m in reply] == ["PARAM_VALUE"]
        assert reply[0].get_srcSystem() == 5
        sink.settimeout(0.2)
        with pytest.raises(TimeoutError):  # the configured peer did not get the reply
            sink.recv(65535)
        assert other.getsockname() in ep.peers  # learned: it now gets telemetry too
        ep.autopilot.tick(1.0, bank.snapshot(0))  # the next HEARTBEAT is due at t = 1 s
        ep.flush()
        assert any(m.get_type() == "HEARTBEAT" for m in _parse_all(other.recv(65535)))
    finally:
        other.close()


def test_learned_peers_are_bounded(endpoint):
    ep, _, _ = endpoint
    for k in range(MAX_LEARNED + 5):
        ep._learn(("127.0.0.1", 40000 + k))
    assert len(ep.peers) == 1 + MAX_LEARNED
    assert ("127.0.0.1", 40000 + MAX_LEARNED + 4) in ep.peers
    assert ("127.0.0.1", 40000) not in ep.peers


def test_a_bound_port_is_refused_with_its_number(endpoint):
    ep, _, bank = endpoint
    port = ep.bound[1]
    ap = Autopilot(VehicleConfig(7, np.zeros(3)), load_airframe(), bank.snapshot(0), 0.0)
    with pytest.raises(PortError, match=f"instance 7: UDP port {port} on 127.0.0.1 is already"):
        Endpoint(ap, ("127.0.0.1", port), [])
