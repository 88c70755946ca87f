"""The mission layer: one flight from start to summary, for both runners.

:class:`Flight` owns everything around the runner (:class:`~gcs.runtime.waypoints.
WaypointMission` or :class:`~gcs.workers.planned_mission.PlannedMission`, which fly the
phases): the run directory, the simulated fleet, the link, discovery, preflight, the
operator's signals, the lost-vehicle policy, the flown record and the outcome.

Signals are handled from the first step. Before the mission starts, Ctrl-C (or SIGTERM) stops
what is running (nothing is airborne): status ``interrupted``. During the mission the first
Ctrl-C holds the fleet, the second lands it on planned spots, later ones are ignored; SIGTERM
does both at once. Whatever happens, the summary is complete: it is written to the run
directory as each phase ends and once more at the end, and returned for stdout.

A mission vehicle lost (silent past the liveness timeout): no more setpoints for it (its own
failsafe takes over). With ``[mission] on_vehicle_lost = "continue"`` it leaves the mission
(:class:`~gcs.runtime.members.FleetMembers`) as an obstacle at its last position, and the
rest fly on; should it be heard again it is commanded to hold, then to land. With
``"land_all"``, or when it is lost before the mission started, the mission stops and every
vehicle still heard lands. Either way the run ends ``vehicle_lost`` (:mod:`gcs.mission.outcome`).
"""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
import time

from gcs.clock import SharedClock
from gcs.config import Scenario
from gcs.config.types import OnVehicleLost
from gcs.errors import UserError
from gcs.link import CommandError, GroundLink, VehicleLost, WaitTimeout
from gcs.link.network import VehicleBack
from gcs.link.preflight import run_preflight
from gcs.mission.faults import FaultRunner, FaultTargets
from gcs.mission.flown import FlownRecord
from gcs.mission.launch import (
    DISCOVERY_TIMEOUT_S,
    FlightOptions,
    check_options,
    connections,
    failsafe_policy,
    link_config,
    rate_budgets,
    sim_launch,
)
from gcs.mission.outcome import Outcome
from gcs.mission.recovery import recover
from gcs.mission.rundir import RunDirectory, default_run_dir
from gcs.model.vehicle import LandedState
from gcs.runtime.members import FleetMembers
from gcs.runtime.operator import InterruptLatch, Operator, Press
from gcs.runtime.supervisor import SimSupervisor
from gcs.safety.supervisor import SafetySupervisor, SupervisorParams
from gcs.workers.planned_mission import PlannedMission, make_mission

log = logging.getLogger("gcs.fly")



class _Stopped(Exception):  # noqa: N818 (a control-flow outcome, caught below)
    """The operator stopped the run before the mission started."""


class _Aborted(Exception):  # noqa: N818
    """The mission must stop (a vehicle lost under land_all, or before the mission)."""


