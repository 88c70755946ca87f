"""``gcs worker SCENARIO --plan FILE --vehicles IDS --connect ENDPOINT``: a planning worker.

Runs MPC + APF (gcs.workers.local_worker) for the vehicles ``IDS`` (sysids, e.g. ``1-14`` or
``1,3,5``): it joins the swarm bus as a Zenoh client of the ground station's router
(``tcp/127.0.0.1:7447`` by default; another machine's address for a remote worker), reads the
states, obstacles and other vehicles' trajectories there and publishes its vehicles'
trajectories. Its vehicles' global references come from the plan file (plan time τ) and the
mission clock (shared time = τ + offset): ``--offset`` if known in advance, else the mission
clock that the ground station publishes on ``swarm/<fleet>/mission/clock`` once the fleet has
taken off — the worker waits for it at most ``--clock-timeout`` seconds, and a clock of a
higher epoch later re-shifts its references. It needs the scenario file (separation, static
obstacles) but no clock of its own: it plans at the time stamps of the states. Prints
``{"event": "loaded", ...}`` once the bus is open, ``{"event": "ready", ...}`` once it has the
clock, is subscribed and declared alive, ``{"event": "stopped", ...}`` with its statistics on
SIGTERM/SIGINT. With ``--stdin-lifeline`` (how ``gcs fly`` starts its workers) it also stops
when its stdin closes.

With ``--assigned`` (how ``gcs fly`` starts its workers) ``IDS`` are the vehicles it loads, and
it plans those of them that the newest assignment on ``swarm/<fleet>/mission/assignment``
gives to ``--name`` — none until one does; a new assignment moves vehicles at its next tick
(failover, docs/demo.md). After every tick it reports on ``swarm/<fleet>/worker/<name>/tick``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from gcs.bus import BusConfig, BusMode
from gcs.bus.keys import InvalidKeyError, check_name
from gcs.bus.zenoh_bus import ZenohBus
from gcs.config import load_scenario
from gcs.errors import UserError
from gcs.model.mission_clock import MissionClock
from gcs.model.trajectory import Trajectory
from gcs.workers.assignment import AssignmentFollower
from gcs.workers.local_worker import DEFAULT_RATE_HZ, LocalWorker, WorkerStats, run_worker
from gcs.workers.mission_clock import ClockedPlan, wait_for_clock
from gcs.workers.plan_file import load_references

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_CLOCK_TIMEOUT_S = 120.0
# A worker that finds more than this many tick periods between two of its ticks (stopped,
# starved) plans nothing until it hears the assignment again; the ground's stall threshold
# (gcs.workers.failover.STALL_PERIODS) is shorter, so it has reassigned by then.
SELF_STALL_PERIODS = 5


def parse_ids(text: str) -> list[int]:
    """``"1-3,7"`` → [1, 2, 3, 7] (UserError naming the text otherwise)."""
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            out += list(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise UserError(f"--vehicles {text!r}: expected ids like 1-14 or 1,3,5") from None
    if not out or min(out) < 1 or len(set(out)) != len(out):
        raise UserError(f"--vehicles {text!r}: ids must be distinct and ≥ 1")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML (the flight's)")
    p.add_argument("--plan", type=Path, required=True,
                   help="plan file written by gcs fly (global references, plan time)")
    p.add_argument("--vehicles", required=True, help="sysids to plan for, e.g. 1-14 or 1,3,5")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT,
                   help="Zenoh endpoint of the ground station's router (default %(default)s)")
    p.add_argument("--offset", type=float, default=None,
                   help="mission offset, shared s (default: the mission clock on the bus)")
    p.add_argument("--clock-timeout", type=float, default=DEFAULT_CLOCK_TIMEOUT_S,
                   help="wall seconds to wait for the mission clock on the bus "
                        "(default %(default)s)")
    p.add_argument("--stdin-lifeline", action="store_true",
                   help="stop when stdin closes (gcs fly starts its workers so)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="simulated seconds per wall second of the flight (default 1)")
    p.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                   help="planning ticks per shared-clock second (default %(default)s)")
    p.add_argument("--assigned", action="store_true",
                   help="plan only the vehicles (of --vehicles) that the assignment on the "
                        "bus gives to --name (gcs fly starts its workers so)")
    p.add_argument("--name", default=None,
                   help="worker name on the bus (default local-FIRST-LAST of --vehicles)")
    p.add_argument("--max-wall-s", type=float, default=24 * 3600.0,
                   help="stop after this many wall seconds (default one day)")


def _fixed_clock(args: argparse.Namespace) -> MissionClock | None:
    """The ``--offset`` clock (epoch 0: never re-shifted), None to take it from the bus."""
    if args.offset is None:
        return None
    try:
        return MissionClock(args.offset, epoch=0)
    except ValueError:
        raise UserError(f"--offset {args.offset!r}: must be a finite number of seconds") from None


def _stop_on_eof(stop: threading.Event) -> None:
    """Stop when stdin closes: the ground station that started us has gone (even SIGKILLed)."""
    while sys.stdin.readline():
        pass
    stop.set()


def run(args: argparse.Namespace) -> int:
    if not (np.isfinite(args.rate) and 0 < args.rate <= 100):
        raise UserError(f"--rate {args.rate!r}: must be in (0, 100] Hz")
    if not (np.isfinite(args.speedup) and args.speedup > 0):
        raise UserError(f"--speedup {args.speedup!r}: must be a positive number")
    if not (np.isfinite(args.clock_timeout) and args.clock_timeout > 0):
        raise UserError(f"--clock-timeout {args.clock_timeout!r}: must be a positive number")
    fixed = _fixed_clock(args)
    scenario = load_scenario(args.scenario)
    ids = parse_ids(args.vehicles)
    unknown = sorted(set(ids) - set(scenario.fleet.sysids))
    if unknown:
        raise UserError(f"--vehicles: {unknown} are not sysids of {scenario.path}")
    plan = load_references(args.plan, ids)
    name = args.name if args.name is not None else f"local-{ids[0]}-{ids[-1]}"
    try:
        check_name("--name", name)
    except InvalidKeyError as exc:
        raise UserError(str(exc)) from None
    follower = (AssignmentFollower(name, SELF_STALL_PERIODS / args.rate) if args.assigned
                else None)
    bus = ZenohBus(BusConfig(fleet=scenario.name, mode=BusMode.CLIENT, connect=(args.connect,)))
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        print(json.dumps({"event": "loaded", "vehicles": ids}), flush=True)
        if args.stdin_lifeline:  # started by gcs fly: its end closes our stdin
            threading.Thread(target=_stop_on_eof, args=(stop,), daemon=True).start()
        clock = fixed or wait_for_clock(bus, args.clock_timeout, stop)
        stats = WorkerStats()
        if clock is not None:
            clocked = ClockedPlan(plan, clock)
            worker = LocalWorker(clocked.references(), scenario.separation,
                                 scenario.world.obstacles)
            if fixed is None:  # a clock of a higher epoch re-shifts the references

                def rebase(refs: dict[int, Trajectory]) -> None:
                    worker.references = refs

                clocked.follow_on(bus, rebase)
            ready = {"event": "ready", "name": name, "vehicles": ids,
                     "offset_s": clock.offset_s, "epoch": clock.epoch}
            stats = run_worker(worker, bus, name, stop, args.rate, args.speedup,
                               args.max_wall_s, on_ready=lambda: print(json.dumps(ready),
                                                                       flush=True),
                               follower=follower)
        rejected = bus.stats().rejected
    finally:
        bus.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    walls = np.array(stats.plan_wall_s) if stats.plan_wall_s else np.zeros(1)
    print(json.dumps({"event": "stopped", "name": name, "vehicles": ids, "ticks": stats.ticks,
                      "plans": stats.plans, "fallbacks": stats.fallbacks,
                      "continued": stats.continued, "reinitialised": stats.reinitialised,
                      "stalls": 0 if follower is None else follower.stalls,
                      "rejected_samples": rejected,
                      "tick_wall_ms_median": round(1e3 * float(np.median(walls)), 3),
                      "tick_wall_ms_p99": round(1e3 * float(np.percentile(walls, 99)), 3)}),
          flush=True)
    return 0
