"""The loop of one vehicle process: K vehicles, one batched VehicleBank, one socket each.

Each wake-up: read every socket that has data (selectors, non-blocking), then, when a tick is
due, advance the bank to the fleet clock's simulated time (physics and control substeps happen
inside the bank, on simulated time), run every autopilot on its new snapshot, and send what
they queued. Ticks are ``tick_hz`` apart in simulated time, but never closer than
1/``max_wall_hz`` in wall time (at a high speedup each tick covers more simulated time).

A tick that starts more than half a wall period after its deadline counts as late. If the
process falls more than ``MAX_CATCH_UP_S`` of simulated time behind (stopped, overloaded), the
bank jumps: that span is not simulated and is reported as ``skipped_sim_s``.
"""

from __future__ import annotations

import selectors
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim_vehicle.autopilot.autopilot import Autopilot, VehicleConfig
from sim_vehicle.autopilot.endpoint import Endpoint
from sim_vehicle.autopilot.parameters import control_limits
from sim_vehicle.autopilot.ports import Peer
from sim_vehicle.clock import SimClock
from sim_vehicle.core import CONTROL_HZ_DEFAULT, PHYSICS_HZ_DEFAULT, Target, VehicleBank
from sim_vehicle.faults import FaultInput
from sim_vehicle.params import AirframeParams

# A process that falls behind catches up (the vehicles keep flying their last targets through
# the gap, as separate hardware would) up to this much simulated time; beyond it the bank jumps.
# 0.5 s skipped 1.77 s in one tud27 run beside two busy loops (stalls of up to 1.3 s), freezing
# vehicles in time while their neighbours in another process flew on; at 2 s nothing was skipped
# in the same setting (docs/demo.md).
MAX_CATCH_UP_S = 2.0
LATENESS_SAMPLES = 200_000


@dataclass(frozen=True)
class Rates:
    """Simulated-time rates [Hz] and the wall-time cap on ticks."""

    physics_hz: float = PHYSICS_HZ_DEFAULT  # see sim_vehicle/core.py for why 250 Hz
    control_hz: float = CONTROL_HZ_DEFAULT
    tick_hz: float = 100.0
    max_wall_hz: float = 250.0


@dataclass
class LoopStats:
    """Timing of the loop, for ``--stats-json`` and the fleet benchmark."""

    ticks: int = 0
    late_ticks: int = 0
    skipped_sim_s: float = 0.0
    lateness_s: list[float] = field(default_factory=list)
    behind_s: list[float] = field(default_factory=list)  # simulated time to catch up per tick
    wall_start_s: float = 0.0
    cpu_start_s: float = 0.0

    def record(self, lateness_s: float, late: bool) -> None:
        self.ticks += 1
        self.late_ticks += int(late)
        if len(self.lateness_s) < LATENESS_SAMPLES:
            self.lateness_s.append(lateness_s)

    def summary(self, count: int) -> dict[str, float]:
        wall = time.monotonic() - self.wall_start_s
        cpu = time.process_time() - self.cpu_start_s
        lat = np.array(self.lateness_s) if self.lateness_s else np.zeros(1)
        behind = np.array(self.behind_s) if self.behind_s else np.zeros(1)
        return {
            "vehicles": count,
            "ticks": self.ticks,
            "late_ticks": self.late_ticks,
            "late_fraction": self.late_ticks / max(1, self.ticks),
            "lateness_p50_s": float(np.percentile(lat, 50)),
            "lateness_p99_s": float(np.percentile(lat, 99)),
            "behind_p50_s": float(np.percentile(behind, 50)),
            "behind_p99_s": float(np.percentile(behind, 99)),
            "skipped_sim_s": self.skipped_sim_s,
            "wall_s": wall,
            "cpu_s": cpu,
            "cpu_fraction_per_vehicle": cpu / max(wall, 1e-9) / count,
        }


