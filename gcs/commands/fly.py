"""``gcs fly SCENARIO``: fly a waypoint scenario without planners, end to end.

Starts the simulated fleet (unless ``--no-sim``), opens the links, waits for every vehicle,
runs preflight (rates, failsafe policy), flies the mission (take off, straight legs to the
formation / waypoints, land on planned spots, disarm) and prints one JSON summary line. A
scenario with formations is flown as the planned mission instead (SIPP plan + MPC/APF worker
processes over the swarm bus, ``gcs.workers``, docs/demo.md) unless ``--planner straight``. The
first Ctrl-C stops the mission and holds the fleet; the second lands it on planned spots;
SIGTERM does both at once. The simulated fleet is stopped by PID at the end, and gets SIGTERM
from the kernel should this process die first.
With ``--no-sim`` nothing is started and nothing is ever killed: point ``--connect`` at the
real vehicles' links (see docs/architecture.md).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from gcs.clock import SharedClock
from gcs.config import LinkScheme, Scenario, load_scenario
from gcs.errors import UserError
from gcs.link import (
    CommandError,
    FrameMode,
    GroundLink,
    LinkConfig,
    NetworkConfig,
    VehicleLost,
    WaitTimeout,
)
from gcs.link.preflight import (
    FailsafePolicy,
    PolicyAction,
    RateBudget,
    budgets_for,
    run_preflight,
)
from gcs.link.samples import GeodeticPosition
from gcs.link.transport import Scheme, parse_url
from gcs.model.world import Bounds
from gcs.runtime.operator import InterruptLatch, Operator, Press
from gcs.runtime.supervisor import FleetLaunch, SimSupervisor
from gcs.runtime.waypoints import WaypointMission
from gcs.workers.planned_mission import DEFAULT_WORKERS, PLANNERS, PlannedMission, make_mission

log = logging.getLogger("gcs.fly")

SIM_ORIGIN = GeodeticPosition(47.397742, 8.545594, 488.0)  # sim-vehicle's default --origin
DISCOVERY_TIMEOUT_S = 20.0
SETPOINT_RATE_HZ = 20.0  # wanted; a serial budget may lower it (never below 2 Hz)
# Simulated vehicles per process by default. Batched vehicles share one clock step, so when
# the machine is overloaded they all stall together and in-step legs keep their geometry;
# one process each, they stalled apart (hello4 on a loaded 2-core box, time-aligned from the
# tlogs: smallest separation ratio 0.68 one per process vs 1.11 batched).
DEFAULT_PER_PROCESS = 25
FENCE_MARGIN_M = 0.5


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML (see docs/scenarios.md)")
    p.add_argument("--no-sim", action="store_true",
                   help="fly vehicles that are already running (never start or stop them)")
    p.add_argument("--connect", action="append", default=[], metavar="URL",
                   help="link URL instead of the scenario's (repeatable), e.g. "
                        "udpin:0.0.0.0:14550 or /dev/ttyUSB0:57600")
    p.add_argument("--speedup", type=float, default=None,
                   help="simulated seconds per wall second (default: the scenario's)")
    p.add_argument("--tlog", type=Path, default=None, help="record every message to this tlog")
    p.add_argument("--per-process", type=int, default=None,
                   help=f"simulated vehicles per process, batched (default: as few "
                        f"processes as hold up to {DEFAULT_PER_PROCESS} each, balanced: "
                        "27 vehicles run as 14 + 13)")
    p.add_argument("--own-origin", action="store_true",
                   help="simulated vehicles start their local frame where they boot; the "
                        "ground station converts with per-vehicle offsets from HOME_POSITION")
    p.add_argument("--failsafe", choices=[a.value for a in PolicyAction], default=None,
                   help="failsafe parameters that break the policy: refuse to fly, warn, or "
                        "set them (default: set for simulated vehicles, refuse with --no-sim)")
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default=None,
                   help="force the autopilot profile (default: from the HEARTBEAT)")
    p.add_argument("--planner", choices=PLANNERS, default=None,
                   help="planned: SIPP mission plan + MPC/APF workers (default when the "
                        "scenario has formations, docs/demo.md); straight: in-step straight legs")
    p.add_argument("--workers", type=int, default=DEFAULT_WORKERS,
                   help="local-planning worker processes of a planned mission (default "
                        "%(default)s)")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s", stream=sys.stderr)
    scenario = load_scenario(args.scenario)
    speedup = args.speedup if args.speedup is not None else scenario.clock.speedup
    if not (math.isfinite(speedup) and speedup > 0):
        raise UserError(f"--speedup {speedup!r}: must be a positive number")
    summary = asyncio.run(_fly(scenario, args, SharedClock(speedup=speedup)))
    print(json.dumps(_json_safe(summary)), flush=True)
    if summary["status"] == "interrupted":
        return 130
    return 0 if summary["status"] == "ok" else 1


def _json_safe(value):
    """NaN/inf → None, recursively (the summary is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def connections(scenario: Scenario, override: list[str]) -> tuple[str, ...]:
    urls = override or list(scenario.fleet.urls)
    return tuple(dict.fromkeys(urls))  # unique, in order


def sim_launch(scenario: Scenario, args: argparse.Namespace) -> FleetLaunch:
    fleet = scenario.fleet
    instances = list(fleet.instances)
    first = instances[0]
    if instances != list(range(first, first + fleet.count)):
        raise UserError(f"{scenario.path}: simulated instances must be consecutive, got "
                        f"{instances}")
    if list(fleet.sysids) != [i + 1 for i in instances]:
        raise UserError(f"{scenario.path}: fleet.sysids {list(fleet.sysids)}: simulated "
                        "vehicles have sysid = instance + 1 (drop fleet.sysids, or --no-sim)")
    shared = None
    if fleet.scheme is LinkScheme.SHARED:
        spec = parse_url(fleet.urls[0])
        host = "127.0.0.1" if spec.host in ("0.0.0.0", "") else spec.host
        shared = f"udpout:{host}:{spec.port}"
    elif fleet.scheme is LinkScheme.EXPLICIT:
        raise UserError(f"{scenario.path}: fleet.link.scheme = \"explicit\" needs --no-sim "
                        "(the simulator runs the per_vehicle and shared schemes)")
    per = args.per_process or balanced_per_process(fleet.count)
    return FleetLaunch(fleet.count, first, fleet.spawn_ned_m, per, shared, args.own_origin)


def balanced_per_process(count: int, most: int = DEFAULT_PER_PROCESS) -> int:
    """Vehicles per sim process: the fewest processes that hold ``most`` each, filled evenly
    (27 → 14 + 13, not 25 + 2: on a busy machine a process gets about a fair share of a core,
    so the heaviest process is the one that falls behind real time)."""
    processes = -(-count // most)
    return -(-count // processes)


def link_config(scenario: Scenario, args: argparse.Namespace,
                budgets: dict[str, RateBudget]) -> LinkConfig:
    bounds = scenario.world.bounds  # the fence: the world, the ground slightly below 0
    fence = Bounds(bounds.min_ned_m, np.maximum(bounds.max_ned_m,
                                                [-math.inf, -math.inf, FENCE_MARGIN_M]))
    autopilot = args.autopilot or (None if scenario.fleet.autopilot.value == "auto"
                                   else scenario.fleet.autopilot.value)
    own = args.own_origin and not args.no_sim
    return LinkConfig(connections=connections(scenario, args.connect), geofence=fence,
                      stream_rate_hz=min(b.setpoint_hz for b in budgets.values()),
                      network=NetworkConfig(gcs_sysid=scenario.fleet.gcs_sysid),
                      autopilot=autopilot, tlog_path=args.tlog,
                      frame_mode=FrameMode.FROM_HOME if own else FrameMode.SHARED,
                      fleet_origin=SIM_ORIGIN if own else None)


def rate_budgets(scenario: Scenario, args: argparse.Namespace) -> dict[str, RateBudget]:
    """Budgets per link before connecting (a serial radio may need a lower setpoint rate)."""
    if args.connect:  # which vehicle is on which link is not known yet: spread them evenly
        links = list(dict.fromkeys(args.connect))
        share = math.ceil(scenario.fleet.count / len(links))
        counts = dict.fromkeys(links, share)
    else:
        urls = list(scenario.fleet.urls)
        counts = {url: urls.count(url) for url in dict.fromkeys(urls)}
    return budgets_for(counts, SETPOINT_RATE_HZ)


def _policy(args: argparse.Namespace) -> FailsafePolicy:
    action = args.failsafe or ("refuse" if args.no_sim else "set")
    return FailsafePolicy(action=PolicyAction(action))


async def _fly(scenario: Scenario, args: argparse.Namespace, clock: SharedClock) -> dict:
    t0 = time.monotonic()
    summary: dict = {"scenario": scenario.name, "vehicles": scenario.fleet.count,
                     "speedup": clock.speedup, "status": "failed",
                     "links": list(connections(scenario, args.connect))}
    for url in connections(scenario, args.connect):
        if parse_url(url).scheme is Scheme.SERIAL and not args.no_sim:
            raise UserError(f"{url}: a serial link needs --no-sim")
    budgets = rate_budgets(scenario, args)
    link = GroundLink(link_config(scenario, args, budgets), clock)
    supervisor = None if args.no_sim else SimSupervisor(sim_launch(scenario, args), clock)
    separation = _SeparationWatch(link, list(scenario.fleet.sysids), scenario)
    try:
        await link.start()
        if supervisor is not None:
            await supervisor.start_async()
            summary["sim_pid"] = supervisor.pid
            log.info("simulated fleet up: sim-fleet pid %d, %d vehicles", supervisor.pid,
                     len(supervisor.vehicles))
        sysids = await link.wait_for_vehicles(sysids=list(scenario.fleet.sysids),
                                              timeout_s=DISCOVERY_TIMEOUT_S)
        report = await run_preflight(link, sysids, _policy(args), budgets=budgets)
        summary["preflight"] = report.lines()
        separation.start()
        status, mission = await _run_with_operator(link, scenario, sysids, args)
        summary["status"] = status
        summary["phases"] = [vars(p) for p in mission.result.phases]
        summary["landed"] = mission.result.landed or status == "interrupted"
        if isinstance(mission, PlannedMission):
            summary["planned"] = mission.report
    except (CommandError, WaitTimeout, MissionAborted) as exc:
        summary["error"] = str(exc)
    finally:
        separation.stop()
        summary["min_separation_ratio"] = separation.min_ratio
        summary["setpoints_sent"] = link.stream.stats.sent
        summary["setpoints_refused"] = link.stream.stats.refused
        await link.close()
        if supervisor is not None:
            supervisor.stop()
        summary["wall_s"] = round(time.monotonic() - t0, 2)
    return summary


class MissionAborted(Exception):  # noqa: N818 (an outcome, caught below)
    """A mission vehicle went silent: the mission stops, the rest of the fleet lands."""


async def _run_with_operator(link: GroundLink, scenario: Scenario, sysids: list[int],
                             args: argparse.Namespace
                             ) -> tuple[str, WaypointMission | PlannedMission]:
    """Run the mission. Ctrl-C once → hold, twice → land on planned spots; SIGTERM → both.
    A vehicle lost (or a failed command) → every vehicle still heard lands; status "failed"."""
    loop = asyncio.get_running_loop()
    operator = Operator(link, sysids, scenario.separation)
    mission = make_mission(link, scenario, sysids, operator, args.planner, args.workers)
    task = loop.create_task(mission.run())
    latch = InterruptLatch()
    land_now = asyncio.Event()
    reason: list[str] = []  # why the mission task was cancelled: "signal" or a lost vehicle

    def stop(why: str) -> None:
        if not reason:
            reason.append(why)
        task.cancel()

    def on_sigint() -> None:
        press = latch.press()
        print(f"gcs fly: Ctrl-C → {press.value}", file=sys.stderr, flush=True)
        if press is Press.HOLD:
            stop("signal")
        elif press is Press.LAND:
            land_now.set()

    def on_sigterm() -> None:
        print("gcs fly: SIGTERM → land", file=sys.stderr, flush=True)
        stop("signal")
        land_now.set()

    def on_event(event) -> None:
        if isinstance(event, VehicleLost) and event.sysid in sysids:
            # No more setpoints for it: its own failsafe (checked in preflight) takes over,
            # and it does not resume a stale reference should it come back.
            link.stream.disable(event.sysid)
            if not task.done():
                stop(f"vehicle {event.sysid} lost ({event.silence_s:.1f} s silent)")

    loop.add_signal_handler(signal.SIGINT, on_sigint)
    loop.add_signal_handler(signal.SIGTERM, on_sigterm)
    link.on_event(on_event)
    try:
        try:
            await task
            return "ok", mission
        except asyncio.CancelledError:
            if not reason:
                raise
            if reason[0] != "signal":
                raise MissionAborted(reason[0]) from None
        except (CommandError, WaitTimeout) as exc:
            await _land_the_rest(operator, exc)
            raise
        (await operator.hold_all()).raise_first()
        print("gcs fly: fleet holding; Ctrl-C again to land", file=sys.stderr, flush=True)
        await land_now.wait()
        (await operator.land_all()).raise_first()
        return "interrupted", mission
    except MissionAborted as exc:
        await _land_the_rest(operator, exc)
        raise
    finally:
        loop.remove_signal_handler(signal.SIGINT)
        loop.remove_signal_handler(signal.SIGTERM)
        if not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


async def _land_the_rest(operator: Operator, exc: BaseException) -> None:
    """After a failure: hold and land every vehicle that is still heard (best effort)."""
    print(f"gcs fly: mission failed ({exc}); landing every vehicle still heard",
          file=sys.stderr, flush=True)
    await operator.hold_all()
    result = await operator.land_all()
    for sysid, err in result.failed.items():
        log.warning("vehicle %d: landing failed: %s", sysid, err)


class _SeparationWatch:
    """Smallest pairwise separation ratio flown (10 Hz, vehicles with a position).

    Snapshots arrive at different instants (a vehicle process sends its vehicles' positions in
    one burst, another process a few ms later), so each position is first carried to a common
    time with its own velocity: ``p + v · (t_common − t_s)``. Comparing raw latest positions
    mixes instants and under-reports the separation of moving vehicles."""

    def __init__(self, link: GroundLink, sysids: list[int], scenario: Scenario) -> None:
        self.link, self.sysids, self.spec = link, sysids, scenario.separation
        self.min_ratio = math.inf
        self._task: asyncio.Task | None = None

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()

    async def _run(self) -> None:
        while True:
            snaps = [self.link.telemetry.snapshot(s) for s in self.sysids]
            snaps = [s for s in snaps if s is not None and s.has_position and
                     np.all(np.isfinite(s.vel_ned_m_s))]
            if len(snaps) >= 2:
                t_common = max(s.t_s for s in snaps)
                pts = np.array([s.pos_ned_m + s.vel_ned_m_s * (t_common - s.t_s) for s in snaps])
                self.min_ratio = min(self.min_ratio, self.spec.pairwise_min_ratio(pts)[0])
            await asyncio.sleep(0.1)
