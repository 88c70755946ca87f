"""The safety supervisor: the barrier filter run on measured telemetry, at the telemetry rate,
overriding the setpoints of threatened vehicles only (docs/safety.md).

On the link's event loop, every ``1/rate_hz`` wall seconds (:meth:`SafetySupervisor.step`):

1. each supervised vehicle's *measured* state (``link.telemetry.snapshot``) and its age;
2. that state carried to now, then on to now + ``response_s`` (when a command sent now takes
   effect), each vehicle flying the accelerations commanded ``response_s`` earlier
   (gcs/safety/delay.py: what it was sent before this step cannot be taken back);
3. its nominal acceleration, from the latest setpoint the stream sampled for it (the stream
   filter hook records it) through the autopilot's tracking law, at its state now;
4. the barrier filter (one QP) over every vehicle that has both, on the states at
   now + ``response_s``;
5. vehicles whose acceleration the filter changed are *overridden*: until they have been clear
   for ``clear_hold_s``, every setpoint the stream sends them is the filtered acceleration's
   setpoint (:func:`~gcs.safety.setpoints.setpoint_from_acceleration`) from their state carried
   to the send time; everyone else's setpoint passes unchanged;
6. hold-all: a vehicle whose telemetry is older than ``stale_timeout_s`` while it is within
   the filter's range of another cannot be predicted; then every other vehicle is braked to a
   stop and the hold-all listeners are called, until it is fresh again (or far away).

``active`` is True while anything is overridden (the mission layer pauses its clock on it).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gcs.clock import SharedClock
from gcs.model.geometry import Shape
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Setpoint
from gcs.safety.barrier import (
    BarrierParams,
    BarrierResult,
    braking_acceleration,
    filter_predicted,
)
from gcs.safety.delay import CommandHistory, carry
from gcs.safety.setpoints import TrackingModel, nominal_acceleration, setpoint_from_acceleration
from gcs.safety.stats import HoldAll, Intervention, SupervisorStats

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SupervisorParams:
    """Runtime settings (shared-clock seconds unless named wall)."""

    barrier: BarrierParams = field(default_factory=BarrierParams)
    tracking: TrackingModel = field(default_factory=TrackingModel)
    rate_hz: float = 20.0  # filter runs per wall second (the telemetry rate)
    stale_timeout_s: float = 0.5  # measured state older than this cannot be predicted
    clear_hold_s: float = 0.5  # an override ends after the filter left it alone this long
    command_timeout_s: float = 1.0  # a vehicle no setpoint was sampled for this long: ignored
    latency_s: float = 0.0  # added to every telemetry age (link latency t_s does not see)
    # The vehicle flies a commanded acceleration this long after it is sent (attitude lag:
    # gcs/safety/delay.py). 0.2 s: the simulated airframe's fitted 0.18–0.19 s, rounded up.
    # A real PX4 multicopter is of the same order (MC_ROLL_P 6.5 /s, rate loop, motors).
    response_s: float = 0.2
    # Hold-all brakes the predictable vehicles itself. A mission with a time governor sets
    # this False: the governor stops plan time for the whole fleet along its plan (stale
    # vehicles included), which a brake of the fresh vehicles alone would not.
    brake_on_hold_all: bool = True


@dataclass
class _Override:
    t_s: float  # the state below is at this time (shared clock)
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    u_ned_m_s2: np.ndarray
    last_changed_s: float


class SafetySupervisor:
    """``SafetySupervisor(link, sysids, spec, params, clock)``; ``start()`` on the loop,
    ``close()``. ``link`` needs ``telemetry.snapshot(sysid)``, ``stream.set_filter`` and
    ``stream.period_s``."""

    def __init__(self, link, sysids: list[int], spec: SeparationSpec,
                 params: SupervisorParams | None = None, clock: SharedClock | None = None,
                 obstacles: Sequence[Shape] = ()) -> None:
        self.link, self.spec = link, spec
        self.obstacles = tuple(obstacles)  # static shapes every vehicle keeps its clearance from
        self.params = params or SupervisorParams()
        self.clock = clock or link.clock
        self.sysids = list(sysids)
        self.stats = SupervisorStats()
        self.last_result: BarrierResult | None = None
        self._commanded: dict[int, Setpoint] = {}  # latest sampled setpoint (nominal)
        self._commanded_at: dict[int, float] = {}
        self._history: dict[int, CommandHistory] = {}  # accelerations in effect, per vehicle
        self._overrides: dict[int, _Override] = {}
        self._episode: Intervention | None = None
        self._hold_all: HoldAll | None = None
        self._hold_listeners: list[Callable[[HoldAll], None]] = []
        self._active_listeners: list[Callable[[bool], None]] = []
        self._handle: asyncio.TimerHandle | None = None
        self._lead_s = 0.5 * link.stream.period_s

    # ------------------------------------------------------------ API
    @property
    def active(self) -> bool:
        """Intervening now: some vehicle's setpoints are overridden (or all are held)."""
        return bool(self._overrides) or self._hold_all is not None

    @property
    def holding_all(self) -> bool:
        return self._hold_all is not None

    def overridden(self) -> list[int]:
        return sorted(self._overrides)

    def on_hold_all(self, listener: Callable[[HoldAll], None]) -> None:
        """Call ``listener(event)`` when the supervisor escalates to hold-all."""
        self._hold_listeners.append(listener)

    def on_active(self, listener: Callable[[bool], None]) -> None:
        """Call ``listener(active)`` whenever ``active`` changes."""
        self._active_listeners.append(listener)

    def start(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self.link.stream.set_filter(self.filter_setpoint)
        self._loop = loop or asyncio.get_running_loop()
        self._next = self._loop.time()
        self._schedule()

    def close(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
        self.link.stream.set_filter(None)
        self._finish_episode(self.clock.now_s())

    # ------------------------------------------------------------ the stream hook
    def filter_setpoint(self, sysid: int, t_s: float, sp: Setpoint) -> Setpoint:
        """The stream's filter: records the commanded setpoint, returns the override's."""
        self._commanded[sysid] = sp
        self._commanded_at[sysid] = t_s
        ov = self._overrides.get(sysid)
        if ov is None:
            return sp
        dt = max(t_s - ov.t_s, 0.0)
        pos = ov.pos_ned_m + ov.vel_ned_m_s * dt + 0.5 * ov.u_ned_m_s2 * dt * dt
        vel = ov.vel_ned_m_s + ov.u_ned_m_s2 * dt
        return setpoint_from_acceleration(t_s, pos, vel, ov.u_ned_m_s2, self._lead_s,
                                          sp.yaw_rad)

    # ------------------------------------------------------------ the step
    def _schedule(self) -> None:
        period = 1.0 / self.params.rate_hz
        now = self._loop.time()
        self._next += period
        if self._next < now:  # late by more than a period: skip, never bunch
            self._next = now + period
        self._handle = self._loop.call_at(self._next, self._on_timer)

    def _on_timer(self) -> None:
        try:
            self.step(self.clock.now_s())
        except Exception:  # the supervisor must keep running; the failure is logged
            log.exception("safety supervisor step failed")
            self.stats.step_errors += 1
        finally:
            self._schedule()

    def step(self, now_s: float) -> BarrierResult | None:
        """One filter run at shared time ``now_s``; returns the filter's result (None when
        fewer than two vehicles can be supervised)."""
        was_active = self.active
        self.stats.tick(now_s, was_active)
        p = self.params
        ids, pos_now, vel_now, pos_eff, vel_eff, horizon, u_nom = [], [], [], [], [], [], []
        stale = []
        for sysid in self.sysids:
            snap = self.link.telemetry.snapshot(sysid)
            if snap is None or not snap.has_position:
                continue
            t_meas = snap.t_s - p.latency_s
            a = max(now_s - t_meas, 0.0)
            if a > p.stale_timeout_s:
                stale.append((sysid, snap.pos_ned_m, a))
                continue
            t_cmd = self._commanded_at.get(sysid)
            if t_cmd is None or now_s - t_cmd > p.command_timeout_s:
                continue
            hist = self._history.setdefault(sysid, CommandHistory(
                p.response_s + p.stale_timeout_s + 1.0))
            u_first = nominal_acceleration(self._commanded[sysid], snap.pos_ned_m,
                                           snap.vel_ned_m_s, p.tracking)
            q, w = carry(snap.pos_ned_m, snap.vel_ned_m_s, t_meas, now_s, hist, p.response_s,
                         u_first)
            u_k = nominal_acceleration(self._commanded[sysid], q, w, p.tracking)
            q_eff, w_eff = carry(q, w, now_s, now_s + p.response_s, hist, p.response_s, u_k)
            ids.append(sysid)
            pos_now.append(q)
            vel_now.append(w)
            pos_eff.append(q_eff)
            vel_eff.append(w_eff)
            # The delay bounds grow over the measurement's age only: the response-delay model
            # itself is conservative on the airframe with no allowance (test_response_delay).
            horizon.append(a)
            u_nom.append(u_k)
        self.stats.steps += 1
        pos_a = np.array(pos_now).reshape(-1, 3)
        self._check_stale(now_s, stale, ids, pos_a)
        if len(ids) < 2:
            self._release_all(now_s)
            self._notify_active(was_active)
            return None
        b = p.barrier
        u_nom_a = np.array(u_nom)
        res = filter_predicted(np.array(pos_eff), np.array(vel_eff), u_nom_a, self.spec, b,
                               np.array(horizon), period_s=1.0 / p.rate_hz,
                               obstacles=self.obstacles)
        self.last_result = res
        self.stats.observe(now_s, res, self.spec.pairwise_min_ratio(pos_a)[0])
        u = res.u_ned_m_s2
        if self._hold_all is not None and p.brake_on_hold_all:
            u = braking_acceleration(res.vel_pred_ned_m_s, b.a_max_m_s2,
                                     self.link.stream.period_s)
            changed = np.ones(len(ids), bool)
        else:
            changed = res.changed | (res.involved if res.status.braking else False)
        for k, sysid in enumerate(ids):
            ov = self._overrides.get(sysid)
            if changed[k]:
                self._overrides[sysid] = _Override(now_s, pos_now[k], vel_now[k], u[k], now_s)
            elif ov is not None:
                if now_s - ov.last_changed_s >= p.clear_hold_s:
                    del self._overrides[sysid]
                else:  # still held: fly the (now unchanged) filtered acceleration
                    self._overrides[sysid] = _Override(now_s, pos_now[k], vel_now[k], u[k],
                                                       ov.last_changed_s)
            self._history[sysid].add(now_s, u[k] if sysid in self._overrides else u_nom_a[k])
        for sysid in [s for s in self._overrides if s not in ids]:
            del self._overrides[sysid]  # no longer supervisable: the stream's own rules apply
        self._track_episode(now_s, ids, res, changed)
        self._notify_active(was_active)
        return res

    # ------------------------------------------------------------ bookkeeping
    def _check_stale(self, now_s: float, stale: list, ids: list[int], pos: np.ndarray) -> None:
        r = self.params.barrier.range_m
        near = [s for s, q, _ in stale if len(ids) and np.min(
            np.linalg.norm(pos - q, axis=1)) < r]
        if near and self._hold_all is None:
            ages = {s: round(a, 3) for s, _, a in stale if s in near}
            self._hold_all = HoldAll(now_s, tuple(near), f"telemetry older than "
                                     f"{self.params.stale_timeout_s} s near others: {ages}")
            self.stats.escalations.append(self._hold_all)
            log.warning("safety: hold-all at t=%.2f s: %s", now_s, self._hold_all.reason)
            for listener in self._hold_listeners:
                listener(self._hold_all)
        elif not near and self._hold_all is not None:
            log.warning("safety: hold-all cleared at t=%.2f s", now_s)
            self._hold_all = None

    def _release_all(self, now_s: float) -> None:
        self._overrides.clear()
        self._finish_episode(now_s)

    def _track_episode(self, now_s: float, ids: list[int], res: BarrierResult,
                       changed: np.ndarray) -> None:
        if self._overrides and self._episode is None:
            act = np.flatnonzero(res.active)
            vehicles = tuple(sorted(ids[k] for k in np.flatnonzero(changed)))
            pairs = tuple((ids[res.pair_i[k]], ids[res.pair_j[k]],
                           float(np.linalg.norm(res.pos_pred_ned_m[res.pair_i[k]]
                                                - res.pos_pred_ned_m[res.pair_j[k]])),
                           float(res.ratio[k]), float(res.h_m_s[k])) for k in act)
            self._episode = Intervention(now_s, vehicles, pairs, res.status.value)
            log.info("safety: intervention at t=%.2f s on %s (%s): %s", now_s, vehicles,
                     res.status.value, ", ".join(
                         f"{a}-{b} d={d:.2f} m ratio={r:.2f} h={h:.2f} m/s"
                         for a, b, d, r, h in pairs))
        elif self._episode is not None:
            self._episode.extend(now_s, res, ids)
            if not self._overrides:
                self._finish_episode(now_s)

    def _finish_episode(self, now_s: float) -> None:
        if self._episode is not None:
            self._episode.end_s = now_s
            self.stats.interventions.append(self._episode)
            log.info("safety: intervention ended at t=%.2f s (%.2f s, worst ratio %.2f)",
                     now_s, now_s - self._episode.start_s, self._episode.worst_ratio)
            self._episode = None

    def _notify_active(self, was_active: bool) -> None:
        if self.active != was_active:
            for listener in self._active_listeners:
                listener(self.active)
