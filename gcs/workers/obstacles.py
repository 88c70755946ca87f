"""Moving obstacles on the bus: the scenario's scripted paths, published on the shared clock.

The moving obstacles of a scenario are *known* obstacles: every process can compute where they
are from their waypoints, speed and mode (``MovingObstacle.position_at``). They are not
physical — the simulated vehicles do not collide with them; a collision would show as a
negative clearance in the flight report (``gcs.workers.report``), which the tests assert
against. Workers learn them only from the bus, as they would from a tracker, and predict them
at constant velocity over the MPC horizon.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

from gcs.bus import SwarmBus
from gcs.clock import SharedClock
from gcs.model.obstacle import ObstacleState
from gcs.model.world import MovingObstacle
from gcs.workers.tasks import PeriodicTask

OBSTACLE_PERIOD_S = 0.1


def observe(obstacle: MovingObstacle, t_s: float, offset_s: float = 0.0) -> ObstacleState:
    """``obstacle`` at shared time ``t_s`` (seconds), its scripted clock reading
    ``t_s − offset_s``: position, velocity, size, stamped ``t_s``."""
    tau = t_s - offset_s
    return ObstacleState(obstacle.name, t_s, obstacle.position_at(tau),
                             obstacle.velocity_at(tau), obstacle.radius_m, obstacle.height_m)


class ObstaclePublisher(PeriodicTask):
    """Publishes every obstacle's state each ``period_s`` shared seconds (an asyncio task).

    The obstacles' scripted clock is ``shared time − offset_s`` (the mission plan's clock: the
    plan avoided them at plan times); the states carry shared-clock time stamps."""

    def __init__(self, bus: SwarmBus, obstacles: tuple[MovingObstacle, ...],
                 clock: SharedClock, period_s: float = OBSTACLE_PERIOD_S,
                 extra: Callable[[float], list[ObstacleState]] | None = None) -> None:
        self.bus, self.obstacles, self.clock = bus, obstacles, clock
        self.extra = extra  # more obstacles observed at shared time t (e.g. lost vehicles)
        self.period_s = period_s
        self.offset_s = 0.0
        self.hold_at_s: float | None = None  # paused at this shared time (the governor)
        self.published = 0

    def publish_once(self) -> None:
        t = self.clock.now_s()
        for o in self.obstacles:
            if self.hold_at_s is None:
                state = observe(o, t, self.offset_s)
            else:  # the mission clock is paused: plan time stands still, so do they
                held = observe(o, self.hold_at_s, self.offset_s)
                state = ObstacleState(held.name, t, held.pos_ned_m, np.zeros(3), held.radius_m,
                                      held.height_m)
            self.bus.publish_obstacle(state)
            self.published += 1
        for state in self.extra(t) if self.extra is not None else ():
            self.bus.publish_obstacle(state)
            self.published += 1

    def start(self) -> None:
        self._start_task(self._run())

    async def _run(self) -> None:
        while True:
            self.publish_once()
            await asyncio.sleep(self.clock.wall_seconds(self.period_s))
