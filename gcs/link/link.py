"""The facade: :class:`GroundLink` wires network, telemetry, commands, stream and tlog.

Usage (everything on one asyncio event loop, which owns every socket)::

    async with GroundLink(LinkConfig(connections=(sitl_api_url(0), sitl_api_url(1)))) as link:
        sysids = await link.wait_for_vehicles(count=2, timeout_s=5)
        fleet = link.fleet(sysids)
        (await fleet.arm()).raise_first()
        (await fleet.takeoff(2.0)).raise_first()
        link.vehicle(1).set_point([0, 0, -3])
        await link.vehicle(1).start_offboard()
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcs.clock import SharedClock
from gcs.config.connections import per_vehicle_url
from gcs.link.autopilots import AutopilotProfile, profile_for, profile_named
from gcs.link.commands import CommandClient, CommandError, RetryPolicy
from gcs.link.frames import FrameMode, FrameOffsets
from gcs.link.mavlink_env import mavlink
from gcs.link.network import LinkEvent, Network, NetworkConfig, VehicleDiscovered
from gcs.link.samples import GeodeticPosition
from gcs.link.stream import SetpointRefused, SetpointStream
from gcs.link.telemetry import Telemetry
from gcs.link.tlog import TlogWriter
from gcs.link.transport import ConnectionSpec, Transport, make_transport
from gcs.link.vehicle import Fleet, Vehicle, WaitTimeout
from gcs.model.world import Bounds

log = logging.getLogger(__name__)

#: How far the shared clock's time source may read from the event loop's clock. Both are
#: ``time.monotonic`` in production (they differ by the µs between the two reads); a clock on
#: another base (``time.monotonic`` beside a virtual loop starting at 0) is off by far more.
CLOCK_SKEW_LIMIT_WALL_S = 1.0


def sitl_api_url(instance: int, host: str = "127.0.0.1") -> str:
    """The ground-station end of a sim/PX4-SITL vehicle's API link: instance i ≤ 9 sends to
    14540+i; instances ≥ 10 (sim_vehicle's scheme) send to 20000+i. (The scenario format's
    port scheme, ``gcs.config.connections``, is the single source of these numbers.)"""
    return per_vehicle_url(instance, host)


@dataclass(frozen=True)
class LinkConfig:
    """Everything the link needs; all fields have working defaults except ``connections``."""

    connections: tuple[str, ...] = ()
    network: NetworkConfig = field(default_factory=NetworkConfig)
    retry: RetryPolicy = field(default_factory=RetryPolicy)
    stream_rate_hz: float = 20.0
    stream_sub_ticks: int = 10  # staggered phase slots per stream period (1 = one burst)
    stream_serve_on_read: bool = True  # a passed send deadline is served before parsing more
    geofence: Bounds | None = None
    autopilot: str | None = None  # force a profile ("px4", "ardupilot"); None = by HEARTBEAT
    frame_mode: FrameMode = FrameMode.SHARED
    frame_offsets: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    fleet_origin: GeodeticPosition | None = None
    tlog_path: str | Path | None = None


class GroundLink:
    """One ground station's MAVLink side. ``await start()`` / ``await close()`` or
    ``async with``. Attributes: ``network``, ``telemetry``, ``commands``, ``stream``,
    ``frames``; ``events`` keeps the latest 1000 link events."""

    def __init__(self, config: LinkConfig, clock: SharedClock | None = None,
                 transport_factory: Callable[[str | ConnectionSpec], Transport] = make_transport,
                 ) -> None:
        """``clock``'s time source is the link's wall clock too (liveness, command
        deadlines); it must read the event loop's clock (checked by :meth:`start`).
        ``transport_factory`` opens each connection URL (tests: an in-memory network's)."""
        self.config = config
        self.clock = clock or SharedClock()
        if config.autopilot is not None:
            profile_named(config.autopilot)  # fail early on a bad name
        tlog = TlogWriter(config.tlog_path) if config.tlog_path is not None else None
        self.network = Network(config.network, tlog, self.clock.time_source, transport_factory)
        offsets = {s: np.asarray(o, float) for s, o in config.frame_offsets.items()}
        self.frames = FrameOffsets(config.frame_mode, offsets, config.fleet_origin)
        self._profiles: dict[int, AutopilotProfile] = {}
        self._default_profile = profile_named(config.autopilot or "px4")
        self.telemetry = Telemetry(self.network, self.clock, self.frames, self.profile)
        self.commands = CommandClient(self.network, self.profile, config.retry)
        self.stream = SetpointStream(self.network, self.telemetry, self.frames, self.clock,
                                     config.stream_rate_hz, config.geofence,
                                     sub_ticks=config.stream_sub_ticks,
                                     serve_on_read=config.stream_serve_on_read)
        self.events: deque[LinkEvent | SetpointRefused] = deque(maxlen=1000)
        self._listeners: list[Callable[[LinkEvent | SetpointRefused], None]] = []
        self._tasks: set[asyncio.Task] = set()
        self.network.on_event(self._on_event)
        self.stream.on_refused(self._record)

    # ------------------------------------------------------------ lifecycle
    async def start(self) -> GroundLink:
        skew_wall_s = abs(self.clock.wall_s() - asyncio.get_running_loop().time())
        if skew_wall_s > CLOCK_SKEW_LIMIT_WALL_S:
            raise ValueError(
                f"the shared clock's time source reads {skew_wall_s:.3g} s away from the event "
                "loop's clock: timers run on the loop, so the clock must read it (on a virtual "
                "loop: SharedClock(time_source=loop.time))")
        for url in self.config.connections:
            await self.network.add(url)
        self.network.start()
        self.stream.start()
        return self

    async def close(self) -> None:
        self.stream.close()
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        await self.network.close()

    async def __aenter__(self) -> GroundLink:
        try:
            return await self.start()
        except BaseException:
            await self.close()
            raise

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def add_connection(self, url: str) -> None:
        """Open one more link while running."""
        await self.network.add(url)

    # ------------------------------------------------------------ vehicles
    def profile(self, sysid: int) -> AutopilotProfile:
        """The autopilot profile of ``sysid`` (the default until its HEARTBEAT arrives)."""
        return self._profiles.get(sysid, self._default_profile)

    def vehicles(self) -> list[int]:
        """Sysids of the vehicles heard so far."""
        return self.network.vehicles()

    def vehicle(self, sysid: int) -> Vehicle:
        return Vehicle(self, sysid)

    def fleet(self, sysids: list[int] | None = None) -> Fleet:
        return Fleet(self, self.vehicles() if sysids is None else sysids)

    async def wait_for_vehicles(self, count: int | None = None, sysids: list[int] | None = None,
                                timeout_s: float = 10.0, poll_s: float = 0.05) -> list[int]:
        """Wait until ``count`` vehicles (or all of ``sysids``) have sent a HEARTBEAT."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            heard = self.vehicles()
            if sysids is not None and set(sysids) <= set(heard):
                return sorted(sysids)
            if sysids is None and count is not None and len(heard) >= count:
                return heard
            if loop.time() >= deadline:
                want = sysids if sysids is not None else f"{count} vehicles"
                raise WaitTimeout(f"waited {timeout_s} s for {want}; heard {heard}")
            await asyncio.sleep(poll_s)

    # ------------------------------------------------------------ events
    def on_event(self, listener: Callable[[LinkEvent | SetpointRefused], None]) -> None:
        """Call ``listener`` for every link event and refused setpoint (on the loop)."""
        self._listeners.append(listener)

    def _record(self, event: LinkEvent | SetpointRefused) -> None:
        self.events.append(event)
        for listener in self._listeners:
            listener(event)

    def _on_event(self, event: LinkEvent) -> None:
        if isinstance(event, VehicleDiscovered):
            choice = profile_for(event.autopilot, self.config.autopilot)
            if choice.fallback:
                log.warning("vehicle %d: autopilot %d unknown, using the %s profile",
                            event.sysid, event.autopilot, choice.profile.name)
            self._profiles[event.sysid] = choice.profile
            if self.frames.mode is FrameMode.FROM_HOME:
                self._spawn(self._request_home(event.sysid))
        self._record(event)

    def _spawn(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _request_home(self, sysid: int) -> None:
        try:
            await self.vehicle(sysid).request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        except CommandError as exc:
            log.warning("vehicle %d: HOME_POSITION request failed (%s); frame offset from "
                        "GLOBAL_POSITION_INT instead", sysid, exc)
