"""What the safety supervisor did: interventions, escalations and the figures of its summary."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs.safety.barrier import BarrierResult

PairLog = tuple[int, int, float, float, float]  # sysid a, sysid b, distance m, ratio, h m/s


@dataclass(frozen=True)
class HoldAll:
    """An escalation: prediction impossible for ``sysids`` (shared-clock time ``t_s``)."""

    t_s: float
    sysids: tuple[int, ...]
    reason: str


@dataclass
class Intervention:
    """One episode of overriding: from the first override to the moment none is left."""

    start_s: float
    vehicles: tuple[int, ...]  # overridden when it began
    pairs: tuple[PairLog, ...]  # the active pairs when it began
    status: str  # the filter's status when it began
    end_s: float = math.nan
    worst_ratio: float = math.inf  # smallest ratio of an active pair during it, predicted
    # to when a command sent then takes effect (SupervisorParams.response_s)
    all_vehicles: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.all_vehicles |= set(self.vehicles)
        if self.pairs:
            self.worst_ratio = min(r for _, _, _, r, _ in self.pairs)

    def extend(self, t_s: float, res: BarrierResult, ids: list[int]) -> None:
        act = np.flatnonzero(res.active)
        if len(act):
            self.worst_ratio = min(self.worst_ratio, float(np.min(res.ratio[act])))
        self.all_vehicles |= {ids[k] for k in np.flatnonzero(res.changed)}

    def as_dict(self) -> dict:
        return {"start_s": round(self.start_s, 3), "end_s": round(self.end_s, 3),
                "vehicles": sorted(self.all_vehicles), "status": self.status,
                "worst_ratio": round(self.worst_ratio, 4),
                "pairs": [{"a": a, "b": b, "distance_m": round(d, 3), "ratio": round(r, 4),
                           "h_m_s": round(h, 3)} for a, b, d, r, h in self.pairs]}


@dataclass
class SupervisorStats:
    steps: int = 0
    step_errors: int = 0
    filtered_steps: int = 0  # the QP changed an acceleration
    braking_steps: int = 0  # infeasible / solver failed: the involved braked
    time_active_s: float = 0.0
    worst_ratio: float = math.inf  # smallest ratio among the supervised (states carried to now)
    interventions: list[Intervention] = field(default_factory=list)
    escalations: list[HoldAll] = field(default_factory=list)
    _last_s: float = math.nan

    def observe(self, t_s: float, res: BarrierResult, min_ratio: float) -> None:
        self.filtered_steps += res.status.value in ("filtered", "inaccurate")
        self.braking_steps += res.status.braking
        self.worst_ratio = min(self.worst_ratio, min_ratio)

    def tick(self, t_s: float, active: bool) -> None:
        """Account the time since the previous step as intervening when ``active``."""
        if active and math.isfinite(self._last_s):
            self.time_active_s += t_s - self._last_s
        self._last_s = t_s

    def summary(self) -> dict:
        """Counts and figures for the run summary (JSON-ready)."""
        return {"steps": self.steps, "interventions": len(self.interventions),
                "filtered_steps": self.filtered_steps, "braking_steps": self.braking_steps,
                "time_intervening_s": round(self.time_active_s, 3),
                "worst_ratio": None if math.isinf(self.worst_ratio) else round(
                    self.worst_ratio, 4),
                "escalations": len(self.escalations), "step_errors": self.step_errors,
                "intervention_log": [i.as_dict() for i in self.interventions],
                "escalation_log": [{"t_s": round(e.t_s, 3), "sysids": list(e.sysids),
                                    "reason": e.reason} for e in self.escalations]}
