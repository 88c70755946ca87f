"""Worker liveness and failover: the ground station watches its planning workers and moves the
vehicles of a dead or stalled one to the others within a fraction of a second.

:class:`WorkerSupervisor` runs on the link's event loop beside the bridge. It publishes the
vehicle → worker :class:`~gcs.bus.messages.Assignment` (epoch 1: the pool's groups) on
``swarm/<fleet>/mission/assignment``, re-publishes it every :data:`REPUBLISH_S` (no history on
the bus: a late or resumed worker gets it), gives the same map to the bridge
(:meth:`gcs.workers.bridge.Bridge.set_owners`: a vehicle's trajectories are taken only from its
assigned worker) and checks every :data:`CHECK_PERIOD_S` each worker's signs of life:

* **exited** — the process the pool started has exited (SIGKILL, crash);
* **liveliness** — its Zenoh liveliness token has gone (process or machine lost; a hung one
  after the bus lease, 1 s);
* **stalled** — no tick report (``swarm/<fleet>/worker/<name>/tick``) for more than
  ``stall_s`` of shared time (default :data:`STALL_PERIODS` tick periods: 0.3 s at 10 Hz), or
  none at all within :data:`JOIN_GRACE_S` of the supervisor's start.

On a failure it computes a new assignment over the live workers (for a stalled one, only
over the workers ticking on time now — when every worker is late, the machine is starved and
moving vehicles would only load another late worker; the assignment then stays)
(:func:`gcs.workers.assignment.rebalance`: the failed worker's vehicles go to the least loaded
survivors, loads within one), publishes it with the next epoch — every worker loads the whole
fleet's plan, so the new owner plans them at its next tick — and hands it to the bridge. A
worker whose process has exited is restarted (``WorkerPool.restart``, at most
``max_restarts`` times; a hung one — stalled, or its token lapsed while its process lives —
is not: it may come back); the replacement rejoins from the bus and, like a failed worker that
recovers, gets vehicles back once it has ticked steadily for :data:`READMIT_S`.

Each failure is a record in ``pool.failovers`` (shared seconds): ``t_detected_s``, ``worker``,
``reason``, ``vehicles``, ``taken_over_by`` (worker → vehicles), ``epoch``, ``last_tick_s``
(its last report), ``detection_latency_s`` (detection − last report), ``resumed_after_s``
(detection → every moved vehicle has a trajectory from its new owner on the bus) and
``latency_s`` (last report → resumed: the whole outage; ``gcs bench faults`` reports its
maximum as ``recover_s``); None while not resumed.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

from gcs.bus import Assignment, Subscription, SwarmBus, VehicleTrajectory, WorkerTick
from gcs.clock import SharedClock
from gcs.workers.assignment import rebalance
from gcs.workers.processes import WorkerPool, WorkerProcess, WorkerStartError

if TYPE_CHECKING:
    from gcs.workers.bridge import Bridge

log = logging.getLogger(__name__)

STALL_PERIODS = 3  # tick periods without a report before a worker counts as stalled
CHECK_PERIOD_S = 0.05  # shared seconds between checks
REPUBLISH_S = 0.25  # shared seconds between re-publications of the assignment
JOIN_GRACE_S = 3.0  # shared seconds a watched worker has to report its first tick
FRESH_PERIODS = 2.5  # reports at most this many tick periods apart: a worker on time
READMIT_S = 1.0  # shared seconds of steady ticks before a (re)joining worker gets vehicles
MAX_RESTARTS = 3
LATE_SLACK_S = 2 * CHECK_PERIOD_S  # past stall_s: the failover's checks had their chance


class Reason(StrEnum):
    EXITED = "exited"
    LIVELINESS = "liveliness"
    STALLED = "stalled"


@dataclass
class WorkerWatch:
    """What the supervisor knows of one worker (shared-clock seconds of the ground)."""

    name: str
    since_s: float  # watched from
    process: WorkerProcess | None = None
    last_tick_s: float | None = None  # arrival of its last tick report
    steady_since_s: float | None = None  # start of its current run of reports ≤ stall_s apart
    on_time_since_s: float | None = None  # start of its current run of reports ≤ fresh_s apart
    epoch: int = 0  # the assignment epoch its last report followed
    token: bool = False  # its liveliness token is present
    seen_token: bool = False
    failed: Reason | None = None
    healthy_since_s: float | None = None  # failed, but running, token and ticks since


@dataclass
class _Pending:
    """A failover waiting for the moved vehicles' first trajectories from their new owners."""

    record: dict
    detected_s: float
    last_tick_s: float
    owners: dict[int, str]
    arrived_s: dict[int, float] = field(default_factory=dict)


