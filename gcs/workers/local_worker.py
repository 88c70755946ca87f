"""A local-planning worker: MPC (eq.11) + APF (eq.12/13) for the vehicles assigned to it.

It keeps the newest vehicle states (all vehicles), moving-obstacle states, its vehicles'
global references (the mission plan, on the shared clock) and the other vehicles' published
local trajectories, all from the bus. Every tick (default 10 Hz of shared time) it plans each
of its vehicles whose reference is active at the tick time and publishes the predicted
trajectory (N+1 samples, dt apart) on the vehicle's ``trajectory`` key.

Time. A tick is planned at ``t`` = the newest vehicle-state time stamp it has (the shared clock
as the ground station read it), not at this machine's clock: a worker on another machine
needs no epoch. Every state and obstacle is carried to ``t`` at its own velocity (they are at
most one telemetry period old), so all vehicles of a tick are planned from one instant.

:class:`LocalWorker` is pure (no I/O, no clock); :func:`run_worker` wires it to a bus.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.mpc import LocalPlan
from gcs.local_planning.params import ApfParams, MpcParams
from gcs.local_planning.planes import NeighbourObservation, NeighbourTable, ObstacleObservation
from gcs.model.geometry import Shape
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.workers import messages as msg
from gcs.workers.bus import Bus

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 10.0
STATE_STALE_S = 1.0  # a state older than this (shared s) before the tick is not planned from
OBSTACLE_STALE_S = 2.0  # an obstacle state older than this is dropped


@dataclass
class WorkerStats:
    ticks: int = 0
    plans: int = 0
    fallbacks: int = 0
    dropped_messages: int = 0
    plan_wall_s: list[float] = field(default_factory=list)  # per tick, all vehicles


class LocalWorker:
    """Local planners for ``vehicle_ids``; feed it messages, call :meth:`tick`."""

    def __init__(self, vehicle_ids: list[int], spec: SeparationSpec,
                 static_obstacles: tuple[Shape, ...] = (), mpc: MpcParams | None = None,
                 apf: ApfParams | None = None) -> None:
        self.vehicle_ids = list(vehicle_ids)
        self.mpc_params = mpc or MpcParams()
        self.planners = {v: LocalPlanner(self.mpc_params, apf, spec, static_obstacles, v)
                         for v in self.vehicle_ids}
        self.states: dict[int, VehicleState] = {}
        self.obstacles: dict[str, msg.ObstacleState] = {}
        self.references: dict[int, Trajectory] = {}
        self.published: dict[int, Trajectory] = {}  # everyone's newest local trajectory
        self.window: msg.MissionWindow | None = None
        self.stats = WorkerStats()

    # ------------------------------------------------------------ inputs
    def on_state(self, state: VehicleState) -> None:
        old = self.states.get(state.vehicle_id)
        if old is None or state.t_s >= old.t_s:
            self.states[state.vehicle_id] = state

    def on_obstacle(self, obstacle: msg.ObstacleState) -> None:
        self.obstacles[obstacle.name] = obstacle

    def on_reference(self, vehicle_id: int, reference: Trajectory) -> None:
        if vehicle_id in self.planners:
            self.references[vehicle_id] = reference

    def on_trajectory(self, vehicle_id: int, trajectory: Trajectory) -> None:
        self.published[vehicle_id] = trajectory

    def on_window(self, window: msg.MissionWindow) -> None:
        self.window = window

    # ------------------------------------------------------------ one tick
    def tick_time(self) -> float | None:
        """The instant to plan at: the newest state time stamp (None before any state)."""
        states = list(self.states.values())
        return max(s.t_s for s in states) if states else None

    def tick(self, t_s: float | None = None) -> dict[int, LocalPlan]:
        """Plan every own vehicle with a fresh state and an active reference at ``t_s``."""
        t = self.tick_time() if t_s is None else t_s
        self.stats.ticks += 1
        if t is None or self.window is None or not self.window.active(t):
            return {}
        states, obstacles_now = dict(self.states), dict(self.obstacles)  # bus threads write
        fresh = {v: s for v, s in states.items() if t - s.t_s <= STATE_STALE_S}
        pos = {v: s.pos_ned_m + s.vel_ned_m_s * (t - s.t_s) for v, s in fresh.items()}
        p = self.mpc_params
        neighbours = [NeighbourObservation(v, pos[v], s.vel_ned_m_s, self._published(v, t))
                      for v, s in fresh.items()]
        table = NeighbourTable.build(neighbours, t, p.dt_s, p.horizon_steps)
        obstacles = [ObstacleObservation(o.pos_ned_m + o.vel_ned_m_s * (t - o.t_s),
                                         o.vel_ned_m_s, o.radius_m, o.height_m)
                     for o in obstacles_now.values() if t - o.t_s <= OBSTACLE_STALE_S]
        out: dict[int, LocalPlan] = {}
        start = time.perf_counter()
        for v in self.vehicle_ids:
            ref = self.references.get(v)
            if v not in fresh or ref is None or not ref.t_start_s <= t <= ref.t_end_s:
                continue
            plan = self.planners[v].step(t, pos[v], fresh[v].vel_ned_m_s, ref, obstacles, table)
            out[v] = plan
            self.published[v] = plan.trajectory
            self.stats.plans += 1
            self.stats.fallbacks += plan.status.is_fallback
        if out:
            self.stats.plan_wall_s.append(time.perf_counter() - start)
        return out

    def _published(self, vehicle_id: int, t_s: float) -> Trajectory | None:
        traj = self.published.get(vehicle_id)
        return None if traj is None or traj.expired(t_s) else traj


# ------------------------------------------------------------ on a bus
def attach(worker: LocalWorker, bus: Bus, fleet: str) -> None:
    """Subscribe ``worker`` to the fleet's states, obstacles, trajectories, references and
    mission window. Callbacks may run on the bus's threads: they only replace dict entries."""

    def guarded(decode, handle):
        def callback(key: str, payload: bytes) -> None:
            try:
                handle(key, decode(payload))
            except msg.WireError as exc:
                worker.stats.dropped_messages += 1
                log.debug("dropped %s: %s", key, exc)
        return callback

    bus.subscribe(msg.state_key(fleet, "*"), guarded(msg.decode_state,
                                                     lambda k, s: worker.on_state(s)))
    bus.subscribe(msg.obstacle_key(fleet, "*"), guarded(msg.decode_obstacle,
                                                        lambda k, o: worker.on_obstacle(o)))
    bus.subscribe(msg.trajectory_key(fleet, "*"),
                  guarded(msg.decode_trajectory, lambda k, vt: worker.on_trajectory(*vt)))
    bus.subscribe(msg.reference_key(fleet, "*"),
                  guarded(msg.decode_trajectory, lambda k, vt: worker.on_reference(*vt)))
    bus.subscribe(msg.mission_key(fleet), guarded(msg.decode_window,
                                                  lambda k, w: worker.on_window(w)))


def run_worker(worker: LocalWorker, bus: Bus, fleet: str, stop: threading.Event,
               rate_hz: float = DEFAULT_RATE_HZ, max_wall_s: float = 24 * 3600.0,
               on_ready: Callable[[], None] | None = None) -> WorkerStats:
    """Tick at ``rate_hz`` of shared time (wall period = 1 / (rate · speedup), the speedup
    from the mission window) until ``stop`` is set or ``max_wall_s`` passed; publish plans.
    ``on_ready`` is called once the subscriptions are declared."""
    attach(worker, bus, fleet)
    if on_ready is not None:
        on_ready()
    deadline = time.monotonic() + max_wall_s
    next_tick = time.monotonic()
    while not stop.is_set() and time.monotonic() < deadline:
        speedup = worker.window.speedup if worker.window is not None else 1.0
        next_tick += 1.0 / (rate_hz * speedup)
        for v, plan in worker.tick().items():
            bus.publish(msg.trajectory_key(fleet, v), msg.encode_trajectory(v, plan.trajectory))
        delay = next_tick - time.monotonic()
        if delay < 0:  # late: skip the missed ticks, do not bunch
            next_tick = time.monotonic()
        stop.wait(max(delay, 0.0))
    return worker.stats
