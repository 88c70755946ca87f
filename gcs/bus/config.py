"""How a process joins the swarm bus: Zenoh mode, endpoints, fleet name, transport lease.

Defaults are safe for one machine: peer mode, multicast scouting off, and no listen endpoint
unless you give one (Zenoh's own default listens on every interface). Several machines join
through a router (``gcs router --listen tcp/0.0.0.0:7447``) with ``mode=client`` and
``connect=("tcp/ROUTER_HOST:7447",)``.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from enum import Enum

from gcs.bus.keys import InvalidKeyError, check_name
from gcs.errors import UserError

DEFAULT_FLEET = "default"
DEFAULT_ROUTER_PORT = 7447
_HOST_PORT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})$")
_UNIX = re.compile(r"^unixsock-stream/.+$")


class BusConfigError(UserError):
    """A bus setting that cannot work; the message names the field and the value."""


class BusMode(Enum):
    PEER = "peer"  # talks directly to the peers it listens for or connects to
    CLIENT = "client"  # talks only through the router(s) it connects to
    ROUTER = "router"  # routes between clients and peers (what `gcs router` runs)


def check_endpoint(field: str, endpoint: str) -> str:
    """``endpoint`` if it is ``PROTO/HOST:PORT`` (or ``unixsock-stream/PATH``)."""
    m = _HOST_PORT.match(endpoint) if isinstance(endpoint, str) else None
    if m is not None:
        port = int(m.group(3))
        if port > 65535:
            raise BusConfigError(f"bus config: {field} endpoint {endpoint!r}: port {port} "
                                 "is not in 0..65535")
        return endpoint
    if isinstance(endpoint, str) and _UNIX.match(endpoint):
        return endpoint
    raise BusConfigError(f"bus config: {field} endpoint {endpoint!r} is not PROTO/HOST:PORT "
                         "(e.g. tcp/127.0.0.1:7447)")


@dataclass(frozen=True)
class BusConfig:
    """Settings of one bus session.

    ``lease_s``: a peer that stops answering (hung, or its machine lost) is declared gone
    after this many seconds — its liveliness tokens disappear. A process that dies is seen
    gone at once (its TCP connection closes). Zenoh's default is 10 s; ours is 1 s.

    ``open_delay_s``: how long opening a peer session waits for its peers to connect before
    it returns (Zenoh's ``scouting/delay``, 0.5 s by default); they keep connecting after.
    """

    fleet: str = DEFAULT_FLEET
    mode: BusMode = BusMode.PEER
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease_s: float = 1.0
    multicast_scouting: bool = False
    open_delay_s: float = 0.5

    def __post_init__(self) -> None:
        try:
            check_name("fleet name", self.fleet)
        except InvalidKeyError as exc:
            raise BusConfigError(f"bus config: fleet: {exc}") from None
        if not isinstance(self.mode, BusMode):
            raise BusConfigError(f"bus config: mode {self.mode!r} is not one of "
                                 f"{[m.value for m in BusMode]}")
        for field in ("listen", "connect"):
            value = getattr(self, field)
            if isinstance(value, str):
                raise BusConfigError(f"bus config: {field} must be a list of endpoints, "
                                     f"got the string {value!r}")
            object.__setattr__(self, field, tuple(check_endpoint(field, e) for e in value))
        if not (isinstance(self.lease_s, int | float) and 0.1 <= self.lease_s <= 60.0):
            raise BusConfigError(f"bus config: lease_s {self.lease_s!r} is not in 0.1..60 s")
        if not (isinstance(self.open_delay_s, int | float) and 0.0 <= self.open_delay_s <= 10.0):
            raise BusConfigError(f"bus config: open_delay_s {self.open_delay_s!r} is not in "
                                 "0..10 s")
        if self.mode is BusMode.CLIENT:
            if self.listen:
                raise BusConfigError(f"bus config: a client does not listen (listen="
                                     f"{list(self.listen)}); use mode peer or router")
            if not self.connect:
                raise BusConfigError("bus config: a client needs a router to connect to "
                                     "(connect=[], e.g. tcp/127.0.0.1:7447)")
        if self.mode is BusMode.ROUTER and not self.listen:
            raise BusConfigError("bus config: a router needs a listen endpoint (listen=[])")

    @classmethod
    def parse_mode(cls, text: str) -> BusMode:
        try:
            return BusMode(text)
        except ValueError:
            raise BusConfigError(f"bus config: mode {text!r} is not one of "
                                 f"{[m.value for m in BusMode]}") from None


def add_bus_arguments(parser: argparse.ArgumentParser, *, mode: BusMode | None = BusMode.PEER,
                      listen: tuple[str, ...] = ()) -> None:
    """Add ``--fleet --mode --listen --connect --lease-s`` (``mode=None`` hides ``--mode``)."""
    group = parser.add_argument_group("swarm bus (Zenoh)")
    group.add_argument("--fleet", default=DEFAULT_FLEET, help="fleet name in every key")
    if mode is not None:
        group.add_argument("--mode", default=mode.value, choices=[m.value for m in BusMode],
                           help="Zenoh session mode (default %(default)s)")
    group.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                       help=f"listen endpoint, repeatable (default {list(listen) or 'none'})")
    group.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to connect to, repeatable (e.g. tcp/10.0.0.2:7447)")
    group.add_argument("--lease-s", type=float, default=1.0,
                       help="transport lease: a silent peer is gone after this (s)")
    parser.set_defaults(_bus_default_listen=tuple(listen))


def bus_config_from_args(args: argparse.Namespace, mode: BusMode | None = None) -> BusConfig:
    """The :class:`BusConfig` of arguments added by :func:`add_bus_arguments`."""
    chosen = mode if mode is not None else BusConfig.parse_mode(args.mode)
    listen = tuple(args.listen) if args.listen is not None else args._bus_default_listen
    return BusConfig(fleet=args.fleet, mode=chosen, listen=listen, connect=tuple(args.connect),
                     lease_s=args.lease_s)
