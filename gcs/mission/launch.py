"""Setting up a flight: the simulated fleet to start, the link, rate budgets, failsafe policy.

Pure functions of the scenario and the :class:`FlightOptions` (what ``gcs fly``'s command line
says); :mod:`gcs.mission.runner` uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.config import LinkScheme, Scenario
from gcs.errors import UserError
from gcs.link import FrameMode, LinkConfig, NetworkConfig
from gcs.link.preflight import FailsafePolicy, PolicyAction, RateBudget, budgets_for
from gcs.link.samples import GeodeticPosition
from gcs.link.transport import Scheme, parse_url
from gcs.mission.faults import SIM_FAULT_KINDS, Fault
from gcs.model.world import Bounds
from gcs.runtime.supervisor import FleetLaunch

SIM_ORIGIN = GeodeticPosition(47.397742, 8.545594, 488.0)  # sim-vehicle's default --origin
DISCOVERY_TIMEOUT_S = 20.0
SETPOINT_RATE_HZ = 20.0  # wanted; a serial budget may lower it (never below 2 Hz)
# Simulated vehicles per process by default. Batched vehicles share one clock step, so when
# the machine is overloaded they all stall together and in-step legs keep their geometry;
# one process each, they stalled apart (hello4 on a loaded 2-core box, time-aligned from the
# tlogs: smallest separation ratio 0.68 one per process vs 1.11 batched).
DEFAULT_PER_PROCESS = 25
FENCE_MARGIN_M = 0.5


@dataclass(frozen=True)
class FlightOptions:
    """How to fly a scenario (``gcs fly``'s options; docs in gcs/commands/fly.py)."""

    no_sim: bool = False
    connect: tuple[str, ...] = ()
    speedup: float = 1.0
    tlog: Path | None = None  # default: the run directory's flight.tlog
    run_dir: Path | None = None  # default: runs/<UTC time>-<scenario>/
    per_process: int | None = None
    own_origin: bool = False
    failsafe: str | None = None
    autopilot: str | None = None
    planner: str | None = None
    workers: int = 2
    faults: tuple[Fault, ...] = ()  # gcs fly --faults FILE (gcs.mission.faults)
    safety: bool = True  # the safety supervisor on the setpoints (--no-safety turns it off)


def check_options(scenario: Scenario, options: FlightOptions) -> None:
    """Bad options, before anything starts: UserError naming the option and value."""
    if not (math.isfinite(options.speedup) and options.speedup > 0):
        raise UserError(f"--speedup {options.speedup!r}: must be a positive number")
    if options.per_process is not None and options.per_process < 1:
        raise UserError(f"--per-process {options.per_process}: must be an integer ≥ 1")
    if not (isinstance(options.workers, int) and options.workers >= 1):
        raise UserError(f"--workers {options.workers!r}: must be an integer ≥ 1")
    for url in connections(scenario, options.connect):
        if parse_url(url).scheme is Scheme.SERIAL and not options.no_sim:
            raise UserError(f"{url}: a serial link needs --no-sim")
    rate_budgets(scenario, options)  # a radio too slow for the fleet
    if options.no_sim and any(f.kind in (*SIM_FAULT_KINDS, "kill_vehicle_process")
                              for f in options.faults):
        raise UserError("--faults: vehicle faults need simulated vehicles (drop --no-sim)")


def connections(scenario: Scenario, override: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    urls = list(override) or list(scenario.fleet.urls)
    return tuple(dict.fromkeys(urls))  # unique, in order


def sim_launch(scenario: Scenario, options: FlightOptions) -> FleetLaunch:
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
    per = options.per_process or balanced_per_process(fleet.count)
    # A fault input on every sim process when the fault schedule needs one.
    faults = any(f.kind in SIM_FAULT_KINDS for f in options.faults)
    return FleetLaunch(fleet.count, first, fleet.spawn_ned_m, per, shared, options.own_origin,
                       fault_inputs=faults)


def balanced_per_process(count: int, most: int = DEFAULT_PER_PROCESS) -> int:
    """Vehicles per sim process: the fewest processes that hold ``most`` each, filled evenly
    (27 → 14 + 13, not 25 + 2: on a busy machine a process gets about a fair share of a core,
    so the heaviest process is the one that falls behind real time)."""
    processes = -(-count // most)
    return -(-count // processes)


def link_config(scenario: Scenario, options: FlightOptions,
                budgets: dict[str, RateBudget], tlog_path: Path | None = None) -> LinkConfig:
    bounds = scenario.world.bounds  # the fence: the world, the ground slightly below 0
    fence = Bounds(bounds.min_ned_m, np.maximum(bounds.max_ned_m,
                                                [-math.inf, -math.inf, FENCE_MARGIN_M]))
    autopilot = options.autopilot or (None if scenario.fleet.autopilot.value == "auto"
                                      else scenario.fleet.autopilot.value)
    # --own-origin: each vehicle reports in the frame it booted in (real PX4 does), and the
    # link converts with per-vehicle offsets from HOME_POSITION. It used to be dropped with
    # --no-sim, which left real vehicles' positions unconverted (every figure 0.0). Our own
    # simulated fleet shares sim-vehicle's default geodetic origin; vehicles we did not start
    # take the first vehicle's own frame as the fleet frame (gcs.link.frames).
    own = options.own_origin
    return LinkConfig(connections=connections(scenario, options.connect), geofence=fence,
                      stream_rate_hz=min(b.setpoint_hz for b in budgets.values()),
                      network=NetworkConfig(gcs_sysid=scenario.fleet.gcs_sysid),
                      autopilot=autopilot, tlog_path=tlog_path or options.tlog,
                      frame_mode=FrameMode.FROM_HOME if own else FrameMode.SHARED,
                      fleet_origin=SIM_ORIGIN if own and not options.no_sim else None)


def rate_budgets(scenario: Scenario, options: FlightOptions) -> dict[str, RateBudget]:
    """Budgets per link before connecting (a serial radio may need a lower setpoint rate)."""
    if options.connect:  # which vehicle is on which link is not known yet: spread them evenly
        links = list(dict.fromkeys(options.connect))
        share = math.ceil(scenario.fleet.count / len(links))
        counts = dict.fromkeys(links, share)
    else:
        urls = list(scenario.fleet.urls)
        counts = {url: urls.count(url) for url in dict.fromkeys(urls)}
    return budgets_for(counts, SETPOINT_RATE_HZ)


def failsafe_policy(options: FlightOptions) -> FailsafePolicy:
    """Refuse to fly real vehicles whose failsafes break the policy; set them on simulated ones."""
    action = options.failsafe or ("refuse" if options.no_sim else "set")
    return FailsafePolicy(action=PolicyAction(action))
