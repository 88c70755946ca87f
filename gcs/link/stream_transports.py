"""Byte-stream transports: TCP client, TCP server and serial (see :mod:`gcs.link.transport`).

A byte stream keeps partial frames between reads (unlike a datagram); each peer has its own
parser. Everything runs on the event loop: TCP through asyncio streams, serial through
``loop.add_reader`` on the port's file descriptor.
"""

from __future__ import annotations

import asyncio
import logging

from gcs.errors import UserError
from gcs.link.mavlink_env import new_parser
from gcs.link.transport import Address, ConnectionSpec, Transport

log = logging.getLogger(__name__)


class _StreamTransport(Transport):
    """Shared logic of byte-stream transports (one peer, one parser)."""

    def __init__(self, spec: ConnectionSpec) -> None:
        super().__init__(spec)
        self._parser = new_parser()
        self._connected = False

    def peers(self) -> list[Address]:
        return [self.spec.url] if self._connected else []

    def _feed(self, data: bytes) -> None:
        self._deliver(self._parser, data, self.spec.url)

    def send_to(self, buf: bytes, address: Address) -> None:
        if not self._connected:
            self.stats.send_errors += 1
            return
        self._write(buf)
        self.stats.messages_out += 1
        self.stats.bytes_out += len(buf)

    def _write(self, buf: bytes) -> None:
        raise NotImplementedError


class TcpTransport(_StreamTransport):
    """TCP client (e.g. ArduPilot SITL's ``tcp:127.0.0.1:5760``); reconnects every second."""

    RECONNECT_S = 1.0

    def __init__(self, spec: ConnectionSpec) -> None:
        super().__init__(spec)
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task | None = None

    async def open(self) -> None:
        try:
            await self._connect()
        except OSError as exc:
            raise UserError(f"connection {self.spec.url!r}: cannot connect: {exc}") from exc
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def _connect(self) -> None:
        reader, writer = await asyncio.open_connection(self.spec.host, self.spec.port)
        self._reader, self._writer = reader, writer
        self._connected = True

    async def _run(self) -> None:
        while True:
            try:
                data = await self._reader.read(65536)
            except OSError:
                data = b""
            if data:
                self._feed(data)
                continue
            self._connected = False
            log.warning("%s: connection closed, retrying every %.0f s", self.spec.url,
                        self.RECONNECT_S)
            while not self._connected:
                await asyncio.sleep(self.RECONNECT_S)
                try:
                    await self._connect()
                except OSError:
                    continue

    def _write(self, buf: bytes) -> None:
        assert self._writer is not None
        self._writer.write(buf)

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._writer is not None:
            self._writer.close()
        self._connected = False


class SerialTransport(_StreamTransport):
    """Serial port through pyserial, read by the event loop (``add_reader`` on its fd)."""

    def __init__(self, spec: ConnectionSpec) -> None:
        super().__init__(spec)
        self._port = None

    async def open(self) -> None:
        try:
            import serial  # pyserial; optional
        except ImportError as exc:
            raise UserError(f"connection {self.spec.url!r}: pyserial is not installed") from exc
        try:
            self._port = serial.Serial(self.spec.device, self.spec.baud, timeout=0,
                                       write_timeout=0)
        except (OSError, serial.SerialException) as exc:
            raise UserError(f"connection {self.spec.url!r}: cannot open: {exc}") from exc
        asyncio.get_running_loop().add_reader(self._port.fileno(), self._readable)
        self._connected = True

    def _readable(self) -> None:
        data = self._port.read(self._port.in_waiting or 1)
        if data:
            self._feed(data)

    def _write(self, buf: bytes) -> None:
        import serial

        try:
            self._port.write(buf)
        except serial.SerialTimeoutException:
            self.stats.send_errors += 1  # output buffer full: the radio link is saturated

    def close(self) -> None:
        if self._port is not None:
            asyncio.get_running_loop().remove_reader(self._port.fileno())
            self._port.close()
            self._port = None
        self._connected = False


class TcpServerTransport(Transport):
    """``tcpin:HOST:PORT``: accepts clients; each connection is a peer with its own parser."""

    def __init__(self, spec: ConnectionSpec) -> None:
        super().__init__(spec)
        self._server: asyncio.base_events.Server | None = None
        self._writers: dict[Address, asyncio.StreamWriter] = {}

    async def open(self) -> None:
        try:
            self._server = await asyncio.start_server(self._client, self.spec.host,
                                                      self.spec.port)
        except OSError as exc:
            raise UserError(f"connection {self.spec.url!r}: cannot listen: {exc}") from exc

    @property
    def local_address(self) -> tuple[str, int]:
        assert self._server is not None, "transport not open"
        return self._server.sockets[0].getsockname()[:2]

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        address = (peer[0], peer[1])
        parser = new_parser()
        self._writers[address] = writer
        try:
            while data := await reader.read(65536):
                self._deliver(parser, data, address)
        except OSError:
            pass
        finally:
            self._writers.pop(address, None)
            writer.close()

    def peers(self) -> list[Address]:
        return list(self._writers)

    def send_to(self, buf: bytes, address: Address) -> None:
        writer = self._writers.get(address)
        if writer is None:
            self.stats.send_errors += 1
            return
        writer.write(buf)
        self.stats.messages_out += 1
        self.stats.bytes_out += len(buf)

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()
        if self._server is not None:
            self._server.close()
            self._server = None
