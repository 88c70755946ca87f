"""Peer processes of ``gcs bench link`` (run as ``python -m gcs.bench.link_peers ...``).

``probe``: plays K vehicles (sysids given) with bare sockets: each socket sends HEARTBEAT
(1 Hz) and LOCAL_POSITION_NED (30 Hz) to its ground-station port, and stamps every datagram
it receives with ``time.monotonic_ns()`` right after ``recvfrom`` returns (before parsing).
One more socket receives the raw pymavlink sender's datagrams and stamps them the same way,
so both paths end in the same receiver code. On SIGTERM it writes
``{"received": {name: [[seq, msgid, t_ns], ...]}}`` as JSON.

``raw``: the peer: pymavlink's own ``mavutil`` ``udpout`` connection sending
SET_POSITION_TARGET_LOCAL_NED at ``rate`` Hz on absolute deadlines, stamping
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


def probe(args: argparse.Namespace) -> None:
    stop = _stop_flag()
    sel = selectors.DefaultSelector()
    vehicles = []
    for sysid, port in zip(args.sysid, args.gcs_port, strict=True):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        vehicles.append((sysid, sock, mav, ("127.0.0.1", port)))
        sel.register(sock, selectors.EVENT_READ, f"vehicle{sysid}")
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", args.raw_port))
    raw.setblocking(False)
    sel.register(raw, selectors.EVENT_READ, "raw")
    received: dict[str, list] = {key.data: [] for key in sel.get_map().values()}
    parser = {name: mavlink.MAVLink(None) for name in received}
    for p in parser.values():
        p.robust_parsing = True
    start = time.monotonic()
    next_pos = next_hb = start
    print("ready", flush=True)
    while not stop[0] and time.monotonic() - start < args.seconds:
        now = time.monotonic()
        if now >= next_hb:
            for _, sock, mav, to in vehicles:
                sock.sendto(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_STANDBY,
                    3).pack(mav), to)
                mav.seq = (mav.seq + 1) % 256
            next_hb += 1.0
        if now >= next_pos:
            boot_ms = int((now - start) * 1000)
            for _, sock, mav, to in vehicles:
                sock.sendto(mavlink.MAVLink_local_position_ned_message(
                    boot_ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0).pack(mav), to)
                mav.seq = (mav.seq + 1) % 256
            next_pos += 1.0 / POS_HZ
        timeout = max(0.0, min(next_hb, next_pos) - time.monotonic())
        for key, _ in sel.select(timeout):
            while True:
                try:
                    data = key.fileobj.recv(65536)
                except BlockingIOError:
                    break
                t_ns = time.monotonic_ns()
                for m in parser[key.data].parse_buffer(data) or []:
                    received[key.data].append([m.get_seq(), m.get_msgId(), t_ns])
    Path(args.out).write_text(json.dumps({"received": received}), encoding="utf-8")


def raw_sender(args: argparse.Namespace) -> None:
    stop = _stop_flag()
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{args.raw_port}", source_system=254,
                                      source_component=190, dialect="common")
    mask = 0b0000110000000000  # position + velocity + acceleration, no yaw/yaw rate
    sent = []
    period = 1.0 / args.rate
    start = time.monotonic()
    deadline = start + period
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
    pr.add_argument("--sysid", type=int, action="append", required=True)
    pr.add_argument("--gcs-port", type=int, action="append", required=True)
    pr.add_argument("--raw-port", type=int, required=True)
    pr.add_argument("--seconds", type=float, required=True)
    pr.add_argument("--out", required=True)
    rs = sub.add_parser("raw")
    rs.add_argument("--raw-port", type=int, required=True)
    rs.add_argument("--rate", type=float, default=20.0)
    rs.add_argument("--seconds", type=float, required=True)
    rs.add_argument("--out", required=True)
    args = p.parse_args(argv)
    (probe if args.role == "probe" else raw_sender)(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
