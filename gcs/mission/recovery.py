"""A lost vehicle heard again: hold, wait until nothing is under it, land where it is, disarm.

The mission left it (:mod:`gcs.runtime.members`), so it is flown out of the way of the rest:
it holds where it is, and lands only once no other vehicle — flying or on the ground, the
mission's or another lost one — stands below it within the separation spec's horizontal
extent (:meth:`gcs.model.separation.SeparationSpec.under`). Landing in place without that
check drops it through whoever is below: a formation in a vertical plane stacks vehicles
above each other, and beside two busy loops a whole simulator process (13 vehicles of tud27)
went silent for 3 s and came back at once. A vehicle that just came back may answer late (a
radio at the edge of its range, a process catching up): each step is tried
:data:`RECOVER_ATTEMPTS` times. Times are wall seconds of the link's clock.
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING

import numpy as np

from gcs.link import CommandError, WaitTimeout
from gcs.model.vehicle import LandedState

if TYPE_CHECKING:
    from gcs.link.link import GroundLink
    from gcs.model.separation import SeparationSpec

log = logging.getLogger("gcs.fly")

RECOVER_LAND_TIMEOUT_S = 60.0  # wall seconds for a vehicle heard again to land
RECOVER_CLEAR_TIMEOUT_S = 120.0  # wall seconds it may hold for the column below to clear
RECOVER_POLL_S = 0.25  # wall seconds between looks below
RECOVER_ATTEMPTS = 5
RECOVER_RETRY_WALL_S = 1.0


class ColumnBlocked(Exception):  # noqa: N818 (an outcome, reported as the recovery's result)
    """Other vehicles stayed below the recovering one past RECOVER_CLEAR_TIMEOUT_S."""


def vehicles_under(link: GroundLink, sysid: int, others: list[int],
                   spec: SeparationSpec) -> list[int]:
    """The ``others`` whose latest known position (fleet frame) is under ``sysid``."""
    own = link.telemetry.snapshot(sysid)
    if own is None or not own.has_position:
        return []
    known = []
    for s in others:
        snap = link.telemetry.snapshot(s)
        if s != sysid and snap is not None and snap.has_position:
            known.append((s, snap.pos_ned_m))
    if not known:
        return []
    below = spec.under(own.pos_ned_m, np.array([p for _, p in known]))
    return [s for (s, _), b in zip(known, below, strict=True) if b]


async def wait_column_clear(link: GroundLink, sysid: int, others: list[int],
                            spec: SeparationSpec) -> None:
    """Return once no vehicle of ``others`` is under ``sysid``; ColumnBlocked after the
    timeout (the vehicle keeps holding)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + RECOVER_CLEAR_TIMEOUT_S
    logged: list[int] | None = None
    while True:
        below = vehicles_under(link, sysid, others, spec)
        if not below:
            return
        if below != logged:
            log.info("vehicle %d holds: vehicles %s below it", sysid, below)
            logged = below
        if loop.time() >= deadline:
            raise ColumnBlocked(f"vehicles {below} stayed below it for "
                                f"{RECOVER_CLEAR_TIMEOUT_S:.0f} s; it holds")
        await asyncio.sleep(RECOVER_POLL_S)


async def recover(link: GroundLink, sysid: int, others: list[int],
                  spec: SeparationSpec) -> str:
    """Hold, wait for a clear column, land, disarm; the outcome as a summary string
    (``landed`` or ``failed: …``)."""
    vehicle = link.vehicle(sysid)
    error: Exception | None = None
    for attempt in range(RECOVER_ATTEMPTS):
        try:
            await vehicle.hold()
            await wait_column_clear(link, sysid, others, spec)
            await vehicle.land()
            await vehicle.wait_for(lambda s: s.landed is LandedState.ON_GROUND,
                                   RECOVER_LAND_TIMEOUT_S, "landed")
            snap = vehicle.telemetry()
            if snap is not None and snap.armed:
                await vehicle.disarm()
            return "landed"
        except ColumnBlocked as exc:
            return f"failed: {exc}"
        except (CommandError, WaitTimeout) as exc:
            error = exc
            log.warning("vehicle %d: recovery attempt %d failed: %s", sysid, attempt + 1, exc)
            await asyncio.sleep(RECOVER_RETRY_WALL_S)
    return f"failed: {error}"