class VehicleHost:
    """K vehicles in one process, all on one fleet clock."""

    def __init__(self, clock: SimClock, airframe: AirframeParams,
                 vehicles: list[tuple[VehicleConfig, Peer, list[Peer]]],
                 rates: Rates = Rates(), faults: FaultInput | None = None) -> None:
        self.clock = clock
        self.faults = faults
        self.killed: set[int] = set()  # vehicle indices a kill fault took out
        self._sel: selectors.BaseSelector | None = None
        self.rates = rates
        clock.sleep_until(0.0)  # an epoch in the future: start together at t = 0
        self.t0_s = clock.now_s()
        homes = np.array([cfg.home_ned_m for cfg, _, _ in vehicles], float)
        self.bank = VehicleBank(airframe, homes, rates.physics_hz, rates.control_hz)
        self.autopilots: list[Autopilot] = []
        self.endpoints: list[Endpoint] = []
        try:
            boot = self.bank.snapshots()
            for i, (cfg, bind, peers) in enumerate(vehicles):
                ap = Autopilot(cfg, airframe, boot.vehicle(i), self.t0_s)
                self.autopilots.append(ap)
                self.endpoints.append(Endpoint(ap, bind, peers))
        except BaseException:
            self.close()
            raise
        if faults is not None:
            for ep in self.endpoints:
                ep.attach_faults(faults.vehicles[ep.autopilot.config.instance], clock.now_s)
            faults.on_kill = self._kill
        self._applied_target: list[Target | None] = [None] * len(vehicles)
        self._applied_armed = [False] * len(vehicles)
        self._limits_rev = [-1] * len(vehicles)
        self._advanced_s = 0.0  # simulated time handed to bank.step (it keeps the remainder)
        self.stats = LoopStats()

    @property
    def count(self) -> int:
        return len(self.autopilots)

    def sim_time_s(self) -> float:
        """Simulated time the bank has reached, on the fleet clock."""
        return self.t0_s + self.bank.t_s

    def describe(self) -> list[dict[str, object]]:
        return [{"instance": ap.config.instance, "sysid": ap.config.sysid,
                 "bind": f"{ep.bound[0]}:{ep.bound[1]}",
                 "peers": [f"{h}:{p}" for h, p in ep.peers]}
                for ap, ep in zip(self.autopilots, self.endpoints, strict=True)]

    def _tick(self) -> None:
        behind = self.clock.now_s() - (self.t0_s + self._advanced_s)
        if len(self.stats.behind_s) < LATENESS_SAMPLES:
            self.stats.behind_s.append(behind)
        if behind > MAX_CATCH_UP_S:
            skip = behind - MAX_CATCH_UP_S
            self.t0_s += skip
            self.stats.skipped_sim_s += skip
            behind = MAX_CATCH_UP_S
        if behind > 0.0:
            self.bank.step(behind)
            self._advanced_s += behind
        t = self.sim_time_s()
        bank = self.bank
        snaps = bank.snapshots()
        for i, ap in enumerate(self.autopilots):
            if i in self.killed:
                continue
            self.endpoints[i].pump(t)
            control = ap.tick(t, snaps.vehicle(i))
            if ap.params.revision != self._limits_rev[i]:
                bank.set_limits(i, control_limits(ap.params))
                self._limits_rev[i] = ap.params.revision
            if control.armed != self._applied_armed[i]:
                bank.set_armed(i, control.armed)
                self._applied_armed[i] = control.armed
            if control.target is not self._applied_target[i]:
                bank.set_target(i, control.target)
                self._applied_target[i] = control.target
            self.endpoints[i].flush()

    def run(self, should_stop: Callable[[], bool], max_wall_s: float | None = None) -> None:
        """Serve until ``should_stop()`` is true (checked every wake-up) or max_wall_s passes."""
        self._sel = sel = selectors.DefaultSelector()
        for k, ep in enumerate(self.endpoints):
            if k not in self.killed:
                sel.register(ep.sock, selectors.EVENT_READ, k)
        if self.faults is not None:
            sel.register(self.faults.sock, selectors.EVENT_READ, None)
        period = max(self.clock.wall_period_s(1.0 / self.rates.tick_hz),
                     1.0 / self.rates.max_wall_hz)
        self.stats.wall_start_s = start = time.monotonic()
        self.stats.cpu_start_s = time.process_time()
        deadline = start
        try:
            while not should_stop():
                wall = time.monotonic()
                if max_wall_s is not None and wall - start >= max_wall_s:
                    break
                for key, _ in sel.select(max(0.0, deadline - wall)):
                    k = key.data
                    if k is None:
                        self.faults.serve()  # type: ignore[union-attr]
                        continue
                    if k in self.killed:  # killed by a request served in this same pass
                        continue
                    self.endpoints[k].receive(self.clock.now_s())
                    self.endpoints[k].flush()
                wall = time.monotonic()
                if wall >= deadline:
                    lateness = wall - deadline
                    self.stats.record(lateness, lateness > 0.5 * period)
                    self._tick()
                    deadline += period
                    if deadline < wall:  # do not try to make up for lost ticks
                        deadline = wall + period
        finally:
            sel.close()
            self._sel = None

    def _kill(self, instance: int) -> None:
        """A kill fault: the vehicle's motors stop and its socket closes; it never comes back."""
        k = next(i for i, ap in enumerate(self.autopilots) if ap.config.instance == instance)
        self.killed.add(k)
        self.bank.set_armed(k, False)
        self.bank.set_target(k, None)
        self._applied_armed[k] = False
        self._applied_target[k] = None
        if self._sel is not None:
            self._sel.unregister(self.endpoints[k].sock)
        self.endpoints[k].close()

    def vehicles_done(self) -> bool:
        """Every vehicle disarmed or killed (nothing of this process is flying)."""
        return all(k in self.killed or not ap.commander.armed
                   for k, ap in enumerate(self.autopilots))

    def last_gcs_heartbeat_s(self) -> float:
        """Simulated time of the newest GCS HEARTBEAT any vehicle heard (or the start)."""
        return max([self.t0_s, *(ap.commander.gcs_heartbeat_t_s for ap in self.autopilots)])

    def counters(self) -> list[dict[str, object]]:
        out = []
        for ap, ep in zip(self.autopilots, self.endpoints, strict=True):
            pc = ap.codec.counters
            out.append({"instance": ap.config.instance, "datagrams_in": ep.datagrams_in,
                        "messages": pc.messages, "bad_frames": pc.bad_frames,
                        "unknown_ids": pc.unknown_ids,
                        "dropped_partial_bytes": pc.dropped_partial_bytes,
                        "ignored_other_system": ap.counters.ignored_other_system,
                        "handler_errors": ap.counters.handler_errors,
                        "setpoints": dict(ap.counters.setpoints), "send_errors": ep.send_errors})
        return out

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
