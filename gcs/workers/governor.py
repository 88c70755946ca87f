"""The time governor: the mission clock pauses while the fleet cannot keep up, and resumes.

A slow process (a starved simulator, a late worker, a loaded ground station) shows as
*tracking lag*: a vehicle's measured position (carried to now at its measured velocity) far
from the setpoint it is flying at the same mission time. Flying on would make the fleet's
geometry differ from the verified plan's, so the governor pauses the mission instead, and a
slow process makes the mission slower, not unsafe.

Rule (:class:`GovernorLogic`, pure; shared-clock seconds, metres):

* **pause** when any active vehicle's lag exceeds ``pause_lag_m``, or the safety supervisor
  cannot predict (``safety_active``: the mission layer passes its hold-all state), or worker
  ticks run late (``workers_late``: a worker that owns vehicles has not reported for longer
  than the failover could fix — every worker late on a starved machine, or none left to take
  them over; :meth:`gcs.workers.failover.WorkerSupervisor.late_workers`);
* **resume** once every lag has been below ``resume_lag_m``, the supervisor idle and every
  worker on time for ``resume_hold_s`` in a row (hysteresis: no pause/resume chatter).

While paused the plan-time rate is 0 (the restart ramps up from rest even when the stop ramp
had not ended): the summary's ``slowest_rate`` is 0.0 after any pause, else 1.0.

To pause, plan time ramps down to rest for the whole fleet at once (:mod:`gcs.workers.timewarp`:
every vehicle decelerates along its plan, so at each instant the fleet stands in the plan's
own verified geometry for one plan time), on the global plan; the moving obstacles — scripted
on plan time — stand at the plan time of rest. On resume plan time ramps up again; the mission
clock gets a higher epoch with its offset grown by the shift (``swarm/<fleet>/mission/clock``:
the workers re-shift their references), the leg waits follow the offset, and the fleet returns
to the workers' trajectories once they are fresh again (the bridge's hold-off).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GovernorParams:
    pause_lag_m: float = 1.0  # a vehicle this far from its setpoint: pause
    resume_lag_m: float = 0.4  # every vehicle closer than this ...
    resume_hold_s: float = 1.0  # ... for this long (shared s), and the supervisor idle: resume
    period_s: float = 0.1  # shared seconds between checks

    def __post_init__(self) -> None:
        if not 0 < self.resume_lag_m < self.pause_lag_m:
            raise ValueError(f"governor: need 0 < resume_lag_m ({self.resume_lag_m}) < "
                             f"pause_lag_m ({self.pause_lag_m})")
        for name in ("resume_hold_s", "period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"governor: {name} must be > 0")


class Action(Enum):
    NONE = "none"
    PAUSE = "pause"
    RESUME = "resume"


@dataclass
class GovernorLogic:
    """Pause/resume decisions from (time, worst lag, supervisor active, workers late); no
    I/O."""

    params: GovernorParams = field(default_factory=GovernorParams)
    paused: bool = False
    _clear_since_s: float | None = None

    def update(self, t_s: float, worst_lag_m: float, safety_active: bool,
               workers_late: bool = False) -> Action:
        p = self.params
        lag = worst_lag_m if math.isfinite(worst_lag_m) else 0.0
        held = safety_active or workers_late
        if not self.paused:
            if lag > p.pause_lag_m or held:
                self.paused, self._clear_since_s = True, None
                return Action.PAUSE
            return Action.NONE
        if lag < p.resume_lag_m and not held:
            if self._clear_since_s is None:
                self._clear_since_s = t_s
            if t_s - self._clear_since_s >= p.resume_hold_s:
                self.paused, self._clear_since_s = False, None
                return Action.RESUME
        else:
            self._clear_since_s = None
        return Action.NONE


@dataclass
class Pause:
    t_s: float  # shared time it began
    reason: str
    duration_s: float = math.nan


class Governor:
    """Runs :class:`GovernorLogic` on the link's loop for a planned mission.

    ``lags(t_s)`` gives each active vehicle's tracking lag [m]; ``safety_active()`` the
    supervisor's state; ``late_workers()`` the names of the workers running late (none by
    default); ``freeze(t_s)`` / ``resume(t_s) -> shift_s`` act on the mission (plan time ramps
    down to rest for the whole fleet / ramps up again, the mission clock shifted by the
    returned seconds)."""

    def __init__(self, clock, lags: Callable[[float], dict[int, float]],
                 safety_active: Callable[[], bool], freeze: Callable[[float], None],
                 resume: Callable[[float], float], params: GovernorParams | None = None,
                 late_workers: Callable[[], list[str]] = list) -> None:
        self.clock, self.lags, self.safety_active = clock, lags, safety_active
        self.late_workers = late_workers
        self.freeze, self.resume = freeze, resume
        self.logic = GovernorLogic(params or GovernorParams())
        self.pauses: list[Pause] = []
        self.max_lag_m = 0.0
        self._task: asyncio.Task | None = None

    @property
    def paused(self) -> bool:
        return self.logic.paused

    def step(self, t_s: float) -> Action:
        lags = self.lags(t_s)
        worst = max(lags.values(), default=0.0)
        self.max_lag_m = max(self.max_lag_m, worst)
        active = self.safety_active()
        late = self.late_workers()
        action = self.logic.update(t_s, worst, active, bool(late))
        if action is Action.PAUSE:
            who = max(lags, key=lags.get) if lags else None
            if worst > self.logic.params.pause_lag_m:
                reason = f"vehicle {who} lags {worst:.2f} m"
            elif active:
                reason = "safety supervisor holding all"
            else:
                reason = f"workers {', '.join(late)} late"
            self.pauses.append(Pause(t_s, reason))
            log.warning("governor: mission clock paused at t=%.1f s (%s)", t_s, reason)
            self.freeze(t_s)
        elif action is Action.RESUME:
            pause = self.pauses[-1]
            pause.duration_s = self.resume(t_s)  # the shift the mission clock took
            log.warning("governor: mission clock resumed at t=%.1f s, %.1f s behind", t_s,
                        pause.duration_s)
        return action

    def start(self) -> None:
        self._task = asyncio.ensure_future(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None

    async def _run(self) -> None:
        wall = self.clock.wall_seconds(self.logic.params.period_s)
        while True:
            self.step(self.clock.now_s())
            await asyncio.sleep(wall)

    def summary(self) -> dict:
        done = [p.duration_s for p in self.pauses if math.isfinite(p.duration_s)]
        return {"pauses": len(self.pauses), "time_paused_s": round(float(np.sum(done)), 2),
                "max_lag_m": round(self.max_lag_m, 3), "paused_at_end": self.paused,
                "slowest_rate": 0.0 if self.pauses else 1.0,
                "log": [{"t_s": round(p.t_s, 2), "reason": p.reason,
                         "duration_s": None if math.isnan(p.duration_s)
                         else round(p.duration_s, 2)} for p in self.pauses]}
