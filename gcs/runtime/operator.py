"""Operator controls: hold all, land all on planned spots, disarm one; Ctrl-C escalation.

Landing spots (:func:`plan_landing_spots`, pure): every vehicle lands on a ground spot at
least ``separation.horizontal_m`` (plus a margin) from every other spot, so no vehicle
descends onto another. A vehicle's preferred spot (the scenario's landing layout, else
straight below it) is kept when it is free; otherwise the nearest free point on rings of
growing radius around it is taken. Lower vehicles choose first (they are the ones another
could come down on).

:class:`Operator` (on the link's event loop): ``hold_all`` (streaming vehicles hold where they
are through the setpoint stream; others get the autopilot's hold mode), ``land_all`` (fly
horizontally, in step, to above the spots when a vehicle is not already there — falling back
to one vehicle at a time if the in-step legs would break separation — then the autopilot's
land, wait for the ground, disarm), ``disarm(sysid)``. :class:`InterruptLatch`: the first
Ctrl-C means hold, the second land.
"""

from __future__ import annotations

import logging
import math
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from gcs.errors import UserError
from gcs.link.commands import CommandAccepted
from gcs.link.quality import LiveState
from gcs.model.separation import SeparationSpec
from gcs.model.vehicle import LandedState
from gcs.runtime.legs import StraightLinePlanner, check_leg
from gcs.runtime.members import FleetMembers

if TYPE_CHECKING:
    from gcs.link.link import GroundLink
    from gcs.link.vehicle import FleetResult

log = logging.getLogger(__name__)

SPOT_MARGIN_M = 0.2
MAX_RINGS = 30
# Rings sit this fraction beyond a whole number of gaps: a point exactly one gap away could
# round to just below it and be taken as occupied (ring 1 then held 1 spot of 6).
RING_SLACK = 1e-9
TRANSIT_TOL_M = 0.1  # closer than this to the spot: no transit leg


class LandingError(UserError, RuntimeError):
    """No landing spot could be placed (a UserError: ``gcs fly`` reports it in one line)."""


def plan_landing_spots(positions_ned_m: np.ndarray, separation: SeparationSpec,
                       preferred_ne_m: np.ndarray | None = None, ground_down_m: float = 0.0,
                       margin_m: float = SPOT_MARGIN_M,
                       occupied: list[tuple[np.ndarray, float]] = ()) -> np.ndarray:
    """(N, 3) ground spots (NED, down = ``ground_down_m``), pairwise ≥ horizontal separation
    + ``margin_m`` apart. ``preferred_ne_m`` (N, 2) defaults to straight below each vehicle.
    ``occupied`` holds (centre NE or NED, extra radius m) of places no spot may come near:
    a lost vehicle, which may have drifted ``extra`` metres from its centre, keeps every spot
    ≥ horizontal separation + margin + extra away."""
    pos = np.asarray(positions_ned_m, float).reshape(-1, 3)
    want = pos[:, :2] if preferred_ne_m is None else np.asarray(preferred_ne_m, float)
    gap = separation.inflated(margin_m).horizontal_m
    spots = np.full((len(pos), 2), np.nan)
    placed: list[tuple[np.ndarray, float]] = [
        (np.asarray(c, float)[:2], gap + max(0.0, float(extra))) for c, extra in occupied]
    for k in np.argsort(-pos[:, 2], kind="stable"):  # lowest (largest down) first
        spot = _free_spot(want[k], placed, gap)
        spots[k] = spot
        placed.append((spot, gap))
    return np.column_stack([spots, np.full(len(pos), ground_down_m)])


def _free_spot(want: np.ndarray, placed: list[tuple[np.ndarray, float]],
               gap: float) -> np.ndarray:
    def free(p: np.ndarray) -> bool:
        return all(np.hypot(*(p - q)) >= need for q, need in placed)

    if free(want):
        return want.copy()
    for ring in range(1, MAX_RINGS + 1):
        radius = gap * ring * (1.0 + RING_SLACK)
        n = 6 * ring
        angles = 2 * math.pi * np.arange(n) / n
        for a in angles:
            p = want + radius * np.array([math.cos(a), math.sin(a)])
            if free(p):
                return p
    raise LandingError(f"no free landing spot within {gap * MAX_RINGS:.1f} m of {want}")


class Press(Enum):
    HOLD = "hold"
    LAND = "land"
    IGNORED = "ignored"


class InterruptLatch:
    """Ctrl-C escalation: first press → hold, second → land, later presses ignored."""

    def __init__(self) -> None:
        self.presses = 0

    def press(self) -> Press:
        self.presses += 1
        return {1: Press.HOLD, 2: Press.LAND}.get(self.presses, Press.IGNORED)


