"""An in-memory datagram network that stands in for loopback UDP in unit tests.

:class:`MemoryNetwork` is a switch: endpoints bind ``(host, port)`` addresses (port 0 gets the
next free port from 40000 up, in order) and each ``sendto`` is one datagram, delivered whole
to the protocol bound at the destination by a callback on the running event loop — after
``latency_s`` (0: on the next loop iteration), in the order it was sent. Lost datagrams are
chosen by a ``loss`` predicate (see :func:`random_loss`) or :meth:`MemoryNetwork.drop_next`;
a datagram to an address nobody bound vanishes, as UDP does. Every datagram is logged
(:attr:`MemoryNetwork.log`), delivered or not: two runs of a scenario compare equal there.

:class:`MemoryUdpTransport` is the link's real :class:`~gcs.link.transport.UdpTransport`
(per-peer parsers, truncated-frame handling, peer learning) with its socket replaced by a
:class:`MemoryEndpoint`; ``MemoryNetwork.transport_factory`` is the ``transport_factory`` of
:class:`~gcs.link.network.Network` and :class:`~gcs.link.link.GroundLink`, so a ground link
opens its ``udpin:``/``udpout:`` URLs on the in-memory network instead of on sockets.
"""

from __future__ import annotations

import asyncio
import itertools
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gcs.errors import UserError
from gcs.link.transport import ConnectionSpec, Scheme, Transport, UdpTransport, parse_url

Addr = tuple[str, int]
FIRST_EPHEMERAL_PORT = 40000
_ANY_HOSTS = ("0.0.0.0", "")


@dataclass(frozen=True)
class Datagram:
    """One datagram on the in-memory network (``t_sent_s``: the loop's time at ``sendto``)."""

    seq: int  # network-wide send order, from 0
    t_sent_s: float
    src: Addr
    dst: Addr
    data: bytes
    dropped: bool = False  # lost by the loss model, or no endpoint at ``dst``


LossModel = Callable[[Datagram], bool]


def random_loss(ratio: float, seed: int) -> LossModel:
    """Drop each datagram with probability ``ratio``, from its own seeded generator."""
    if not 0.0 <= ratio <= 1.0:
        raise ValueError(f"loss ratio {ratio!r} must be in [0, 1]")
    rng = random.Random(seed)
    return lambda datagram: rng.random() < ratio


def _norm(address: Any) -> Addr:
    host, port = address[0], int(address[1])
    return ("127.0.0.1" if host == "localhost" else host, port)


class MemoryEndpoint(asyncio.DatagramTransport):
    """The socket of one bound address: ``sendto`` puts a datagram on the network."""

    def __init__(self, network: MemoryNetwork, protocol: asyncio.DatagramProtocol,
                 address: Addr, remote: Addr | None = None) -> None:
        super().__init__()
        self._network, self._protocol, self.address = network, protocol, address
        self._remote = remote
        self._closing = False

    @property
    def network(self) -> MemoryNetwork:
        """The network this endpoint is bound on."""
        return self._network

    def sendto(self, data: bytes, addr: Any = None) -> None:
        if self._closing:
            return
        target = addr if addr is not None else self._remote
        if target is None:
            raise ValueError("sendto without an address on an unconnected endpoint")
        self._network._send(self.address, _norm(target), bytes(data))

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        if name == "sockname":
            return self.address
        if name == "peername":
            return self._remote if self._remote is not None else default
        return default

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        if not self._closing:
            self._closing = True
            self._network._unbind(self)

    def abort(self) -> None:
        self.close()

    def get_protocol(self) -> asyncio.BaseProtocol:
        return self._protocol


