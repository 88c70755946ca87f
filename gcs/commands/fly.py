"""``gcs fly SCENARIO``: fly a scenario end to end and print its JSON summary.

This module only parses and prints; the flight itself (sim fleet, link, discovery, preflight,
takeoff, the runner, supervision, landing, the outcome) is :mod:`gcs.mission.runner`.
A scenario with formations is flown as the planned mission (SIPP plan + MPC/APF workers over
the swarm bus, docs/demo.md) unless ``--planner straight``. The first Ctrl-C holds the fleet,
the second lands it on planned spots; SIGTERM does both at once. With ``--no-sim`` nothing is
started and nothing is ever killed: point ``--connect`` at the real vehicles' links (see
docs/architecture.md).

Exit codes (:mod:`gcs.mission.outcome`): 0 ok; 3 separation_violated; 4 clearance_violated;
5 vehicle_lost; 6 aborted; 130 interrupted; 1 an error before anything flew; 2 bad usage.
The summary is the last line on stdout and ``RUN_DIR/summary.json``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
from pathlib import Path

from gcs.config import load_scenario
from gcs.link.preflight import PolicyAction
from gcs.mission.faults import load_faults
from gcs.mission.launch import DEFAULT_PER_PROCESS, FlightOptions, check_options
from gcs.mission.outcome import exit_code
from gcs.mission.rundir import json_safe
from gcs.mission.runner import fly
from gcs.workers.planned_mission import DEFAULT_WORKERS, PLANNERS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML (see docs/scenarios.md)")
    p.add_argument("--no-sim", action="store_true",
                   help="fly vehicles that are already running (never start or stop them)")
    p.add_argument("--connect", action="append", default=[], metavar="URL",
                   help="link URL instead of the scenario's (repeatable), e.g. "
                        "udpin:0.0.0.0:14550 or /dev/ttyUSB0:57600")
    p.add_argument("--speedup", type=float, default=None,
                   help="simulated seconds per wall second (default: the scenario's)")
    p.add_argument("--tlog", type=Path, default=None,
                   help="record every message to this tlog (default: RUN_DIR/flight.tlog)")
    p.add_argument("--run-dir", type=Path, default=None,
                   help="where the run's flight.tlog, summary.json and gcs.log go (default: "
                        "runs/<UTC time>-<scenario>/)")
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
    p.add_argument("--faults", type=Path, default=None, metavar="FILE.toml",
                   help="run a scripted fault schedule during the flight (kill/stop a worker, "
                        "silence/kill a vehicle, drop/delay its packets, stall the ground "
                        "station; see gcs/mission/faults.py and docs/safety.md)")
    p.add_argument("--safety", action=argparse.BooleanOptionalAction, default=True,
                   help="the safety supervisor: a barrier filter on every streamed setpoint, "
                        "hold-all on stale telemetry (docs/safety.md, docs/runtime-safety.md; "
                        "default on, --no-safety turns it off)")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")


def run(args: argparse.Namespace) -> int:
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(logging.INFO if args.verbose else logging.WARNING)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    root.setLevel(logging.INFO)  # the run directory's gcs.log takes INFO whatever -v says
    scenario = load_scenario(args.scenario)
    speedup = args.speedup if args.speedup is not None else scenario.clock.speedup
    options = FlightOptions(no_sim=args.no_sim, connect=tuple(args.connect), speedup=speedup,
                            tlog=args.tlog, run_dir=args.run_dir, per_process=args.per_process,
                            own_origin=args.own_origin, failsafe=args.failsafe,
                            autopilot=args.autopilot, planner=args.planner,
                            workers=args.workers,
                            faults=load_faults(args.faults, list(scenario.fleet.sysids))
                            if args.faults else (), safety=args.safety)
    check_options(scenario, options)
    summary = asyncio.run(fly(scenario, options))
    print(json.dumps(json_safe(summary)), flush=True)
    return exit_code(summary["status"])
