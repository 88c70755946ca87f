"""The UDP socket of one vehicle: bind (never shared), receive, parse, send to peers.

The socket is bound without SO_REUSEADDR, so a second vehicle on the same port fails at start
with a :class:`PortError` naming the port, instead of silently sharing it. Peers are the
configured destinations (the API peer 14540+i, ``--gcs`` URLs) plus up to ``MAX_LEARNED``
addresses that sent us valid MAVLink (as PX4 answers whoever talks to it). Replies to a request
go to the requester only; telemetry and STATUSTEXT go to every peer.

Coalescing (as PX4's mavlink module, which fills a UDP datagram up to the MTU): everything the
autopilot queued since the last :meth:`Endpoint.flush` leaves, per destination, in as few
datagrams as fit, each at most ``MTU_BYTES``; a frame is never split across datagrams and the
order is kept. The receiver parses every frame of a datagram (gcs/link/transport.py).

Faults act **per datagram**: with fault inputs (``sim-vehicle --fault-port``), every datagram
in and out passes the vehicle's :class:`~sim_vehicle.faults.VehicleFaults` first (silence,
drop, delay), so a dropped outbound datagram loses every frame packed into it, as a lost
packet of a real link does, and a delayed one arrives whole and in order.
"""

from __future__ import annotations

import errno
import socket
from collections.abc import Callable

from sim_vehicle.autopilot.autopilot import Autopilot
from sim_vehicle.autopilot.ports import Peer, PortError
from sim_vehicle.faults import VehicleFaults

MAX_LEARNED = 8
MAX_DATAGRAMS_PER_READ = 256  # bounded work per wake-up
DATAGRAM_BYTES = 65535
# Largest datagram sent: below the 1500-byte Ethernet MTU less IP/UDP headers and tunnel
# overheads (VPN, PPPoE), so a datagram is never fragmented on a real network; PX4 packs
# frames up to its link's MTU in the same way. A MAVLink 2 frame is at most 280 bytes.
MTU_BYTES = 1400


class Endpoint:
    """One vehicle's non-blocking UDP socket and its peers."""

    def __init__(self, autopilot: Autopilot, bind: Peer, peers: list[Peer]) -> None:
        self.autopilot = autopilot
        self.peers: list[Peer] = list(dict.fromkeys(peers))
        self._configured = set(self.peers)
        self._learned: list[Peer] = []
        self.send_errors = 0
        self.datagrams_in = 0
        self.faults: VehicleFaults | None = None  # see attach_faults
        self._now_s: Callable[[], float] = lambda: 0.0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(bind)
        except OSError as exc:
            sock.close()
            instance = autopilot.config.instance
            if exc.errno == errno.EADDRINUSE:
                raise PortError(f"instance {instance}: UDP port {bind[1]} on {bind[0]} is "
                                "already in use (another sim-vehicle or PX4 SITL?)") from exc
            raise PortError(f"instance {instance}: cannot bind UDP {bind[0]}:{bind[1]}: "
                            f"{exc.strerror}") from exc
        sock.setblocking(False)
        self.sock = sock

    @property
    def bound(self) -> Peer:
        host, port = self.sock.getsockname()[:2]
        return host, port

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self, t_s: float) -> int:
        """Read every waiting datagram (bounded) and hand its messages to the autopilot."""
        n = 0
        while n < MAX_DATAGRAMS_PER_READ:
            try:
                data, addr = self.sock.recvfrom(DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP from an earlier send; nothing to read
                continue
            n += 1
            sender = (addr[0], addr[1])
            if self.faults is None:
                self._deliver(data, sender, t_s)
            else:
                for held, by in self.faults.inbound(t_s, data, sender):
                    self._deliver(held, by, t_s)
        self.datagrams_in += n
        return n

    def _deliver(self, data: bytes, sender: Peer, t_s: float) -> None:
        messages = self.autopilot.codec.parse_datagram(data)
        if messages:
            self._learn(sender)
        for msg in messages:
            self.autopilot.handle(msg, sender, t_s)

    def attach_faults(self, faults: VehicleFaults, now_s: Callable[[], float]) -> None:
        """Route every datagram through ``faults`` (sim_vehicle/faults.py) on clock ``now_s``."""
        self.faults = faults
        self._now_s = now_s

    def pump(self, t_s: float) -> None:
        """Deliver and send the datagrams a delay fault held until ``t_s``."""
        if self.faults is None:
            return
        for data, sender in self.faults.release_in(t_s):
            self._deliver(data, sender, t_s)
        for data, peer in self.faults.release_out(t_s):
            self._sendto(data, peer)

    def _learn(self, addr: Peer) -> None:
        if addr in self._configured or addr in self._learned:
            return
        if len(self._learned) >= MAX_LEARNED:
            old = self._learned.pop(0)
            self.peers.remove(old)
        self._learned.append(addr)
        self.peers.append(addr)

    def flush(self) -> None:
        """Send everything the autopilot queued, packed into datagrams per destination."""
        outbox = self.autopilot.outbox
        if not outbox:
            return
        pending: dict[Peer, bytearray] = {}
        for frame, to in outbox:
            for peer in (to,) if to is not None else self.peers:
                buf = pending.setdefault(peer, bytearray())
                if buf and len(buf) + len(frame) > MTU_BYTES:
                    self._send(buf, peer)
                    buf.clear()
                buf += frame
        outbox.clear()
        for peer, buf in pending.items():
            if buf:
                self._send(buf, peer)

    def _send(self, data: bytearray, peer: Peer) -> None:
        if self.faults is None:
            self._sendto(data, peer)
            return
        for out, to in self.faults.outbound(self._now_s(), data, peer):
            self._sendto(out, to)

    def _sendto(self, data: bytes | bytearray, peer: Peer) -> None:
        try:
            self.sock.sendto(data, peer)
        except OSError:  # e.g. ECONNREFUSED after an ICMP, ENOBUFS: drop it, count it
            self.send_errors += 1

    def close(self) -> None:
        self.sock.close()
