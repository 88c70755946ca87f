"""Byte transports that carry MAVLink frames: UDP (in/out), TCP and serial, on asyncio.

A transport frames and parses only; routing is :mod:`gcs.link.network`'s job. Each transport
delivers every parsed message to one ``on_message(transport, address, msg)`` callback and
sends with :meth:`Transport.send_to` (one peer address) or :meth:`Transport.broadcast`
(every peer it knows). That is the difference from pymavlink's ``udpin``, which sends every
message to every address it has seen: on one shared port carrying many vehicles, a setpoint
meant for one vehicle goes only to the address that vehicle speaks from.

UDP datagrams hold whole frames, so each peer address has its own parser and leftover bytes
of a truncated frame are dropped instead of being glued to the next datagram. TCP and serial
are byte streams and keep their partial frames.

URLs (pymavlink-style): ``udpin:HOST:PORT`` (bind, learn peers; ``udp:`` is the same),
``udpout:HOST:PORT`` (send to a fixed peer), ``tcp:HOST:PORT`` (client), ``tcpin:HOST:PORT``
(server; each client a peer), ``/dev/ttyACM0:57600`` (no baud: 115200) or
``serial:/dev/ttyACM0:57600``. Port 0 binds an ephemeral port (see ``UdpTransport.local_address``).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from gcs.errors import UserError
from gcs.link.mavlink_env import mavlink, new_parser

log = logging.getLogger(__name__)

Address = tuple[str, int] | str  # (host, port) for UDP; the URL for stream transports
OnMessage = Callable[["Transport", Address, mavlink.MAVLink_message], None]


class Scheme(Enum):
    UDPIN = "udpin"
    UDPOUT = "udpout"
    TCP = "tcp"
    TCPIN = "tcpin"
    SERIAL = "serial"


DEFAULT_BAUD = 115200  # pymavlink's default when a serial URL has no baud rate


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection URL."""

    url: str
    scheme: Scheme
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0


def parse_url(url: str) -> ConnectionSpec:
    """Parse a pymavlink-style URL; :class:`UserError` naming the URL when it is malformed."""
    text = url.strip()
    head, _, rest = text.partition(":")
    if head in ("udp", "udpin", "udpout", "tcp", "tcpin"):
        host, _, port_text = rest.rpartition(":")
        if not host or not port_text.isdigit() or not 0 <= int(port_text) < 65536:
            raise UserError(f"connection URL {url!r}: expected {head}:HOST:PORT")
        scheme = {"udp": Scheme.UDPIN, "udpin": Scheme.UDPIN, "udpout": Scheme.UDPOUT,
                  "tcp": Scheme.TCP, "tcpin": Scheme.TCPIN}[head]
        return ConnectionSpec(text, scheme, host=host, port=int(port_text))
    device_part = rest if head == "serial" else text
    device, colon, baud_text = device_part.rpartition(":")
    if not colon:
        device, baud_text = device_part, str(DEFAULT_BAUD)
    if device.startswith("/dev/") or device.upper().startswith("COM"):
        if not baud_text.isdigit() or int(baud_text) <= 0:
            raise UserError(
                f"connection URL {url!r}: expected DEVICE[:BAUD], e.g. /dev/ttyACM0:57600")
        return ConnectionSpec(text, Scheme.SERIAL, device=device, baud=int(baud_text))
    raise UserError(f"connection URL {url!r}: unknown scheme (use udpin:, udpout:, tcp:, "
                    "tcpin: or /dev/...[:BAUD])")


class TransportStats:
    """Counters of one transport (bytes and frames, both ways)."""

    __slots__ = ("bad_frames", "bytes_in", "bytes_out", "dropped_bytes", "messages_in",
                 "messages_out", "send_errors")

    def __init__(self) -> None:
        self.bytes_in = self.bytes_out = self.messages_in = self.messages_out = 0
        self.bad_frames = self.dropped_bytes = self.send_errors = 0


