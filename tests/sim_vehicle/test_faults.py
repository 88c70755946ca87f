"""Fault inputs (``sim-vehicle --fault-port``) over real UDP, one sim-vehicle process each.

The vehicle sends its telemetry to a raw socket of the test (its peer); PING requests (target 0)
from that socket are answered to it, each in its own datagram (the endpoint flushes right after
a receive), so a PING round trip crosses the fault twice. Speedup 1: simulated = wall seconds.
Budget ~30 s."""

from __future__ import annotations

import json
import math
import socket
import statistics
import time

import pytest
from conftest import start_process, stop_by_pid
from pymavlink.dialects.v20 import common as mavlink

pytestmark = pytest.mark.integration


class Peer:
    """The vehicle's peer: receives its telemetry, sends PINGs, talks to the fault port."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.faults = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.faults.bind(("127.0.0.1", 0))
        self.proc = None
        self.ready: dict = {}

    def start(self, *args: str, count: int = 1) -> None:
        ports = ["--bind-port", "0", "--peer-port", str(self.port)] * count
        self.proc = start_process([*ports, "--count", str(count), "--fault-port", "0", *args])
        self.ready = json.loads(self.proc.stdout.readline())
        self.binds = [("127.0.0.1", int(v["bind"].rsplit(":", 1)[1]))
                      for v in self.ready["vehicles"]]

    def fault(self, request: dict | bytes) -> dict:
        data = request if isinstance(request, bytes) else json.dumps(request).encode()
        self.faults.sendto(data, ("127.0.0.1", self.ready["fault_port"]))
        self.faults.settimeout(3.0)
        return json.loads(self.faults.recv(4096))

    def datagrams(self, seconds: float) -> list[tuple[float, bytes]]:
        """Everything that arrives in ``seconds`` (wall), with arrival times."""
        out, end = [], time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                break
            out.append((time.monotonic(), data))
        return out

    def ping(self, seq: int, wait_s: float, k: int = 0) -> float | None:
        """Round trip of one PING to vehicle ``k`` [s], None if no reply within ``wait_s``."""
        t0 = time.monotonic()
        self.sock.sendto(self.mav.ping_encode(int(t0 * 1e6), seq, 0, 0).pack(self.mav),
                         self.binds[k])
        for t, data in self.datagrams_until(t0 + wait_s):
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "PING" and m.seq == seq and m.target_system == 255:
                    return t - t0
        return None

    def param_set(self, sysid: int, name: str, value: float) -> None:
        msg = self.mav.param_set_encode(sysid, 1, name.encode(), value,
                                        mavlink.MAV_PARAM_TYPE_REAL32)
        self.sock.sendto(msg.pack(self.mav), self.binds[0])

    def param_read(self, sysid: int, name: str, wait_s: float = 1.0) -> float | None:
        msg = self.mav.param_request_read_encode(sysid, 1, name.encode(), -1)
        self.sock.sendto(msg.pack(self.mav), self.binds[0])
        for _, data in self.datagrams_until(time.monotonic() + wait_s):
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    return m.param_value
        return None

    def datagrams_until(self, end: float):
        while (left := end - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                return
            yield time.monotonic(), data

    def close(self) -> None:
        if self.proc is not None:
            stop_by_pid(self.proc, 15)
        self.sock.close()
        self.faults.close()


@pytest.fixture
def peer():
    p = Peer()
    yield p
    p.close()


def test_ready_line_reports_the_fault_port_bound_on_loopback(peer):
    peer.start("--instance", "40")
    port = peer.ready["fault_port"]
    assert isinstance(port, int)
    assert port > 0
    assert peer.fault({"op": "clear", "instance": 40}) == {"ok": True, "op": "clear",
                                                           "instance": 40}


def test_silence_stops_telemetry_and_input_for_its_duration_then_resumes(peer):
    peer.start("--instance", "41")
    assert peer.datagrams(0.5)  # telemetry flows
    assert peer.ping(1, 1.0) is not None
    ack = peer.fault({"op": "silence", "instance": 41, "duration_s": 3.0})
    t_ack = time.monotonic()
    assert ack["ok"] is True
    assert peer.ping(2, 1.0) is None  # no reply
    peer.param_set(42, "MIS_TAKEOFF_ALT", 7.0)  # nothing in: this never arrives
    got = peer.datagrams(4.0)
    assert got, "telemetry never resumed"
    gap = got[0][0] - t_ack
    # Never early (but for the ack's own latency, 50 ms); late by the first tick after the
    # silence, which load delays (measured 3.04-3.14 s at load ~8 on this 2-core box): the
    # upper bound tells "resumed after its duration" from "stayed silent", half a period on.
    assert 3.0 - 0.05 <= gap < 3.0 + 0.5, gap
    assert peer.ping(3, 1.0) is not None
    assert peer.param_read(42, "MIS_TAKEOFF_ALT") == pytest.approx(2.5)  # the default, unset
    peer.param_set(42, "MIS_TAKEOFF_ALT", 7.0)  # after the silence it does arrive
    assert peer.param_read(42, "MIS_TAKEOFF_ALT") == pytest.approx(7.0)


def test_kill_ends_the_vehicle_for_good_and_leaves_the_others(peer):
    peer.start("--instance", "42", count=2)
    assert peer.fault({"op": "kill", "instance": 42})["ok"] is True
    peer.datagrams(0.5)  # what both sent before the kill (our socket's backlog)
    seen = set()
    for _, data in peer.datagrams(2.0):
        seen |= {m.get_srcSystem() for m in peer.parser.parse_buffer(data) or []}
    assert seen == {44}  # instance 43 (sysid 44) flies on; 42 (sysid 43) sends nothing
    assert peer.ping(4, 1.0, k=1) is not None  # the other vehicle answers
    again = peer.fault({"op": "clear", "instance": 42})
    assert again["ok"] is False
    assert "instance 42: was killed" in again["error"]
    assert peer.proc.poll() is None


def test_drop_share_both_ways_is_within_a_binomial_bound(peer):
    # A PING survives an inbound and an outbound draw: reply probability (1 - share)^2 = 0.64.
    # n = 400 round trips: sd = sqrt(0.64 * 0.36 / 400) = 0.024; bound ±4 sd = ±0.096
    # (false alarm ~6e-5). Dropping one direction only would give 0.8, 6.7 sd away.
    peer.start("--instance", "45", "--fault-seed", "7")
    assert peer.fault({"op": "drop", "instance": 45, "share": 0.2, "duration_s": 60})["ok"]
    n = 400
    answered: set[int] = set()

    def collect(seconds: float) -> None:  # reading all the while: a full socket buffer drops
        for _, data in peer.datagrams_until(time.monotonic() + seconds):
            answered.update(m.seq for m in peer.parser.parse_buffer(data) or []
                            if m.get_type() == "PING" and m.target_system == 255)

    for k in range(n):  # requests 5 ms apart, every reply counted however late
        peer.sock.sendto(peer.mav.ping_encode(k, 100 + k, 0, 0).pack(peer.mav), peer.binds[0])
        collect(0.005)
    collect(2.0)
    p = len(answered & set(range(100, 100 + n))) / n
    assert abs(p - 0.64) <= 4 * math.sqrt(0.64 * 0.36 / n), p
    assert peer.fault({"op": "clear", "instance": 45})["ok"]
    assert sum(peer.ping(1000 + k, 0.2) is not None for k in range(20)) == 20


def test_delay_holds_each_datagram_both_ways(peer):
    peer.start("--instance", "46")
    before = statistics.median(peer.ping(k, 1.0) for k in range(10))
    assert before < 0.05
    assert peer.fault({"op": "delay", "instance": 46, "delay_s": 0.2, "duration_s": 30})["ok"]
    peer.datagrams(0.5)  # drain what was in flight
    rtts = [peer.ping(200 + k, 1.5) for k in range(10)]
    assert all(r is not None for r in rtts)
    rtt = statistics.median(rtts)
    # Never early: 0.2 s in + 0.2 s out. Each release waits for the next tick, which a loaded
    # machine delays (measured 0.46-0.58 s at load ~8 on this 2-core box), so the upper bound
    # only tells one delay per direction from two (0.8 s): below the midpoint, 0.6 s.
    assert 0.4 <= rtt < 0.6, (rtt, before)
    assert peer.fault({"op": "clear", "instance": 46})["ok"]
    peer.datagrams(0.6)  # the held ones leave
    after = statistics.median(peer.ping(300 + k, 1.0) for k in range(10))
    assert after < 0.2, after  # nearer the undelayed trip than the delayed 0.4 s


@pytest.mark.parametrize(("request_", "fragment"), [
    (b"not json", "not a JSON object"),
    (b"[1, 2]", "not a JSON object: list"),
    ({"op": "explode", "instance": 47}, "op = 'explode'"),
    ({"op": "silence", "instance": 9, "duration_s": 1}, "instance = 9: not a vehicle"),
    ({"op": "silence", "instance": "47", "duration_s": 1}, "instance = '47'"),
    ({"op": "silence", "instance": 47}, "duration_s = None"),
    ({"op": "silence", "instance": 47, "duration_s": -1}, "duration_s = -1"),
    ({"op": "drop", "instance": 47, "share": 1.5, "duration_s": 1}, "share = 1.5"),
    ({"op": "delay", "instance": 47, "delay_s": "x", "duration_s": 1}, "delay_s = 'x'"),
    ({"op": "kill", "instance": 47, "duration_s": 1}, "duration_s = 1: not a field of op"),
])
def test_bad_requests_get_an_error_naming_the_field_and_the_vehicle_runs_on(
        peer, request_, fragment):
    peer.start("--instance", "47")
    reply = peer.fault(request_)
    assert reply["ok"] is False
    assert fragment in reply["error"], reply
    assert peer.proc.poll() is None
    assert peer.ping(5, 1.0) is not None
