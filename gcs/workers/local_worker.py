"""A local-planning worker: MPC (eq.11) + APF (eq.12/13) for the vehicles assigned to it.

Inputs, all from the swarm bus (:mod:`gcs.bus`) except the references: the newest vehicle
states (all vehicles), moving-obstacle states, the other vehicles' published local
trajectories, and — from the plan file — its own vehicles' global references on the shared
clock. Every tick (default 10 Hz of shared time) it plans each of its vehicles whose reference
is active at the tick time and publishes the predicted trajectory (N+1 samples, dt apart) with
``publish_trajectory``. A vehicle's reference covers exactly the part of the mission the
workers fly, so outside it the worker is idle.

Time. A tick is planned at ``t`` = the newest vehicle-state time stamp (the shared clock as
the ground station read it), not at this machine's clock: a worker on another machine needs no
epoch. Every state and obstacle is carried to ``t`` at its own velocity (they are at most one
telemetry period old), so all vehicles of a tick are planned from one instant.

Batching. All vehicles of a tick are planned by one :func:`gcs.local_planning.fleet.plan_many`
call (the planes of every vehicle built in one vectorised pass; the same plans as
``LocalPlanner.step`` per vehicle, which ``batched=False`` keeps as the oracle and peer).

Plan continuity. Each vehicle's MPC starts from its own previous plan sampled at the tick time
when the measured state is close to it (within :data:`CONTINUE_POS_M` and
:data:`CONTINUE_VEL_M_S`), and from the measured state otherwise — the usual receding-horizon
practice when a tracking controller (here the autopilot's position loop) closes the loop on
the measured state below the planner. Planning from measurements alone closes a second loop
through the telemetry delay (a state is up to a telemetry period old, plus the bus, plus the
tick, plus the stream): on a loaded machine, where the simulated vehicles' processes and the
workers fall behind by tenths of a second, that loop oscillated (setpoints jumping metres
back and forth between consecutive plans, vehicles at ±3 m/s) and broke the separation. The
planes are still built from the measured positions of every vehicle, so collision avoidance
sees where the vehicles are. ``stats.continued`` / ``stats.reinitialised`` count the two cases.

Static obstacles. Vertical cylinders and spheres become still obstacle observations: they get
MPC planes and their APF repulsion from those observations. Only the other shapes (boxes) are
given to each planner's potential field, so no static shape repels twice.

:class:`LocalWorker` is pure (no I/O, no clock); :func:`run_worker` wires it to a bus.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs.bus import SwarmBus, WorkerTick
from gcs.local_planning.blend import LocalPlanner
from gcs.local_planning.fleet import plan_many
from gcs.local_planning.mpc import LocalPlan
from gcs.local_planning.params import ApfParams, MpcParams
from gcs.local_planning.planes import NeighbourObservation, NeighbourTable, ObstacleObservation
from gcs.model.geometry import Cylinder, Shape, Sphere
from gcs.model.obstacle import ObstacleState
from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.vehicle import VehicleState
from gcs.workers.assignment import AssignmentFollower

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 10.0
STATE_STALE_S = 1.0  # a state older than this (shared s) before the tick is not planned from
# Plan continuity: a vehicle whose measured state (carried to the tick time) is within these
# of its own previous plan at that time is planned from the previous plan's state; beyond
# them, from the measurement (re-initialised). See the module docstring.
CONTINUE_POS_M = 0.5
CONTINUE_VEL_M_S = 1.0
OBSTACLE_STALE_S = 2.0  # an obstacle state older than this is dropped


@dataclass
class WorkerStats:
    ticks: int = 0
    plans: int = 0
    fallbacks: int = 0
    continued: int = 0  # plans started from the vehicle's previous plan
    reinitialised: int = 0  # plans started from the measured state
    plan_wall_s: list[float] = field(default_factory=list)  # per tick, all vehicles


class LocalWorker:
    """Local planners for ``vehicle_ids``; feed it messages, call :meth:`tick`. It plans the
    vehicles it :attr:`owned` (all of them unless :meth:`assign` says otherwise)."""

    def __init__(self, references: dict[int, Trajectory], spec: SeparationSpec,
                 static_obstacles: tuple[Shape, ...] = (), mpc: MpcParams | None = None,
                 apf: ApfParams | None = None, batched: bool = True) -> None:
        """``batched=False`` plans each vehicle with its own ``LocalPlanner.step`` (the same
        plans; kept as the batched path's oracle and benchmark peer)."""
        self.vehicle_ids = sorted(references)
        self.references = dict(references)
        self.mpc_params = mpc or MpcParams()
        self.batched = batched
        # Cylinders and spheres repel through their observations (below); the field keeps
        # only the shapes that have none, so each static shape is counted once.
        field_only = tuple(s for s in static_obstacles if not isinstance(s, Cylinder | Sphere))
        self.planners = {v: LocalPlanner(spec, self.mpc_params, apf, field_only, v)
                         for v in self.vehicle_ids}
        # Wide enough for the planes and for the field (range from the surface ≥ this gap).
        self._near_m = max(self.mpc_params.plane_range_m, (apf or ApfParams()).obstacle_range_m)
        self._static = static_observations(static_obstacles)
        self._static_xy = np.array([o.pos_ned_m[:2] for o in self._static]).reshape(-1, 2)
        self._static_r = np.array([o.radius_m for o in self._static])
        self.states: dict[int, VehicleState] = {}
        self.obstacles: dict[str, ObstacleState] = {}
        self.published: dict[int, Trajectory] = {}  # everyone's newest local trajectory
        self._own_plans: dict[int, Trajectory] = {}  # our vehicles' newest plans (continuity)
        self.owned: set[int] = set(self.vehicle_ids)  # the vehicles it plans
        self.stats = WorkerStats()

    def assign(self, vehicles: set[int] | tuple[int, ...]) -> None:
        """Plan only ``vehicles`` (those of them it has references for) from the next tick
        on. A vehicle taken over continues from the trajectory its previous worker published
        (plan continuity across the handover, when the measured state is close to it); one
        given up forgets its own plans, and its trajectories come from the bus again."""
        new = set(vehicles) & set(self.planners)
        for v in new - self.owned:
            previous = self.published.get(v)
            if previous is not None:
                self._own_plans[v] = previous
        for v in self.owned - new:
            self._own_plans.pop(v, None)
        self.owned = new

    # ------------------------------------------------------------ inputs
    def on_state(self, state: VehicleState) -> None:
        old = self.states.get(state.vehicle_id)
        if old is None or state.t_s >= old.t_s:
            self.states[state.vehicle_id] = state

    def on_obstacle(self, obstacle: ObstacleState) -> None:
        self.obstacles[obstacle.name] = obstacle

    def on_trajectory(self, vehicle_id: int, trajectory: Trajectory) -> None:
        self.published[vehicle_id] = trajectory

    def update(self, states: dict[int, VehicleState], obstacles: dict[str, ObstacleState],
               trajectories: dict[int, Trajectory]) -> None:
        """Take the bus's latest values (other vehicles' trajectories only: ours are newer)."""
        for state in states.values():
            self.on_state(state)
        self.obstacles.update(obstacles)
        for v, traj in trajectories.items():
            if v not in self.owned:
                self.published[v] = traj

    # ------------------------------------------------------------ one tick
    def tick_time(self) -> float | None:
        """The instant to plan at: the newest state time stamp (None before any state)."""
        states = list(self.states.values())
        return max(s.t_s for s in states) if states else None

    def tick(self, t_s: float | None = None) -> dict[int, LocalPlan]:
        """Plan every own vehicle with a fresh state and an active reference at ``t_s``."""
        t = self.tick_time() if t_s is None else t_s
        self.stats.ticks += 1
        if t is None:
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
        planned = [v for v in self.vehicle_ids if v in fresh and v in self.owned
                   and v in self.references
                   and self.references[v].t_start_s <= t <= self.references[v].t_end_s]
        out: dict[int, LocalPlan] = {}
        if not planned:
            return out
        start = time.perf_counter()
        init = {v: self._initial_state(v, t, pos[v], fresh[v].vel_ned_m_s) for v in planned}
        if self.batched:
            plans = plan_many([self.planners[v] for v in planned], t,
                              np.array([init[v][0] for v in planned]),
                              np.array([init[v][1] for v in planned]),
                              [self.references[v] for v in planned], obstacles, table,
                              [self._static_near(pos[v]) for v in planned])
        else:
            plans = [self.planners[v].step(t, init[v][0], init[v][1], self.references[v],
                                           obstacles + self._static_near(pos[v]), table)
                     for v in planned]
        for v, plan in zip(planned, plans, strict=True):
            self.stats.plans += 1
            if plan.status.is_fallback:
                # Braking off the plan would break the global plan's separation from the
                # vehicles that keep flying it: publish nothing, the bridge falls back to the
                # verified global reference within STALE_S.
                self.stats.fallbacks += 1
                continue
            out[v] = plan
            self.published[v] = plan.trajectory
            self._own_plans[v] = plan.trajectory
        self.stats.plan_wall_s.append(time.perf_counter() - start)
        return out

    def _initial_state(self, vehicle_id: int, t_s: float, pos_ned_m: np.ndarray,
                       vel_ned_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The MPC's initial (position [m], velocity [m/s]) NED at ``t_s``: the vehicle's own
        previous plan there when the measurement is close to it, else the measurement."""
        prev = self._own_plans.get(vehicle_id)
        if prev is not None and prev.t_start_s <= t_s <= prev.t_end_s:
            sp = prev.sample(t_s)
            if (np.linalg.norm(sp.pos_ned_m - pos_ned_m) <= CONTINUE_POS_M
                    and np.linalg.norm(sp.vel_ned_m_s - vel_ned_m_s) <= CONTINUE_VEL_M_S):
                self.stats.continued += 1
                return sp.pos_ned_m, sp.vel_ned_m_s
        self.stats.reinitialised += 1
        return pos_ned_m, vel_ned_m_s

    def _static_near(self, pos_ned_m: np.ndarray) -> list[ObstacleObservation]:
        """Static cylinders / spheres within the plane / field range (horizontally) of a
        vehicle: their planes (zero velocity) and their only APF repulsion."""
        if not self._static:
            return []
        gap = np.hypot(*(self._static_xy - pos_ned_m[:2]).T) - self._static_r
        return [self._static[i] for i in np.nonzero(gap < self._near_m)[0]]

    def _published(self, vehicle_id: int, t_s: float) -> Trajectory | None:
        traj = self.published.get(vehicle_id)
        return None if traj is None or traj.expired(t_s) else traj


def static_observations(shapes: tuple[Shape, ...]) -> list[ObstacleObservation]:
    """Vertical cylinders and spheres as still obstacle observations (boxes: field only)."""
    out = []
    for shape in shapes:
        if isinstance(shape, Cylinder):
            base = np.array([*shape.centre_ne_m, shape.z_bottom_ned_m])
            out.append(ObstacleObservation(base, np.zeros(3), shape.radius_m,
                                           shape.z_bottom_ned_m - shape.z_top_ned_m))
        elif isinstance(shape, Sphere):
            out.append(ObstacleObservation(shape.centre_ned_m, np.zeros(3), shape.radius_m))
    return out


# ------------------------------------------------------------ on a bus
def run_worker(worker: LocalWorker, bus: SwarmBus, name: str, stop: threading.Event,
               rate_hz: float = DEFAULT_RATE_HZ, speedup: float = 1.0,
               max_wall_s: float = 24 * 3600.0,
               on_ready: Callable[[], None] | None = None,
               follower: AssignmentFollower | None = None) -> WorkerStats:
    """Tick at ``rate_hz`` of shared time (wall period 1 / (rate · speedup)) until ``stop`` is
    set or ``max_wall_s`` passed, publishing plans (signed ``name``) and a tick report after
    every tick; liveliness token ``name`` while running. With ``follower`` it plans only the
    vehicles the newest assignment on the bus gives it (none before one arrives). ``on_ready``
    is called once the subscriptions and the token are declared."""
    bus.subscribe_states()
    bus.subscribe_obstacles()
    bus.subscribe_trajectories()
    if follower is not None:
        bus.subscribe_assignment(follower.on_assignment)
    bus.declare_worker(name)
    if on_ready is not None:
        on_ready()
    deadline = time.monotonic() + max_wall_s
    period = 1.0 / (rate_hz * speedup)
    next_tick = previous = time.monotonic()
    epoch = 0
    while not stop.is_set() and time.monotonic() < deadline:
        next_tick += period
        if follower is not None:
            now = time.monotonic()
            follower.ticked((now - previous) * speedup)
            previous = now
            epoch, mine = follower.owned()
            if set(mine) != worker.owned:
                worker.assign(mine)
        worker.update(bus.latest_states(), bus.latest_obstacles(), bus.latest_trajectories())
        for v, plan in worker.tick().items():
            bus.publish_trajectory(v, plan.trajectory, name)
        bus.publish_worker_tick(WorkerTick(name, worker.stats.ticks, worker.tick_time(), epoch,
                                           tuple(sorted(worker.owned))))
        delay = next_tick - time.monotonic()
        if delay < 0:  # late: skip the missed ticks, do not bunch
            next_tick = time.monotonic()
        stop.wait(max(delay, 0.0))
    return worker.stats