class Operator:
    """Fleet-wide operator actions for ``sysids`` on ``link``."""

    def __init__(self, link: GroundLink, sysids: list[int], separation: SeparationSpec,
                 planner: StraightLinePlanner | None = None,
                 landing_ne_m: dict[int, np.ndarray] | None = None,
                 members: FleetMembers | None = None) -> None:
        self.link = link
        self.sysids = list(sysids)
        # Lost vehicles leave the operator's actions and become places to keep clear of.
        self.members = members or FleetMembers(link, sysids)
        self.separation = separation
        self.planner = planner or StraightLinePlanner(vmax_m_s=1.0, amax_m_s2=1.0)
        self.landing_ne_m = landing_ne_m  # the scenario's landing layout, if any

    def _heard(self) -> list[int]:
        """The vehicles that are heard (not lost): the ones commands can reach."""
        out = []
        for s in self.members.active:
            route = self.link.network.route(s)
            if route is not None and route.liveness.state is not LiveState.LOST:
                out.append(s)
        return out

    def _positions(self) -> dict[int, np.ndarray]:
        """Latest fleet-frame positions of the vehicles that are heard (not lost)."""
        out = {}
        for s in self._heard():
            snap = self.link.telemetry.snapshot(s)
            if snap is not None and snap.has_position:
                out[s] = snap.pos_ned_m
        return out

    async def hold_all(self) -> FleetResult:
        """Every vehicle stops where it is."""
        stream = self.link.stream
        positions = self._positions()

        async def hold(v) -> None:
            if stream.streaming(v.sysid) and v.sysid in positions:
                v.set_point(positions[v.sysid])
            else:
                await v.hold()

        return await self.link.fleet(self._heard()).run(hold)

    async def disarm(self, sysid: int, force: bool = False) -> CommandAccepted:
        return await self.link.vehicle(sysid).disarm(force)

    def landing_plan(self) -> dict[int, np.ndarray]:
        """Spot (fleet NED, on the ground) per sysid, for the vehicles with a position."""
        positions = self._positions()
        ids = sorted(positions)
        if not ids:
            return {}
        pos = np.array([positions[s] for s in ids])
        preferred = None
        if self.landing_ne_m is not None:
            preferred = np.array([self.landing_ne_m.get(s, positions[s][:2]) for s in ids])
        now = self.link.clock.now_s()
        occupied = [(c, drift) for _, c, drift in self.members.obstacles(now)]
        spots = plan_landing_spots(pos, self.separation, preferred, occupied=occupied)
        return dict(zip(ids, spots, strict=True))

    async def land_all(self, timeout_s: float = 60.0) -> FleetResult:
        """Transit above the planned spots if needed, land, wait for the ground, disarm."""
        spots = self.landing_plan()
        positions = self._positions()
        above = {s: np.array([spots[s][0], spots[s][1], positions[s][2]]) for s in spots}
        movers = [s for s in spots if np.linalg.norm(above[s] - positions[s]) > TRANSIT_TOL_M]
        if movers:
            await self._transit(positions, above, movers, timeout_s)
        fleet = self.link.fleet(list(spots))
        result = await fleet.land()
        if not result.ok:
            return result
        landed = await fleet.wait_for(lambda s: s.landed is LandedState.ON_GROUND, timeout_s,
                                      "landed")
        for s in spots:
            self.link.stream.disable(s)
        if not landed.ok:
            return landed
        return await fleet.run(lambda v: _disarm_if_armed(v))

    async def _transit(self, positions: dict[int, np.ndarray], above: dict[int, np.ndarray],
                       movers: list[int], timeout_s: float) -> None:
        goals = {s: above[s] if s in movers else positions[s] for s in above}
        # A lost vehicle's last position stays where it is in the check (it holds there).
        still = {-s: c for s, c, _ in self.members.obstacles(self.link.clock.now_s())}
        leg = check_leg({**positions, **still}, {**goals, **still}, self.separation)
        groups = [movers] if leg.min_ratio >= 1.0 else [[s] for s in movers]
        if len(groups) > 1:
            log.warning("landing transit in step would bring %s to ratio %.2f: one at a time",
                        leg.pair, leg.min_ratio)
        current = dict(positions)
        for group in groups:
            step_goals = {s: goals[s] for s in group}
            refs = self.planner.plan(self.link.clock.now_s(), current, step_goals)
            for s, ref in refs.items():
                self.link.vehicle(s).set_reference(ref)
            await self.link.fleet(group).start_offboard()
            wait = self.link.clock.wall_seconds(self.planner.duration_s(current, step_goals))
            done = await self.link.fleet(group).wait_for(
                lambda t: np.linalg.norm(t.pos_ned_m - goals[t.sysid]) < 0.3,
                wait + timeout_s / 4, "above its landing spot")
            done.raise_first()
            current.update(step_goals)


async def _disarm_if_armed(vehicle) -> None:
    snap = vehicle.telemetry()
    if snap is not None and snap.armed:
        await vehicle.disarm()
        await vehicle.wait_for(lambda t: not t.armed, 5.0, "disarmed")

