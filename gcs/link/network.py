"""Routing: every inbound message by (sysid, compid), every outbound one to its vehicle's link.

Threading: one asyncio event loop owns every socket, timer and table here; nothing is locked
because nothing runs concurrently. Callbacks (dispatch handlers, event listeners) run on that
loop and must not block. Other threads talk to the link through
``asyncio.run_coroutine_threadsafe`` / ``loop.call_soon_threadsafe``.

Inbound path (per message, on the loop): transport parses → :meth:`Network._on_message` finds
the :class:`Route` of (sysid, compid); a sysid already bound to another link or address is a
*duplicate*, reported once and dropped, never merged → liveness and sequence counters →
tlog → the dispatch table ``msg id → handlers`` (the codec decodes once, only ids somebody
subscribed to).

Outbound: :meth:`Network.send` packs with the link's own sequence counter and sends only to
the address the target sysid speaks from; HEARTBEATs go to every peer of every link.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from gcs.link import codec
from gcs.link.mavlink_env import GCS_COMPONENT_ID, mavlink, new_parser
from gcs.link.quality import Liveness, LiveState, RateMeter, SequenceTracker, Transition
from gcs.link.samples import Heartbeat, Sample
from gcs.link.tlog import TlogWriter
from gcs.link.transport import Address, ConnectionSpec, Transport, make_transport

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NetworkConfig:
    """GCS identity, heartbeat and liveness timing (wall-clock seconds)."""

    gcs_sysid: int = 255  # ArduPilot's SYSID_MYGCS default
    gcs_compid: int = GCS_COMPONENT_ID
    heartbeat_period_s: float = 1.0
    lost_after_s: float = 3.0
    check_period_s: float = 0.1
    tlog_flush_period_s: float = 0.2  # wall seconds: what a SIGKILL may lose

    def __post_init__(self) -> None:
        if not 1 <= self.gcs_sysid <= 255:
            raise ValueError(f"gcs_sysid must be 1..255, got {self.gcs_sysid}")
        for name in ("heartbeat_period_s", "lost_after_s", "check_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass
class Route:
    """Where one (sysid, compid) speaks from, and what we know of its link."""

    sysid: int
    compid: int
    transport: Transport
    address: Address
    liveness: Liveness
    sequence: SequenceTracker = field(default_factory=SequenceTracker)
    rate: RateMeter = field(default_factory=RateMeter)
    heartbeat: Heartbeat | None = None

    @property
    def link_name(self) -> str:
        return f"{self.transport.name}@{self.address}"


# Events reported to listeners (on the loop).
@dataclass(frozen=True)
class VehicleDiscovered:
    sysid: int
    compid: int
    autopilot: int
    mav_type: int
    link: str


@dataclass(frozen=True)
class VehicleLost:
    sysid: int
    silence_s: float


@dataclass(frozen=True)
class VehicleBack:
    sysid: int
    silence_s: float  # how long it had been silent


@dataclass(frozen=True)
class DuplicateSysid:
    sysid: int
    first_link: str
    other_link: str


LinkEvent = VehicleDiscovered | VehicleLost | VehicleBack | DuplicateSysid
Handler = Callable[[Route, Sample], None]


class Network:
    """All links of one ground station. Create, ``await add(url)`` links, ``start()``.

    ``monotonic`` is the wall-clock time source of liveness (``time.monotonic``, the clock of
    asyncio's loop; a virtual loop's ``loop.time`` in tests). ``transport_factory`` makes the
    transport of a URL (:func:`make_transport`; tests pass an in-memory network's)."""

    def __init__(self, config: NetworkConfig | None = None, tlog: TlogWriter | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 transport_factory: Callable[[str | ConnectionSpec], Transport] = make_transport,
                 ) -> None:
        self.config = config or NetworkConfig()
        self.tlog = tlog
        self._now = monotonic
        self._make_transport = transport_factory
        self.transports: list[Transport] = []
        self._packers: dict[Transport, mavlink.MAVLink] = {}
        self._routes: dict[tuple[int, int], Route] = {}
        self._by_sysid: dict[int, Route] = {}  # the route commands and setpoints go to
        self._handlers: dict[int, list[Handler]] = {}
        self._listeners: list[Callable[[LinkEvent], None]] = []
        self._before_read: list[Callable[[], None]] = []
        self._duplicates_seen: set[tuple[int, str]] = set()
        self._tasks: list[asyncio.Task] = []
        self.ignored_own_sysid = 0
        self.dropped_duplicates = 0

    # ------------------------------------------------------------ setup
    async def add(self, link: str | Transport) -> Transport:
        """Open a link by URL (or an unopened transport) and route what it receives."""
        transport = self._make_transport(link) if isinstance(link, str) else link
        transport.attach(self._on_message, self._run_before_read)
        await transport.open()
        self.transports.append(transport)
        self._packers[transport] = new_parser(self.config.gcs_sysid, self.config.gcs_compid)
        return transport

    def subscribe(self, msg_id: int, handler: Handler) -> None:
        """Call ``handler(route, sample)`` for every message with id ``msg_id``."""
        self._handlers.setdefault(msg_id, []).append(handler)

    def on_event(self, listener: Callable[[LinkEvent], None]) -> None:
        """Call ``listener(event)`` for discoveries, losses, returns and duplicates."""
        self._listeners.append(listener)

    def before_read(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` before every inbound datagram or byte chunk is parsed, on every link.
        It must be cheap (it runs thousands of times a second) and must not read."""
        self._before_read.append(hook)

    def _run_before_read(self) -> None:
        for hook in self._before_read:
            hook()

    def start(self) -> None:
        """Start the heartbeat, liveness and tlog-flush timers (call on the loop)."""
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._every(self.config.heartbeat_period_s,
                                                    self.send_heartbeat)),
                       loop.create_task(self._every(self.config.check_period_s,
                                                    self.check_liveness))]
        if self.tlog is not None:
            self._tasks.append(loop.create_task(self._every(self.config.tlog_flush_period_s,
                                                            self.tlog.flush)))

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        for transport in self.transports:
            transport.close()
        if self.tlog is not None:
            self.tlog.close()

    # ------------------------------------------------------------ queries
    def monotonic(self) -> float:
        """The (injectable) wall-clock monotonic time liveness is measured in."""
        return self._now()

    def route(self, sysid: int) -> Route | None:
        """The route of vehicle ``sysid`` (its autopilot component), or None if unheard."""
        return self._by_sysid.get(sysid)

    def component_route(self, sysid: int, compid: int) -> Route | None:
        """The route of one component (any compid), or None if it never spoke."""
        return self._routes.get((sysid, compid))

    def vehicles(self) -> list[int]:
        """Sysids that have sent a vehicle HEARTBEAT, sorted."""
        return sorted(s for s, r in self._by_sysid.items() if r.heartbeat is not None)

    # ------------------------------------------------------------ outbound
    def send(self, msg: mavlink.MAVLink_message, sysid: int) -> bool:
        """Pack ``msg`` and send it to vehicle ``sysid`` only; False if it has no route."""
        route = self._by_sysid.get(sysid)
        if route is None:
            return False
        packer = self._packers[route.transport]
        buf = msg.pack(packer)
        packer.seq = (packer.seq + 1) & 0xFF
        route.transport.send_to(buf, route.address)
        if self.tlog is not None:
            self.tlog.write(buf)
        return True

    def send_heartbeat(self) -> None:
        """One GCS HEARTBEAT to every peer of every link."""
        msg = codec.encode_gcs_heartbeat()
        for transport in self.transports:
            packer = self._packers[transport]
            buf = msg.pack(packer)
            packer.seq = (packer.seq + 1) & 0xFF
            transport.broadcast(buf)
            if self.tlog is not None:
                self.tlog.write(buf)

    # ------------------------------------------------------------ inbound
    def _on_message(self, transport: Transport, address: Address,
                    msg: mavlink.MAVLink_message) -> None:
        sysid = msg.get_srcSystem()
        if sysid == self.config.gcs_sysid:
            self.ignored_own_sysid += 1
            return
        key = (sysid, msg.get_srcComponent())
        route = self._routes.get(key)
        now = self._now()
        if route is None or route.transport is not transport or route.address != address:
            route = self._bind(key, transport, address, now)
            if route is None:
                return
        liveness = route.liveness
        silence_s = now - liveness.last_heard_s
        if liveness.heard(now) is Transition.BACK:
            self._emit(VehicleBack(sysid, silence_s))
        route.sequence.update(msg.get_seq())
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())
        msg_id = msg.get_msgId()
        if msg_id == codec.MSG_ID_HEARTBEAT and route.heartbeat is None:
            self._discovered(route, msg)
        handlers = self._handlers.get(msg_id)
        if handlers:
            sample = codec.decode(msg)
            for handler in handlers:
                handler(route, sample)

    def _bind(self, key: tuple[int, int], transport: Transport, address: Address,
              now: float) -> Route | None:
        """A new (sysid, compid), or a known one speaking from somewhere else."""
        sysid = key[0]
        other = self._by_sysid.get(sysid)
        here = f"{transport.name}@{address}"
        if other is not None and (other.transport is not transport or other.address != address):
            if other.liveness.state is LiveState.LOST:
                # The vehicle came back from a new address (restarted): follow it.
                for k in [k for k, r in self._routes.items() if r.sysid == sysid]:
                    del self._routes[k]
                del self._by_sysid[sysid]
                route = self._new_route(key, transport, address, now)
                if route.compid == other.compid:
                    route.heartbeat = other.heartbeat
                log.info("sysid %d moved from %s to %s", sysid, other.link_name, here)
                self._emit(VehicleBack(sysid, now - other.liveness.last_heard_s))
                return route
            else:
                self.dropped_duplicates += 1
                if (sysid, here) not in self._duplicates_seen:
                    self._duplicates_seen.add((sysid, here))
                    log.warning("sysid %d heard on %s and %s: not merged", sysid,
                                other.link_name, here)
                    self._emit(DuplicateSysid(sysid, other.link_name, here))
                return None
        return self._new_route(key, transport, address, now)

    def _new_route(self, key: tuple[int, int], transport: Transport, address: Address,
                   now: float) -> Route:
        route = Route(key[0], key[1], transport, address,
                      Liveness(now, self.config.lost_after_s))
        self._routes[key] = route
        self._by_sysid.setdefault(key[0], route)
        return route

    def _discovered(self, route: Route, msg: mavlink.MAVLink_message) -> None:
        if codec.is_gcs_heartbeat(msg):
            return
        heartbeat = codec.decode(msg)
        route.heartbeat = heartbeat
        primary = self._by_sysid.get(route.sysid)
        if primary is not None and primary is not route and primary.heartbeat is not None:
            return  # another component (camera, companion) of a known vehicle
        # The first component with a vehicle HEARTBEAT is the target of commands/setpoints.
        self._by_sysid[route.sysid] = route
        self._emit(VehicleDiscovered(route.sysid, route.compid, heartbeat.autopilot,
                                     heartbeat.mav_type, route.link_name))

    # ------------------------------------------------------------ timers
    def check_liveness(self) -> None:
        """Report vehicles silent for ``lost_after_s``; update message rates."""
        now = self._now()
        for route in list(self._routes.values()):
            route.rate.sample(now, route.sequence.received)
            lost = route.liveness.check(now) is Transition.LOST
            if lost and self._by_sysid.get(route.sysid) is route:
                self._emit(VehicleLost(route.sysid, route.liveness.silence_s(now)))

    async def _every(self, period_s: float, fn: Callable[[], None]) -> None:
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            fn()
            next_t += period_s
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    def _emit(self, event: LinkEvent) -> None:
        log.info("%s", event)
        for listener in self._listeners:
            listener(event)