class WorkerSupervisor:
    """Watches ``pool``'s workers on ``bus`` and fails their vehicles over (module docstring).
    ``start()`` on the running loop (after ``pool.begin()``), ``await stop()`` before
    ``pool.stop()``."""

    def __init__(self, pool: WorkerPool, bus: SwarmBus, clock: SharedClock,
                 bridge: Bridge | None = None, stall_s: float | None = None,
                 restart: bool = True, max_restarts: int = MAX_RESTARTS) -> None:
        if not pool.assigned:
            raise ValueError("the supervisor needs a WorkerPool(assigned=True)")
        self.pool, self.bus, self.clock, self.bridge = pool, bus, clock, bridge
        self.stall_s = STALL_PERIODS / pool.rate_hz if stall_s is None else stall_s
        self.fresh_s = min(self.stall_s, FRESH_PERIODS / pool.rate_hz)
        self.restart, self.max_restarts = restart, max_restarts
        self.sysids = pool.sysids
        self.assignment = Assignment(1, pool.initial_owners())
        self.rebalances: list[dict] = []
        self.history: list[tuple[float, Assignment]] = []  # (shared s applied, assignment)
        self.restarts: list[dict] = []
        self._watch: dict[str, WorkerWatch] = {}
        self._pending: list[_Pending] = []
        self._lock = threading.Lock()
        self._subs: list[Subscription] = []
        self._task: asyncio.Task | None = None
        self._restarting: set[asyncio.Future] = set()
        self._published_s = -float("inf")
        self._checked_s = -float("inf")

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Publish the first assignment, subscribe, and start checking (on the running loop)."""
        self.start_watching()
        self._task = asyncio.get_running_loop().create_task(self._run())

    def start_watching(self) -> None:
        """Publish the first assignment and subscribe; :meth:`check` does the rest (what
        :meth:`start` runs periodically)."""
        now = self.clock.now_s()
        for name in self.pool.names:
            self._watch[name] = WorkerWatch(name, now, self.pool.worker(name))
        self._subs = [self.bus.subscribe_worker_ticks(self._on_tick),
                      self.bus.subscribe_workers(self._on_token),
                      self.bus.subscribe_trajectories(self._on_trajectory)]
        self._apply(self.assignment)
        self._checked_s = now

    async def stop(self) -> None:
        """Stop checking and wait for restarts under way (their processes stay in the pool,
        which stops them)."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        if self._restarting:
            await asyncio.gather(*self._restarting, return_exceptions=True)
        for sub in self._subs:
            sub.close()
        self._subs = []

    async def _run(self) -> None:
        wall = self.clock.wall_seconds(CHECK_PERIOD_S)
        while True:
            await asyncio.sleep(wall)
            self.check()

    # ------------------------------------------------------------ bus callbacks (bus thread)
    def _watch_of(self, name: str, now: float) -> WorkerWatch:
        watch = self._watch.get(name)
        if watch is None:  # a worker we did not start: a restart, or one on another machine
            watch = self._watch[name] = WorkerWatch(name, now)
        return watch

    def _on_tick(self, tick: WorkerTick) -> None:
        now = self.clock.now_s()
        with self._lock:
            w = self._watch_of(tick.worker, now)
            if w.last_tick_s is None or now - w.last_tick_s > self.stall_s:
                w.steady_since_s = now
            if w.last_tick_s is None or now - w.last_tick_s > self.fresh_s:
                w.on_time_since_s = now
            w.last_tick_s, w.epoch = now, tick.epoch

    def _on_token(self, name: str, alive: bool) -> None:
        with self._lock:
            w = self._watch_of(name, self.clock.now_s())
            w.token = alive
            w.seen_token |= alive

    def _on_trajectory(self, message: VehicleTrajectory) -> None:
        now = self.clock.now_s()
        with self._lock:
            for p in self._pending:
                if (message.worker == p.owners.get(message.vehicle_id)
                        and message.vehicle_id not in p.arrived_s):
                    p.arrived_s[message.vehicle_id] = now

    # ------------------------------------------------------------ the check
    def check(self) -> None:
        """One pass: detect failures and recoveries, reassign, re-publish, close records."""
        now = self.clock.now_s()
        # A check that comes late (the ground's own loop held up) judges no stall: the tick
        # reports may have waited behind the same hold-up.
        on_time = now - self._checked_s <= self.stall_s
        self._checked_s = now
        with self._lock:
            failed = []
            for w in self._watch.values():
                if w.failed is None and self._member(w):
                    reason = self._failure(w, now)
                    if reason is Reason.STALLED and not on_time:
                        reason = None
                    if reason is not None:
                        w.failed, w.healthy_since_s = reason, None
                        failed.append(w)
                elif w.failed is not None and self._recovered(w, now):
                    log.info("worker %s recovered (ticking again)", w.name)
                    w.failed = None
            live = {w.name for w in self._watch.values() if self._candidate(w, now)}
            self._resolve_pending()
            if any(w.failed is Reason.STALLED and w.name in self.assignment.owners.values()
                   for w in self._watch.values()):
                # A stalled worker's vehicles go only to a worker ticking on time now: when
                # every worker is late (the machine is starved), moving vehicles between them
                # only adds load to another late one, and the fleet flies the verified plan
                # meanwhile (the bridge's fallback).
                live = {n for n in live if self._on_time(self._watch[n], now)}
        # With no live worker the assignment stays: nobody could take the vehicles over, and
        # their owner's trajectories are the fleet's best if it comes back.
        owners = rebalance(self.assignment.owners, self.sysids, live) if live else \
            dict(self.assignment.owners)
        if owners != dict(self.assignment.owners):
            moved = {v: (self.assignment.owners.get(v), owners.get(v)) for v in self.sysids
                     if self.assignment.owners.get(v) != owners.get(v)}
            self._apply(Assignment(self.assignment.epoch + 1, owners))
            if failed:
                for w in failed:
                    self._record(w, now, moved)
            else:
                self.rebalances.append({"t_s": round(now, 3), "epoch": self.assignment.epoch,
                                        "moved": {v: list(m) for v, m in moved.items()}})
        else:
            for w in failed:
                self._record(w, now, {})
            if now - self._published_s >= REPUBLISH_S:
                self._publish()
        for w in failed:  # a hung process (stalled, or its token lapsed) may come back
            if self.restart and w.process is not None and w.process.proc.poll() is not None:
                self._restart(w.name)

    def late_workers(self) -> list[str]:
        """Workers that own vehicles and, having reported, have not for longer than the
        failover could fix (stall_s + :data:`LATE_SLACK_S`): their vehicles' local plans are
        stale and no failover moved them — every worker late on a starved machine, or none
        left to take them. The governor pauses on them (gcs.workers.governor). A pool that
        never ticked (its start failed) is not late: the fleet flies the verified plan, and
        the report says why (``worker_error``)."""
        now = self.clock.now_s()
        owners = set(self.assignment.owners.values())
        with self._lock:
            return sorted(w.name for w in self._watch.values()
                          if w.name in owners and w.last_tick_s is not None
                          and now - w.last_tick_s > self.stall_s + LATE_SLACK_S)

    def _member(self, w: WorkerWatch) -> bool:
        """Watched for failure: started by the pool, or following the assignment."""
        return w.process is not None or w.epoch > 0

    def _failure(self, w: WorkerWatch, now: float) -> Reason | None:
        if w.process is not None and w.process.proc.poll() is not None:
            return Reason.EXITED
        if w.seen_token and not w.token:
            return Reason.LIVELINESS
        if w.last_tick_s is None:
            return Reason.STALLED if now - w.since_s > JOIN_GRACE_S else None
        return Reason.STALLED if now - w.last_tick_s > self.stall_s else None

    def _recovered(self, w: WorkerWatch, now: float) -> bool:
        """A failed worker is back once it has been healthy — its process running, its token
        present and its reports no more than stall_s apart — at every check for READMIT_S."""
        healthy = ((w.process is None or w.process.proc.poll() is None) and w.token
                   and w.last_tick_s is not None and now - w.last_tick_s <= self.stall_s)
        if not healthy:
            w.healthy_since_s = None
            return False
        if w.healthy_since_s is None:
            w.healthy_since_s = now
        return now - w.healthy_since_s >= READMIT_S

    def _on_time(self, w: WorkerWatch, now: float) -> bool:
        """Reports no more than :data:`FRESH_PERIODS` tick periods apart, the last one
        included, for :data:`READMIT_S`."""
        return (w.last_tick_s is not None and now - w.last_tick_s <= self.fresh_s
                and w.on_time_since_s is not None and now - w.on_time_since_s >= READMIT_S)

    def _candidate(self, w: WorkerWatch, now: float) -> bool:
        """May own vehicles: a member not failed that owns some already (the failure checks
        watch it), or one that has ticked steadily for READMIT_S."""
        if w.failed is not None or not self._member(w):
            return False
        if w.name in self.assignment.owners.values():
            return True
        return (w.last_tick_s is not None and now - w.last_tick_s <= self.stall_s
                and w.steady_since_s is not None and now - w.steady_since_s >= READMIT_S)

    # ------------------------------------------------------------ actions
    def _apply(self, assignment: Assignment) -> None:
        self.assignment = assignment
        if self.bridge is not None:
            self.bridge.set_owners(assignment.owners)
        self.history.append((self.clock.now_s(), assignment))
        self._publish()
        log.info("assignment epoch %d: %s", assignment.epoch,
                 {w: list(assignment.vehicles_of(w))
                  for w in sorted(set(assignment.owners.values()))})

    def _publish(self) -> None:
        self.bus.publish_assignment(self.assignment)
        self._published_s = self.clock.now_s()

    def _record(self, w: WorkerWatch, now: float, moved: dict[int, tuple]) -> None:
        mine = sorted(v for v, (old, _) in moved.items() if old == w.name)
        if not moved:  # nobody could take them: still listed as its vehicles
            mine = list(self.assignment.vehicles_of(w.name))
        to: dict[str, list[int]] = {}
        for v in mine:
            new = moved.get(v, (None, None))[1]
            if new is not None:
                to.setdefault(new, []).append(v)
        last = w.last_tick_s if w.last_tick_s is not None else w.since_s
        record = {"t_detected_s": round(now, 3), "worker": w.name, "reason": w.failed.value,
                  "vehicles": mine, "taken_over_by": to, "epoch": self.assignment.epoch,
                  "last_tick_s": round(last, 3), "detection_latency_s": round(now - last, 3),
                  "resumed_after_s": None, "latency_s": None}
        log.warning("worker %s %s: vehicles %s to %s (epoch %d)", w.name, w.failed.value,
                    mine, to, self.assignment.epoch)
        self.pool.failovers.append(record)
        if to:
            with self._lock:
                self._pending.append(_Pending(record, now, last,
                                              {v: n for n, vs in to.items() for v in vs}))

    def _resolve_pending(self) -> None:
        """Close the records whose moved vehicles all have trajectories from their new owners
        (under the lock)."""
        for p in list(self._pending):
            if len(p.arrived_s) == len(p.owners):
                resumed = max(p.arrived_s.values())
                p.record["resumed_after_s"] = round(resumed - p.detected_s, 3)
                p.record["latency_s"] = round(resumed - p.last_tick_s, 3)
                self._pending.remove(p)
                log.info("failover of worker %s done: trajectories from %s %.3f s after its "
                         "last report", p.record["worker"], sorted(p.record["taken_over_by"]),
                         p.record["latency_s"])

    def _restart(self, name: str) -> None:
        if len(self.restarts) >= self.max_restarts:
            log.warning("worker %s not restarted: %d restarts already", name, len(self.restarts))
            return
        record = {"worker": name, "t_s": round(self.clock.now_s(), 3), "as": None,
                  "ready_after_s": None, "error": None}
        self.restarts.append(record)
        loop = asyncio.get_running_loop()
        future = loop.run_in_executor(None, self.pool.restart, name)
        self._restarting.add(future)

        def done(f: asyncio.Future) -> None:
            self._restarting.discard(f)
            try:
                new = f.result()
            except (WorkerStartError, OSError) as exc:
                record["error"] = str(exc)
                log.warning("restart of worker %s failed: %s", name, exc)
                return
            except asyncio.CancelledError:
                return
            record["as"] = new
            record["ready_after_s"] = round(self.clock.now_s() - record["t_s"], 3)
            with self._lock:
                self._watch_of(new, self.clock.now_s()).process = self.pool.worker(new)

        future.add_done_callback(done)

    def summary(self) -> dict:
        """For the mission report: the final assignment, the rebalances and restarts, and
        the trajectories the bridge dropped from workers that did not own the vehicle."""
        return {"epoch": self.assignment.epoch, "stall_s": self.stall_s,
                "owners": {w: list(self.assignment.vehicles_of(w))
                           for w in sorted(set(self.assignment.owners.values()))},
                "failovers": len(self.pool.failovers), "rebalances": self.rebalances,
                "restarts": self.restarts,
                "dropped_not_owner": None if self.bridge is None
                else self.bridge.dropped_not_owner}
