"""``gcs worker SCENARIO --vehicles IDS --connect ENDPOINT``: a local-planning worker process.

Runs MPC + APF (gcs.workers.local_worker) for the vehicles ``IDS`` (sysids, e.g. ``1-14`` or
``1,3,5``) of a flight: it connects as a Zenoh client to the ground station's router
(``tcp/127.0.0.1:7447`` by default; another machine's address for a remote worker), reads the
states, obstacles, references and mission window there, and publishes the trajectories. It
needs the scenario file (separation, static obstacles for the field) but no clock: it plans at
the time stamps of the states. Prints one JSON line ``{"event": "ready", ...}`` once
subscribed, and one ``{"event": "stopped", ...}`` with its statistics on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
from pathlib import Path

import numpy as np

from gcs.config import load_scenario
from gcs.errors import UserError
from gcs.workers.bus import ZenohBus
from gcs.workers.local_worker import DEFAULT_RATE_HZ, LocalWorker, run_worker

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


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
    p.add_argument("--vehicles", required=True, help="sysids to plan for, e.g. 1-14 or 1,3,5")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT,
                   help="Zenoh endpoint of the ground station's router (default %(default)s)")
    p.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                   help="planning ticks per shared-clock second (default %(default)s)")
    p.add_argument("--max-wall-s", type=float, default=24 * 3600.0,
                   help="stop after this many wall seconds (default one day)")


def run(args: argparse.Namespace) -> int:
    if not (np.isfinite(args.rate) and 0 < args.rate <= 100):
        raise UserError(f"--rate {args.rate!r}: must be in (0, 100] Hz")
    scenario = load_scenario(args.scenario)
    ids = parse_ids(args.vehicles)
    unknown = sorted(set(ids) - set(scenario.fleet.sysids))
    if unknown:
        raise UserError(f"--vehicles: {unknown} are not sysids of {scenario.path} "
                        f"({min(scenario.fleet.sysids)}-{max(scenario.fleet.sysids)})")
    worker = LocalWorker(ids, scenario.separation, scenario.world.obstacles)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        bus = ZenohBus("client", connect=(args.connect,))
    except Exception as exc:  # zenoh raises its own ZError on a bad or unreachable endpoint
        raise UserError(f"--connect {args.connect!r}: {exc}") from None
    try:
        stats = run_worker(worker, bus, scenario.name, stop, args.rate, args.max_wall_s,
                           on_ready=lambda: print(json.dumps({"event": "ready", "vehicles": ids}),
                                                  flush=True))
    finally:
        bus.close()
    walls = np.array(stats.plan_wall_s) if stats.plan_wall_s else np.zeros(1)
    print(json.dumps({"event": "stopped", "vehicles": ids, "ticks": stats.ticks,
                      "plans": stats.plans, "fallbacks": stats.fallbacks,
                      "dropped_messages": stats.dropped_messages,
                      "tick_wall_ms_median": round(1e3 * float(np.median(walls)), 3),
                      "tick_wall_ms_p99": round(1e3 * float(np.percentile(walls, 99)), 3)}),
          flush=True)
    return 0
