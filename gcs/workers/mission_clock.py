"""The mission clock on the swarm bus: the ground station's beacon, and the workers' side.

The ground station (``PlannedMission``) starts the mission clock once the fleet is airborne
(plan time τ = shared time − offset) and publishes it on ``swarm/<fleet>/mission/clock``
with :class:`MissionClockBeacon`: once at once, then every ``period_s`` wall seconds, so a
worker that joins late — on this machine or another — still gets it. A worker waits for it
(:func:`wait_for_clock`) and shifts its plan-time references onto the shared clock
(:class:`ClockedPlan`); a clock of a higher epoch later re-shifts them.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable

from gcs.bus import Subscription, SwarmBus
from gcs.errors import UserError
from gcs.model.mission_clock import MissionClock
from gcs.model.trajectory import Trajectory
from gcs.workers.plan_file import shifted
from gcs.workers.tasks import PeriodicTask

log = logging.getLogger(__name__)

BEACON_PERIOD_S = 1.0
BEACON_MAX_WALL_S = 24 * 3600.0
WAIT_SLICE_S = 0.2


class ClockTimeoutError(UserError):
    """No mission clock arrived in time (names the key waited on)."""


class MissionClockBeacon(PeriodicTask):
    """Publishes a mission clock now and every ``period_s`` wall seconds (an asyncio task),
    for at most ``max_wall_s``, until :meth:`stop`."""

    def __init__(self, bus: SwarmBus, period_s: float = BEACON_PERIOD_S,
                 max_wall_s: float = BEACON_MAX_WALL_S) -> None:
        if not period_s > 0:
            raise ValueError(f"beacon period_s {period_s!r} must be > 0")
        self.bus, self.period_s, self.max_wall_s = bus, period_s, max_wall_s
        self.clock: MissionClock | None = None
        self.published = 0

    def start(self, clock: MissionClock) -> None:
        """Publish ``clock`` (replacing the one published before) and keep re-publishing it."""
        self.clock = clock
        self._publish()
        if not self.running:
            self._start_task(self._run())

    def _publish(self) -> None:
        assert self.clock is not None
        self.bus.publish_mission_clock(self.clock)
        self.published += 1

    async def _run(self) -> None:
        deadline = time.monotonic() + self.max_wall_s
        while time.monotonic() < deadline:
            await asyncio.sleep(self.period_s)
            self._publish()


def wait_for_clock(bus: SwarmBus, timeout_s: float, stop: threading.Event) -> MissionClock | None:
    """The mission clock once one is on the bus (subscribes to it); None if ``stop`` is set
    first; :class:`ClockTimeoutError` naming the key after ``timeout_s`` seconds."""
    bus.subscribe_mission_clock()
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        left = deadline - time.monotonic()
        if left <= 0:
            raise ClockTimeoutError(f"no mission clock on {bus.keys.mission_clock()} within "
                                    f"{timeout_s:g} s (is the ground station's mission running "
                                    "on this router?)")
        if bus.wait_for(lambda: bus.latest_mission_clock() is not None, min(left, WAIT_SLICE_S)):
            return bus.latest_mission_clock()
    return None


class ClockedPlan:
    """Plan-time references put on the shared clock by the newest mission clock."""

    def __init__(self, plan: dict[int, Trajectory], clock: MissionClock) -> None:
        self.plan, self.clock = dict(plan), clock

    def references(self) -> dict[int, Trajectory]:
        """Each vehicle's reference on the shared clock (t = τ + offset_s)."""
        return {v: shifted(ref, self.clock.offset_s) for v, ref in self.plan.items()}

    def follow(self, latest: MissionClock | None) -> bool:
        """Take ``latest`` if it replaces the clock held (higher epoch); True if it did."""
        if latest is None or not latest.replaces(self.clock):
            return False
        log.info("mission clock epoch %d replaces epoch %d: offset %.3f s -> %.3f s",
                 latest.epoch, self.clock.epoch, self.clock.offset_s, latest.offset_s)
        self.clock = latest
        return True

    def follow_on(self, bus: SwarmBus, apply: Callable[[dict[int, Trajectory]], None]
                  ) -> Subscription:
        """Follow the clock on ``bus``: each clock of a higher epoch calls ``apply`` with the
        re-shifted references (on the bus's receive thread: ``apply`` must be short)."""
        def on_clock(clock: MissionClock) -> None:
            if self.follow(clock):
                apply(self.references())

        return bus.subscribe_mission_clock(on_clock)