class Flight:
    """Fly ``scenario`` once with ``options``; :meth:`run` returns the summary."""

    def __init__(self, scenario: Scenario, options: FlightOptions) -> None:
        self.scenario, self.options = scenario, options
        self.clock = SharedClock(speedup=options.speedup)
        self.sysids = list(scenario.fleet.sysids)
        self.outcome = Outcome()
        self.flown = FlownRecord(self.sysids)
        self.run_dir = RunDirectory(options.run_dir or default_run_dir(scenario.name))
        self.summary: dict = {"scenario": scenario.name, "vehicles": scenario.fleet.count,
                              "speedup": self.clock.speedup, "status": "starting",
                              "phase": "setup", "run_dir": str(self.run_dir.path),
                              "links": list(connections(scenario, options.connect))}
        self.latch = InterruptLatch()
        self.mission = None
        self.members: FleetMembers | None = None
        self.operator: Operator | None = None
        self._step: asyncio.Task | None = None  # the interruptible step running now
        self._flying = False
        self._stop_reason: str | None = None
        self._land_now = asyncio.Event()
        self._recoveries: dict[int, str] = {}
        self._tasks: set[asyncio.Task] = set()
        self._t0 = time.monotonic()
        self._faults: FaultRunner | None = None
        self.safety: SafetySupervisor | None = None

    # ------------------------------------------------------------ the whole run
    async def run(self) -> dict:
        check_options(self.scenario, self.options)
        self.run_dir.start_log()
        loop = asyncio.get_running_loop()
        loop.add_signal_handler(signal.SIGINT, self._on_sigint)
        loop.add_signal_handler(signal.SIGTERM, self._on_sigterm)
        link = supervisor = None
        try:
            budgets = rate_budgets(self.scenario, self.options)
            tlog = self.options.tlog or self.run_dir.tlog_path
            self.summary["tlog"] = str(tlog)
            link = GroundLink(link_config(self.scenario, self.options, budgets, tlog), self.clock)
            link.telemetry.on_update(self.flown.on_snapshot)
            link.on_event(lambda event: self._on_event(link, event))
            self._write("setup")
            await link.start()
            if not self.options.no_sim:
                supervisor = SimSupervisor(sim_launch(self.scenario, self.options), self.clock)
                await self._interruptible(supervisor.start_async())
                self.summary["sim_pid"] = supervisor.pid
                log.info("simulated fleet up: sim-fleet pid %d, %d vehicles", supervisor.pid,
                         len(supervisor.vehicles))
            self._write("discovery")
            sysids = await self._interruptible(link.wait_for_vehicles(
                sysids=self.sysids, timeout_s=DISCOVERY_TIMEOUT_S))
            self._write("preflight")
            report = await self._interruptible(run_preflight(
                link, sysids, failsafe_policy(self.options), budgets=budgets))
            self.summary["preflight"] = report.lines()
            self._write("mission")
            self._start_faults(supervisor)
            await self._fly(link, sysids)
        except _Stopped:
            self.outcome.interrupted = True
        except UserError as exc:
            self.outcome.aborted_because = str(exc)
            self.summary["error"] = str(exc)
            if not self._flying:  # refused before anything flew (preflight, discovery):
                raise  # one line and exit 2 from the CLI; summary.json still written
        except (CommandError, WaitTimeout, _Aborted) as exc:
            self.outcome.aborted_because = str(exc)
            self.summary["error"] = str(exc)
        finally:
            loop.remove_signal_handler(signal.SIGINT)
            loop.remove_signal_handler(signal.SIGTERM)
            if self._faults is not None:
                await self._faults.stop()
                self.summary["faults"] = self._faults.applied
            if self.safety is not None:
                self.safety.close()
            for task in list(self._tasks):
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            if link is not None:
                self.summary["setpoints_sent"] = link.stream.stats.sent
                self.summary["setpoints_refused"] = link.stream.stats.refused
                await link.close()
            if supervisor is not None:
                supervisor.stop()
            self._finish()
            self.run_dir.stop_log()
        return self.summary

    async def _interruptible(self, coro):
        """Run a step that Ctrl-C stops (before the mission: nothing is airborne yet)."""
        self._step = asyncio.ensure_future(coro)
        try:
            return await self._step
        except asyncio.CancelledError:
            if self._stop_reason is None:
                raise
            if self._stop_reason == "signal":
                raise _Stopped(self._stop_reason) from None
            raise _Aborted(self._stop_reason) from None  # a vehicle lost before the mission
        finally:
            self._step = None

    def _start_faults(self, supervisor: SimSupervisor | None) -> None:
        """The fault schedule (``--faults``), timed from the start of the mission."""
        if not self.options.faults:
            return
        sims = {v["sysid"]: v for v in (supervisor.vehicles if supervisor else [])}
        ports = supervisor.fault_ports() if supervisor else {}  # instance -> fault input port

        def worker_pids() -> list[int]:
            report = getattr(self.mission, "report", {})
            return list(report.get("worker_pids", []))

        def fault_port(sysid: int) -> tuple[int, int] | None:
            instance = sims.get(sysid, {}).get("instance")
            return None if instance not in ports else (ports[instance], instance)

        targets = FaultTargets(worker_pids, lambda s: sims.get(s, {}).get("pid"), fault_port)
        self._faults = FaultRunner(self.options.faults, self.clock, targets)
        self._faults.start(self.clock.now_s())

    def _start_safety(self, link: GroundLink, sysids: list[int]) -> None:
        """The safety supervisor (gcs.safety, docs/safety.md) on every streamed setpoint, from
        the takeoff to the end; a lost vehicle leaves it (it is the planners' keep-out)."""
        # With a governor (the planned mission) hold-all stops plan time for the whole fleet;
        # the straight-leg runner has none, so there the supervisor brakes.
        governed = isinstance(self.mission, PlannedMission)
        self.safety = SafetySupervisor(link, sysids, self.scenario.separation,
                                       SupervisorParams(brake_on_hold_all=not governed),
                                       obstacles=self.scenario.world.obstacles)
        self.safety.on_hold_all(lambda event: log.warning(
            "safety: hold-all at t=%.1f s (%s): %s", event.t_s, event.reason,
            list(event.sysids)))
        self.members.on_lost(self._safety_forget)
        self.safety.start()

    def _safety_forget(self, lost) -> None:
        if self.safety is not None and lost.sysid in self.safety.sysids:
            self.safety.sysids.remove(lost.sysid)

    # ------------------------------------------------------------ the mission
    async def _fly(self, link: GroundLink, sysids: list[int]) -> None:
        sc = self.scenario
        self.members = FleetMembers(link, sysids)
        self.operator = Operator(link, sysids, sc.separation, members=self.members)
        self.mission = make_mission(link, sc, sysids, self.operator, self.options.planner,
                                    self.options.workers)
        self.mission.on_phase = lambda _phase: self._write("mission")
        if self.options.safety:
            self._start_safety(link, sysids)
            if isinstance(self.mission, PlannedMission):
                # The governor stops plan time while the supervisor cannot predict (hold-all
                # on stale telemetry). Its local corrections do not stop the mission: a paused
                # fleet stands at plan slots the filter's margin may still touch, which kept it
                # "active" and the clock paused until the 30 s abort (3 suite runs). A vehicle
                # an override keeps off its setpoint shows as lag, which pauses on its own.
                self.mission.safety_active = lambda: self.safety.holding_all
        self._flying = True
        task = asyncio.ensure_future(self.mission.run())
        self._step = task
        try:
            await task
            self.outcome.completed = True
            return
        except asyncio.CancelledError:
            if self._stop_reason is None:
                raise
        except (CommandError, WaitTimeout, UserError) as exc:
            await self._land_the_rest(exc)
            raise
        finally:
            self._step = None
        if self._stop_reason != "signal":  # a vehicle lost under land_all
            exc = _Aborted(self._stop_reason)
            await self._land_the_rest(exc)
            raise exc
        self.outcome.interrupted = True
        self._write("holding")
        (await self.operator.hold_all()).raise_first()
        print("gcs fly: fleet holding; Ctrl-C again to land", file=sys.stderr, flush=True)
        await self._land_now.wait()
        self._write("landing")
        (await self.operator.land_all()).raise_first()
        self.summary["landed"] = True

    async def _land_the_rest(self, exc: BaseException) -> None:
        """After a failure: hold and land every vehicle that is still heard (best effort)."""
        print(f"gcs fly: mission failed ({exc}); landing every vehicle still heard",
              file=sys.stderr, flush=True)
        self._write("landing")
        await self.operator.hold_all()
        result = await self.operator.land_all()
        for sysid, err in result.failed.items():
            log.warning("vehicle %d: landing failed: %s", sysid, err)

    # ------------------------------------------------------------ events and signals
    def _stop(self, why: str) -> None:
        if self._stop_reason is None:
            self._stop_reason = why
        if self._step is not None:
            self._step.cancel()

    def _on_sigint(self) -> None:
        press = self.latch.press()
        print(f"gcs fly: Ctrl-C → {press.value}", file=sys.stderr, flush=True)
        if press is Press.HOLD:
            self._stop("signal")
        elif press is Press.LAND:
            self._land_now.set()

    def _on_sigterm(self) -> None:
        print("gcs fly: SIGTERM → land", file=sys.stderr, flush=True)
        self._stop("signal")
        self._land_now.set()

    def _on_event(self, link: GroundLink, event) -> None:
        if isinstance(event, VehicleLost) and event.sysid in self.sysids:
            self._on_lost(link, event)
        elif isinstance(event, VehicleBack) and self.members is not None \
                and event.sysid in self.members.lost:
            log.warning("vehicle %d heard again after %.1f s: hold, then land", event.sysid,
                        event.silence_s)
            task = asyncio.ensure_future(self._recover(link, event.sysid))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    def _on_lost(self, link: GroundLink, event: VehicleLost) -> None:
        sysid = event.sysid
        if sysid in self.outcome.lost:
            return
        # No more setpoints for it: its own failsafe (checked in preflight) takes over, and it
        # does not resume a stale reference should it come back.
        link.stream.disable(sysid)
        self.outcome.lost[sysid] = self.clock.now_s()
        self.flown.lost.add(sysid)
        why = f"vehicle {sysid} lost ({event.silence_s:.1f} s silent)"
        log.warning("%s", why)
        policy = self.scenario.mission.on_vehicle_lost
        snap = link.telemetry.snapshot(sysid)
        # A vehicle lost on the ground before it armed never flew: the fleet does not take
        # off without it (continue is for a vehicle lost in the air).
        was_flying = snap is not None and (snap.armed or snap.landed is LandedState.IN_AIR)
        if (self._flying and was_flying and policy is OnVehicleLost.CONTINUE
                and self.members is not None):
            self.members.mark_lost(sysid)
            self._write("mission")
        elif self._stop_reason is None:
            self._stop(why)

    async def _recover(self, link: GroundLink, sysid: int) -> None:
        """A lost vehicle heard again: :func:`gcs.mission.recovery.recover` (hold, wait until
        nothing is under it, land, disarm); its outcome goes into the summary."""
        self._recoveries[sysid] = await recover(link, sysid, self.sysids,
                                                self.scenario.separation)

    # ------------------------------------------------------------ the summary
    def _write(self, phase: str) -> None:
        """Update the summary and rewrite summary.json (every phase end, every status change)."""
        self.summary["phase"] = phase
        self._fill()
        try:
            self.run_dir.write_summary(self.summary)
        except OSError as exc:
            log.warning("summary.json: %s", exc)

    def _fill(self) -> None:
        m = self.mission
        if m is not None:
            self.summary["phases"] = [vars(p) for p in m.result.phases]
            self.summary["landed"] = bool(m.result.landed or self.summary.get("landed"))
            if isinstance(m, PlannedMission):
                self.summary["planned"] = m.report
        if self.safety is not None:
            self.summary["safety"] = self.safety.stats.summary()
        self.summary["lost_vehicles"] = {str(s): round(t, 2) for s, t in
                                         self.outcome.lost.items()}
        if self._recoveries:
            self.summary["recovered"] = {str(s): r for s, r in self._recoveries.items()}
        self.summary["wall_s"] = round(time.monotonic() - self._t0, 2)

    def _finish(self) -> None:
        m = self.mission
        offset = getattr(m, "offset_s", float("nan"))
        moving_from = offset if offset == offset else float("inf")  # NaN: no mission clock
        flown = self.flown.figures(self.scenario.separation, self.scenario.world, offset,
                                   moving_from)
        self.summary["flown"] = flown
        self.summary["min_separation_ratio"] = flown["min_separation_ratio"]
        self.summary["min_contact_ratio"] = flown["min_contact_ratio"]
        self._fill()
        if isinstance(m, PlannedMission):
            m.report["flight"] = flown  # where the planned mission's report always had it
        radius = self.scenario.separation.vehicle_radius_m
        status = self.outcome.status(flown, radius)
        self.summary["status"] = status.value
        self.summary["problems"] = self.outcome.problems(flown, radius)
        self._write("done")


async def fly(scenario: Scenario, options: FlightOptions) -> dict:
    """Fly ``scenario``; the summary (also in the run directory's summary.json)."""
    return await Flight(scenario, options).run()