class MemoryNetwork:
    """In-memory datagram switch (see the module doc). Use on one event loop."""

    def __init__(self, latency_s: float = 0.0, loss: LossModel | None = None) -> None:
        if not latency_s >= 0:
            raise ValueError(f"latency_s {latency_s!r} must be ≥ 0")
        self.latency_s = latency_s
        self.loss = loss
        self.log: list[Datagram] = []
        self._bound: dict[Addr, MemoryEndpoint] = {}
        self._ports = itertools.count(FIRST_EPHEMERAL_PORT)
        self._drop_next: list[tuple[int, Callable[[Datagram], bool]]] = []
        self._in_flight: deque[tuple[float, Datagram]] = deque()
        self._pump_handle: asyncio.Handle | None = None

    # ------------------------------------------------------------ binding
    def bind(self, protocol: asyncio.DatagramProtocol, address: Any = ("127.0.0.1", 0),
             remote: Any = None) -> MemoryEndpoint:
        """Bind ``protocol`` at ``address`` (port 0: the next free port); its endpoint.
        A taken address raises :class:`UserError`, like a socket's EADDRINUSE."""
        host, port = _norm(address)
        if port == 0:
            port = next(p for p in self._ports if (host, p) not in self._bound)
        key = (host, port)
        if key in self._bound:
            raise UserError(f"memory network: address {host}:{port} already in use")
        endpoint = MemoryEndpoint(self, protocol, key, None if remote is None else _norm(remote))
        self._bound[key] = endpoint
        protocol.connection_made(endpoint)
        return endpoint

    def _unbind(self, endpoint: MemoryEndpoint) -> None:
        if self._bound.get(endpoint.address) is endpoint:
            del self._bound[endpoint.address]
        endpoint.get_protocol().connection_lost(None)

    def _endpoint_at(self, dst: Addr) -> MemoryEndpoint | None:
        endpoint = self._bound.get(dst)
        if endpoint is None:
            for any_host in _ANY_HOSTS:
                endpoint = self._bound.get((any_host, dst[1]))
                if endpoint is not None:
                    break
        return endpoint

    # ------------------------------------------------------------ loss
    def drop_next(self, count: int = 1, where: Callable[[Datagram], bool] | None = None) -> None:
        """Lose the next ``count`` datagrams (that satisfy ``where``, if given)."""
        self._drop_next.append((count, where or (lambda d: True)))

    def _lost(self, datagram: Datagram) -> bool:
        for k, (count, where) in enumerate(self._drop_next):
            if where(datagram):
                if count <= 1:
                    del self._drop_next[k]
                else:
                    self._drop_next[k] = (count - 1, where)
                return True
        return self.loss is not None and self.loss(datagram)

    # ------------------------------------------------------------ delivery
    def _send(self, src: Addr, dst: Addr, data: bytes) -> None:
        loop = asyncio.get_running_loop()
        datagram = Datagram(len(self.log), loop.time(), src, dst, data)
        if self._lost(datagram) or self._endpoint_at(dst) is None:
            datagram = Datagram(datagram.seq, datagram.t_sent_s, src, dst, data, dropped=True)
            self.log.append(datagram)
            return
        self.log.append(datagram)
        self._in_flight.append((datagram.t_sent_s + self.latency_s, datagram))
        if self._pump_handle is None:
            self._arm(loop)

    def _arm(self, loop: asyncio.AbstractEventLoop) -> None:
        due_s = self._in_flight[0][0]
        if due_s <= loop.time():
            self._pump_handle = loop.call_soon(self._pump)
        else:
            self._pump_handle = loop.call_at(due_s, self._pump)

    def _pump(self) -> None:
        """Deliver every datagram that is due, in send order; re-arm for the next one."""
        loop = asyncio.get_running_loop()
        self._pump_handle = None
        now = loop.time()
        while self._in_flight and self._in_flight[0][0] <= now:
            _, datagram = self._in_flight.popleft()
            endpoint = self._endpoint_at(datagram.dst)
            if endpoint is not None:  # (it may have closed while the datagram flew)
                endpoint.get_protocol().datagram_received(datagram.data, datagram.src)
        if self._in_flight:
            self._arm(loop)

    def delivered(self) -> list[Datagram]:
        """The logged datagrams that were not dropped, in send order."""
        return [d for d in self.log if not d.dropped]

    # ------------------------------------------------------------ the link's transports
    def transport_factory(self, url: str | ConnectionSpec) -> Transport:
        """A ``udpin:``/``udpout:`` transport on this network (for ``Network``/``GroundLink``)."""
        spec = url if isinstance(url, ConnectionSpec) else parse_url(url)
        if spec.scheme not in (Scheme.UDPIN, Scheme.UDPOUT):
            raise UserError(f"connection {spec.url!r}: the memory network carries UDP only")
        return MemoryUdpTransport(spec, self)


class MemoryUdpTransport(UdpTransport):
    """The link's :class:`UdpTransport` on a :class:`MemoryNetwork` instead of a socket."""

    def __init__(self, spec: ConnectionSpec, network: MemoryNetwork) -> None:
        super().__init__(spec)
        self.memory_network = network

    async def open(self) -> None:
        if self.spec.scheme is Scheme.UDPIN:
            endpoint = self.memory_network.bind(self, (self.spec.host, self.spec.port))
        else:
            endpoint = self.memory_network.bind(self, ("127.0.0.1", 0))
        self._transport = endpoint
