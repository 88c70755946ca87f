"""Take-off, the one implementation both mission runners use.

Arm and the autopilot's take-off, concurrently for every vehicle; wait until each has climbed
to ``height_m`` (within ``CLIMB_TOL_M``, vertical speed below ``SETTLED_M_S``); hold each where
it is through the setpoint stream, switch to offboard, then glide on straight, in-step legs
(:class:`~gcs.runtime.legs.StraightLinePlanner`) to each vehicle's ``climb_to`` point and wait
for arrival within ``ARRIVE_TOL_M``. Waits are wall seconds: the nominal time on the shared
clock, converted, plus ``SLACK_WALL_S``. Vehicles lost on the way are left out
(:class:`~gcs.runtime.members.FleetMembers`); any other failure raises.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from gcs.model.trajectory import Trajectory
from gcs.runtime.legs import StraightLinePlanner

if TYPE_CHECKING:
    from gcs.link.link import GroundLink
    from gcs.runtime.members import FleetMembers

log = logging.getLogger(__name__)

CLIMB_TOL_M = 0.3
SETTLED_M_S = 0.3
ARRIVE_TOL_M = 0.3
CLIMB_RATE_M_S = 1.0  # the nominal climb rate the climb's wait is sized by
SLACK_WALL_S = 15.0


async def take_off(link: GroundLink, members: FleetMembers, height_m: float,
                   climb_to: dict[int, np.ndarray], glide: StraightLinePlanner) -> float:
    """Fly every active member up to ``climb_to`` (fleet NED); the worst arrival error [m]."""
    clock = link.clock
    (await members.arm()).raise_first()
    (await members.takeoff(height_m)).raise_first()
    (await members.wait_for(
        lambda s: s.pos_ned_m[2] < -(height_m - CLIMB_TOL_M)
        and abs(s.vel_ned_m_s[2]) < SETTLED_M_S,
        clock.wall_seconds(height_m / CLIMB_RATE_M_S) + SLACK_WALL_S,
        "climbed to the takeoff height")).raise_first()
    now = clock.now_s()
    here = {s: link.telemetry.snapshot(s).pos_ned_m for s in members.active}
    for s, p in here.items():
        link.vehicle(s).set_reference(Trajectory.hold(now, p, 5.0))
    (await members.start_offboard()).raise_first()
    goals = {s: climb_to[s] for s in here}
    refs = glide.plan(clock.now_s(), here, goals)
    for s, ref in refs.items():
        link.vehicle(s).set_reference(ref)
    wall = clock.wall_seconds(glide.duration_s(here, goals)) + SLACK_WALL_S
    (await members.wait_for(lambda s: np.linalg.norm(s.pos_ned_m - climb_to[s.sysid])
                            < ARRIVE_TOL_M, wall, "at the climb point")).raise_first()
    errors = [float(np.linalg.norm(link.telemetry.snapshot(s).pos_ned_m - climb_to[s]))
              for s in members.active]
    return max(errors, default=float("nan"))