class Transport:
    """Base class. Subclasses implement :meth:`open`, :meth:`_write` and :meth:`close`."""

    def __init__(self, spec: ConnectionSpec) -> None:
        self.spec = spec
        self.stats = TransportStats()
        self._on_message: OnMessage | None = None
        self._before_read: Callable[[], None] | None = None

    @property
    def name(self) -> str:
        return self.spec.url

    def attach(self, on_message: OnMessage,
               before_read: Callable[[], None] | None = None) -> None:
        """Set the callback that receives every parsed message (runs on the event loop), and
        ``before_read``, called before each datagram or chunk is parsed: the setpoint stream
        serves a passed send deadline there, so a burst of inbound telemetry (one datagram per
        socket per loop iteration: 100 sockets make a long iteration) cannot delay it."""
        self._on_message = on_message
        self._before_read = before_read

    async def open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def peers(self) -> list[Address]:
        raise NotImplementedError

    def send_to(self, buf: bytes, address: Address) -> None:
        """Send one frame to one peer."""
        raise NotImplementedError

    def broadcast(self, buf: bytes) -> None:
        """Send one frame to every known peer (e.g. the GCS HEARTBEAT)."""
        for address in self.peers():
            self.send_to(buf, address)

    def _deliver(self, parser: mavlink.MAVLink, data: bytes, address: Address) -> None:
        if self._before_read is not None:
            self._before_read()
        self.stats.bytes_in += len(data)
        msg = parser.parse_char(data)
        callback = self._on_message
        while msg is not None:
            if msg.get_type() == "BAD_DATA" or msg.get_msgId() < 0:
                self.stats.bad_frames += 1
            else:
                self.stats.messages_in += 1
                if callback is not None:
                    callback(self, address, msg)
            msg = parser.parse_char(b"")


class UdpTransport(Transport, asyncio.DatagramProtocol):
    """UDP: ``udpin`` binds and learns peers from what arrives; ``udpout`` has one fixed peer.

    A socket that cannot bind (port in use) raises :class:`UserError` naming the URL.
    """

    def __init__(self, spec: ConnectionSpec) -> None:
        Transport.__init__(self, spec)
        self._transport: asyncio.DatagramTransport | None = None
        self._parsers: dict[Address, mavlink.MAVLink] = {}
        self._remote: Address | None = None
        if spec.scheme is Scheme.UDPOUT:
            self._remote = (spec.host, spec.port)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            if self.spec.scheme is Scheme.UDPIN:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: self, local_addr=(self.spec.host, self.spec.port))
            else:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: self, local_addr=("127.0.0.1" if self.spec.host in (
                        "127.0.0.1", "localhost") else "0.0.0.0", 0))
        except OSError as exc:
            raise UserError(f"connection {self.spec.url!r}: cannot open UDP socket: {exc}") from exc
        self._transport = transport

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port) of the socket."""
        assert self._transport is not None, "transport not open"
        return self._transport.get_extra_info("sockname")[:2]

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def peers(self) -> list[Address]:
        if self._remote is not None:
            return [self._remote]
        return list(self._parsers)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        address = (addr[0], addr[1])
        parser = self._parsers.get(address)
        if parser is None:
            parser = self._parsers[address] = new_parser()
        self._deliver(parser, data, address)
        leftover = parser.buf_len()
        if leftover:
            self.stats.dropped_bytes += leftover
            parser.buf = bytearray()
            parser.buf_index = 0

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable (the peer is gone) arrives here on Linux; not fatal.
        self.stats.send_errors += 1
        log.debug("%s: %s", self.spec.url, exc)

    def send_to(self, buf: bytes, address: Address) -> None:
        if self._transport is None:
            self.stats.send_errors += 1
            return
        self._transport.sendto(buf, address)  # type: ignore[arg-type]
        self.stats.messages_out += 1
        self.stats.bytes_out += len(buf)


def make_transport(url: str | ConnectionSpec) -> Transport:
    """The transport for a URL (not yet open: ``await transport.open()``)."""
    from gcs.link.stream_transports import SerialTransport, TcpServerTransport, TcpTransport

    spec = url if isinstance(url, ConnectionSpec) else parse_url(url)
    if spec.scheme in (Scheme.UDPIN, Scheme.UDPOUT):
        return UdpTransport(spec)
    if spec.scheme is Scheme.TCP:
        return TcpTransport(spec)
    if spec.scheme is Scheme.TCPIN:
        return TcpServerTransport(spec)
    return SerialTransport(spec)
