"""Which planning worker plans which vehicle: the balancing rule and a worker's side of it.

Pure (no I/O, no clock reads). The ground station's supervisor
(:class:`gcs.workers.failover.WorkerSupervisor`) decides with :func:`rebalance` and publishes
the result as an :class:`~gcs.bus.messages.Assignment` of a higher epoch; every worker follows
the newest epoch it heard (:class:`AssignmentFollower`).

The rule (:func:`rebalance`): every vehicle gets exactly one owner among the live workers
(none when no worker is live: then nobody may plan it and the bridge flies it on the plan);
a vehicle whose owner is live keeps it; the others go one by one to the least loaded live
worker; then, while two live workers' loads differ by more than one, the most loaded hands
its highest vehicle id to the least loaded. Ties go to the worker whose name sorts first.
So the loads end within one of each other, with few vehicles moved.
"""

from __future__ import annotations

import threading
from collections.abc import Collection, Iterable, Mapping

from gcs.bus.messages import Assignment


def initial_owners(groups: Iterable[Iterable[int]], names: Iterable[str]) -> dict[int, str]:
    """Vehicle → worker for workers ``names`` planning ``groups`` (one group each)."""
    return {v: name for group, name in zip(groups, names, strict=True) for v in group}


def rebalance(owners: Mapping[int, str], vehicles: Iterable[int],
              live: Collection[str]) -> dict[int, str]:
    """The new vehicle → worker map of ``vehicles`` over the ``live`` workers (the rule of the
    module docstring); ``owners`` is the current map (vehicles absent from it have none)."""
    workers = sorted(set(live))
    if not workers:
        return {}
    out = {v: owners[v] for v in vehicles if owners.get(v) in live}
    mine: dict[str, list[int]] = {w: [] for w in workers}
    for v, w in out.items():
        mine[w].append(v)

    def least() -> str:
        return min(workers, key=lambda w: (len(mine[w]), w))

    for v in sorted(set(vehicles) - set(out)):
        w = least()
        out[v] = w
        mine[w].append(v)
    while True:
        low = least()
        high = max(workers, key=lambda w: (len(mine[w]), [-ord(c) for c in w]))
        if len(mine[high]) - len(mine[low]) <= 1:
            return dict(sorted(out.items()))
        v = max(mine[high])
        mine[high].remove(v)
        mine[low].append(v)
        out[v] = low


class AssignmentFollower:
    """A worker's view of the assignment: the newest epoch heard on the bus, and whether it
    may plan its vehicles now.

    ``on_assignment`` runs on the bus's thread; the worker's loop calls :meth:`ticked` with
    the shared time since its previous tick and :meth:`owned` for the vehicles to plan. A
    worker that finds it was stalled — a gap longer than ``stall_s`` between two ticks (it
    was stopped, or starved of CPU) — plans nothing until it hears an assignment sample after
    the gap: by then the ground station may have given its vehicles to another worker, and
    the assignment it holds is stale. (The ground re-publishes the assignment a few times a
    second, so the pause is short.)"""

    def __init__(self, name: str, stall_s: float) -> None:
        if not stall_s > 0:
            raise ValueError(f"stall_s {stall_s!r} must be > 0 (shared seconds)")
        self.name, self.stall_s = name, stall_s
        self.assignment: Assignment | None = None
        self.heard = 0  # assignment samples received
        self.stalls = 0  # gaps longer than stall_s seen by ticked()
        self._suspended_at: int | None = None  # ``heard`` when the last stall was seen
        self._lock = threading.Lock()

    def on_assignment(self, assignment: Assignment) -> None:
        """Take a received assignment sample (any thread)."""
        with self._lock:
            self.heard += 1
            if assignment.replaces(self.assignment):
                self.assignment = assignment

    def ticked(self, since_previous_s: float) -> None:
        """The worker's loop ticks, ``since_previous_s`` shared seconds after its last tick."""
        if since_previous_s > self.stall_s:
            with self._lock:
                self.stalls += 1
                self._suspended_at = self.heard

    def owned(self) -> tuple[int, tuple[int, ...]]:
        """(epoch, vehicles) this worker plans now: its vehicles in the newest assignment
        heard — none before one arrived, or while suspended after a stall."""
        with self._lock:
            a = self.assignment
            if a is None:
                return 0, ()
            if self._suspended_at is not None:
                if self.heard <= self._suspended_at:
                    return a.epoch, ()
                self._suspended_at = None
            return a.epoch, a.vehicles_of(self.name)
