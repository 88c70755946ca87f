"""The outcome of a flight: one status, its reasons and its exit code (the one home of the rule).

A run is ``ok`` only if it completed *and* the flown figures (measured telemetry,
:mod:`gcs.mission.flown`) hold: separation ratio ≥ 1, every static and moving clearance ≥ the
vehicle radius, no vehicle lost. Otherwise the status names the most severe reason, and
``problems`` lists every one of them:

=====================  ====  ==========================================================
status                 exit  when
=====================  ====  ==========================================================
separation_violated    3     flown separation-spec ratio < 1 (two vehicles too close)
clearance_violated     4     a vehicle came closer to an obstacle than its radius
vehicle_lost           5     a vehicle went silent past the liveness timeout
aborted                6     the mission did not complete (a command failed, a timeout,
                             no plan, a landing that did not finish)
interrupted            130   the operator stopped it (Ctrl-C / SIGTERM), nothing worse
ok                     0     completed, and every figure holds
=====================  ====  ==========================================================

Exit code 1 stays for errors before anything flew (bad scenario, no vehicles), 2 for usage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum


class Status(Enum):
    OK = "ok"
    SEPARATION_VIOLATED = "separation_violated"
    CLEARANCE_VIOLATED = "clearance_violated"
    VEHICLE_LOST = "vehicle_lost"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"


# Most severe first: the status is the first of these that applies.
SEVERITY = (Status.SEPARATION_VIOLATED, Status.CLEARANCE_VIOLATED, Status.VEHICLE_LOST,
            Status.ABORTED, Status.INTERRUPTED)

EXIT_CODES = {Status.OK: 0, Status.SEPARATION_VIOLATED: 3, Status.CLEARANCE_VIOLATED: 4,
              Status.VEHICLE_LOST: 5, Status.ABORTED: 6, Status.INTERRUPTED: 130}


@dataclass
class Outcome:
    """What happened, gathered during the run; :meth:`status` judges it."""

    completed: bool = False
    interrupted: bool = False
    aborted_because: str | None = None
    lost: dict[int, float] = field(default_factory=dict)  # sysid -> shared time it was lost

    def problems(self, flown: dict, vehicle_radius_m: float) -> list[str]:
        """Every reason the run is not ok, most severe first (empty: ok)."""
        out: list[tuple[Status, str]] = []
        ratio = flown.get("min_separation_ratio", math.inf)
        if _finite(ratio) and ratio < 1.0:
            out.append((Status.SEPARATION_VIOLATED, f"flown separation ratio {ratio:.3f} < 1"))
        for key, what in (("min_static_clearance_m", "static obstacle"),
                          ("min_moving_clearance_m", "moving obstacle")):
            c = flown.get(key, math.inf)
            if _finite(c) and c < vehicle_radius_m:
                out.append((Status.CLEARANCE_VIOLATED,
                            f"{what} clearance {c:.3f} m < vehicle radius {vehicle_radius_m} m"))
        for sysid in sorted(self.lost):
            out.append((Status.VEHICLE_LOST, f"vehicle {sysid} lost at t={self.lost[sysid]:.1f} s"))
        if self.aborted_because is not None:
            out.append((Status.ABORTED, self.aborted_because))
        elif not self.completed and not self.interrupted:
            out.append((Status.ABORTED, "the mission did not complete"))
        if self.interrupted:
            out.append((Status.INTERRUPTED, "stopped by the operator"))
        out.sort(key=lambda item: SEVERITY.index(item[0]))
        return [f"{s.value}: {text}" for s, text in out]

    def status(self, flown: dict, vehicle_radius_m: float) -> Status:
        problems = self.problems(flown, vehicle_radius_m)
        return Status(problems[0].split(":", 1)[0]) if problems else Status.OK


def _finite(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def exit_code(status: str) -> int:
    """The process exit code of a summary's ``status`` (1 for an unknown one)."""
    try:
        return EXIT_CODES[Status(status)]
    except ValueError:
        return 1
