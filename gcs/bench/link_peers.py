"""Peer processes of ``gcs bench link`` (run as ``python -m gcs.bench.link_peers ...``).

``probe``: plays K vehicles (sysids given) with bare sockets: each socket sends HEARTBEAT
(1 Hz) and LOCAL_POSITION_NED (30 Hz) to its ground-station port, and stamps every datagram
it receives with ``time.monotonic_ns()`` right after ``recvfrom`` returns (before parsing).
With ``--raw-port`` (and no vehicles) it receives the raw pymavlink sender's datagrams
instead and stamps them the same way: the bench runs it as a process of its own, so both paths
end in the same receiver code, each in a receiver that sleeps between its datagrams (in one
shared receiver, whichever datagram arrived first paid for waking it up). On SIGTERM it writes
``{"received": {name: [[seq, msgid, t_ns], ...]}}`` as JSON.

``emulate``: plays many vehicles the same way (HEARTBEAT + 30 Hz position each) and drains
what comes back without stamping it: the ground station's full inbound load.

``raw``: the peer: pymavlink's own ``mavutil`` ``udpout`` connection sending
SET_POSITION_TARGET_LOCAL_NED at ``rate`` Hz on absolute deadlines (optionally on a given
phase: the ground station's tick grid, so both meet the same burst of traffic), stamping
``time.monotonic_ns()`` immediately before each ``..._send``; writes
``[[seq, t_ns, lateness_s], ...]`` (lateness: wake-up time − deadline, as the stream's ticks).

Both loops are bounded by ``--seconds``. ``CLOCK_MONOTONIC`` is system-wide on Linux, so stamps
from different processes compare directly.
"""

from __future__ import annotations

import argparse
import json
import selectors
import signal
import socket
import sys
import time
from pathlib import Path

from gcs.link.mavlink_env import mavlink, mavutil

POS_HZ = 30.0


def _stop_flag() -> list[bool]:
    flag = [False]

    def on_signal(*_: object) -> None:
        flag[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return flag


class _Vehicles:
    """Bare-socket vehicles: HEARTBEAT at 1 Hz and LOCAL_POSITION_NED at 30 Hz each, on
    absolute deadlines (a late loop skips ahead, it does not burst)."""

    def __init__(self, sysids: list[int], gcs_ports: list[int],
                 sel: selectors.BaseSelector) -> None:
        self.items = []
        for sysid, port in zip(sysids, gcs_ports, strict=True):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
            self.items.append((sock, mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1),
                               ("127.0.0.1", port)))
            sel.register(sock, selectors.EVENT_READ, f"vehicle{sysid}")
        self.start = time.monotonic()
        self.next_hb = self.next_pos = self.start

    def _send_all(self, make) -> None:
        for sock, mav, to in self.items:
            sock.sendto(make().pack(mav), to)
            mav.seq = (mav.seq + 1) % 256

    def send_due(self, now: float) -> float:
        """Send what is due at ``now``; return the time of the next deadline."""
        if now >= self.next_hb:
            self._send_all(lambda: mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_STANDBY, 3))
            self.next_hb += 1.0
        if now >= self.next_pos:
            boot_ms = int((now - self.start) * 1000)
            self._send_all(lambda: mavlink.MAVLink_local_position_ned_message(
                boot_ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0))
            self.next_pos += 1.0 / POS_HZ
            if self.next_pos < now:
                self.next_pos = now + 1.0 / POS_HZ
        return min(self.next_hb, self.next_pos)


def _serve(args: argparse.Namespace, sel: selectors.BaseSelector, vehicles: _Vehicles,
           on_datagram) -> None:
    """The loop of both roles, bounded by ``args.seconds`` and SIGTERM."""
    stop = _stop_flag()
    print("ready", flush=True)
    while not stop[0] and time.monotonic() - vehicles.start < args.seconds:
        wake = vehicles.send_due(time.monotonic())
        for key, _ in sel.select(max(0.0, wake - time.monotonic())):
            while True:
                try:
                    data = key.fileobj.recv(65536)
                except BlockingIOError:
                    break
                on_datagram(key.data, data, time.monotonic_ns())


def probe(args: argparse.Namespace) -> None:
    sel = selectors.DefaultSelector()
    vehicles = _Vehicles(args.sysid, args.gcs_port, sel)
    if args.raw_port is not None:
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.bind(("127.0.0.1", args.raw_port))
        raw.setblocking(False)
        sel.register(raw, selectors.EVENT_READ, "raw")
    received: dict[str, list] = {key.data: [] for key in sel.get_map().values()}
    parser = {name: mavlink.MAVLink(None) for name in received}
    for p in parser.values():
        p.robust_parsing = True

    def on_datagram(name: str, data: bytes, t_ns: int) -> None:
        for m in parser[name].parse_buffer(data) or []:
            received[name].append([m.get_seq(), m.get_msgId(), t_ns])

    _serve(args, sel, vehicles, on_datagram)
    Path(args.out).write_text(json.dumps({"received": received}), encoding="utf-8")


def emulate(args: argparse.Namespace) -> None:
    """Play vehicles; drain what comes back unparsed. No stamps: the latency probes live in
    their own, lightly loaded process."""
    sel = selectors.DefaultSelector()
    _serve(args, sel, _Vehicles(args.sysid, args.gcs_port, sel), lambda *_: None)


def raw_sender(args: argparse.Namespace) -> None:
    stop = _stop_flag()
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{args.raw_port}", source_system=254,
                                      source_component=190, dialect="common")
    mask = 0b0000110000000000  # position + velocity + acceleration, no yaw/yaw rate
    sent = []
    period = 1.0 / args.rate
    start = time.monotonic()
    deadline = start + period
    if args.phase_s is not None:  # send on the ground station's tick grid (+ phase)
        deadline = start + (args.phase_s - start) % period
    while not stop[0] and time.monotonic() - start < args.seconds:
        time.sleep(max(0.0, deadline - time.monotonic()))
        seq = conn.mav.seq
        t_ns = time.monotonic_ns()
        late_s = t_ns * 1e-9 - deadline  # the same measure as the stream's tick lateness
        conn.mav.set_position_target_local_ned_send(
            int((time.monotonic() - start) * 1000), 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask,
            1.0, 2.0, -3.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0)
        sent.append([seq, t_ns, late_s])
        deadline += period
    Path(args.out).write_text(json.dumps(sent), encoding="utf-8")
    conn.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gcs.bench.link_peers")
    sub = p.add_subparsers(dest="role", required=True)
    pr = sub.add_parser("probe")
    pr.add_argument("--sysid", type=int, action="append", default=[])
    pr.add_argument("--gcs-port", type=int, action="append", default=[])
    pr.add_argument("--raw-port", type=int, default=None)
    pr.add_argument("--seconds", type=float, required=True)
    pr.add_argument("--out", required=True)
    em = sub.add_parser("emulate")
    em.add_argument("--sysid", type=int, action="append", required=True)
    em.add_argument("--gcs-port", type=int, action="append", required=True)
    em.add_argument("--seconds", type=float, required=True)
    rs = sub.add_parser("raw")
    rs.add_argument("--raw-port", type=int, required=True)
    rs.add_argument("--rate", type=float, default=20.0)
    rs.add_argument("--phase-s", type=float, default=None,
                    help="a time.monotonic() on the send grid (default: start + period)")
    rs.add_argument("--seconds", type=float, required=True)
    rs.add_argument("--out", required=True)
    args = p.parse_args(argv)
    {"probe": probe, "emulate": emulate, "raw": raw_sender}[args.role](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
