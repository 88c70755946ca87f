"""What was flown, from measured telemetry at each message's own time (the summary's figures).

:class:`FlownRecord` keeps every position the link receives — each vehicle's
LOCAL_POSITION_NED in the fleet frame (own-origin vehicles converted with their offsets; a
position whose offset is not known yet is skipped), stamped with the shared-clock time of its
reception — for the whole run, takeoff to landing, whichever runner flies it.

:meth:`FlownRecord.figures` resamples every vehicle on one grid (``GRID_HZ``, linear
interpolation between a vehicle's own samples, as an outside judge of the tlog does) and
reports the separation, contact and clearance figures of :func:`gcs.workers.report.flight_report`.
Rules, each stated because an independent check of the tlog must give the same figures:

* A vehicle counts at a grid time while it is *airborne*: more than ``AIRBORNE_M`` above the
  lowest point it reported (its ground). Pairs count while both are airborne; vehicles standing
  on their spawn or landing spots are not flying.
* Between its first and last sample a vehicle is interpolated; after its last sample a vehicle
  that was lost is held at its last position (it may still be there: the others must stay
  clear of it); any other vehicle is not extrapolated.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field

import numpy as np

from gcs.model.separation import SeparationSpec
from gcs.model.world import World
from gcs.workers.report import flight_report

GRID_HZ = 20.0
AIRBORNE_M = 0.3


@dataclass
class _Series:
    t_s: array = field(default_factory=lambda: array("d"))
    n: array = field(default_factory=lambda: array("d"))
    e: array = field(default_factory=lambda: array("d"))
    d: array = field(default_factory=lambda: array("d"))

    def append(self, t_s: float, pos_ned_m: np.ndarray) -> None:
        if self.t_s and t_s <= self.t_s[-1]:
            return  # the same message seen again (a mode change re-notifies), or out of order
        self.t_s.append(t_s)
        self.n.append(float(pos_ned_m[0]))
        self.e.append(float(pos_ned_m[1]))
        self.d.append(float(pos_ned_m[2]))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.frombuffer(self.t_s, float)
        return t, np.column_stack([np.frombuffer(a, float) for a in (self.n, self.e, self.d)])


class FlownRecord:
    """Every received position of ``sysids`` (shared-clock seconds, fleet NED metres)."""

    def __init__(self, sysids: list[int]) -> None:
        self.sysids = list(sysids)
        self._series = {s: _Series() for s in self.sysids}
        self.lost: set[int] = set()

    def add(self, sysid: int, t_s: float, pos_ned_m: np.ndarray) -> None:
        """One measured position (ignored unless finite and of a known vehicle)."""
        series = self._series.get(sysid)
        if series is None or not math.isfinite(t_s) or not np.all(np.isfinite(pos_ned_m)):
            return
        series.append(t_s, pos_ned_m)

    def on_snapshot(self, snap) -> None:
        """A :meth:`gcs.link.telemetry.Telemetry.on_update` callback."""
        if snap is not None and snap.has_position:
            self.add(snap.sysid, snap.t_s, snap.pos_ned_m)

    def samples(self) -> int:
        return sum(len(s.t_s) for s in self._series.values())

    def grid(self, hz: float = GRID_HZ) -> tuple[np.ndarray, np.ndarray]:
        """(T,) grid times and (T, N, 3) positions, NaN where a vehicle does not count."""
        data = {s: self._series[s].arrays() for s in self.sysids if len(self._series[s].t_s) >= 2}
        if not data:
            return np.zeros(0), np.zeros((0, len(self.sysids), 3))
        t0 = min(t[0] for t, _ in data.values())
        t1 = max(t[-1] for t, _ in data.values())
        grid = np.arange(t0, t1 + 0.5 / hz, 1.0 / hz)
        pos = np.full((len(grid), len(self.sysids), 3), np.nan)
        for k, s in enumerate(self.sysids):
            if s not in data:
                continue
            t, p = data[s]
            inside = (grid >= t[0]) & (grid <= t[-1])
            for c in range(3):
                pos[inside, k, c] = np.interp(grid[inside], t, p[:, c])
            if s in self.lost:
                pos[grid > t[-1], k] = p[-1]
            ground_down = float(np.max(p[:, 2]))
            on_ground = ~(pos[:, k, 2] < ground_down - AIRBORNE_M)
            pos[on_ground, k] = np.nan
        return grid, pos

    def figures(self, spec: SeparationSpec, world: World, obstacle_offset_s: float = math.nan,
                moving_from_s: float = math.inf) -> dict:
        """The flown figures (see the module docstring), with the sample counts."""
        t, pos = self.grid()
        out = flight_report(t, pos, spec, world, obstacle_offset_s, moving_from_s)
        out["samples"] = self.samples()
        out["grid_hz"] = GRID_HZ
        return out
