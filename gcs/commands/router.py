"""`gcs router`: a Zenoh router, opened from Python (there is no zenohd binary here).

Workers on other machines join the swarm bus through it in client mode
(``--mode client --connect tcp/ROUTER_HOST:7447``). It listens on ``tcp/0.0.0.0:7447`` unless
told otherwise (``--listen`` repeatable; pass ``tcp/127.0.0.1:PORT`` to stay on this machine)
and may ``--connect`` to other routers.

Prints JSON lines on stdout: ``{"event": "ready", ...}`` once it routes, with ``--watch`` one
``{"event": "worker", "name": ..., "alive": ...}`` per worker of ``--fleet`` joining or
leaving, and ``{"event": "stopped"}`` after SIGINT/SIGTERM (or ``--duration-s``). Exit 0.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import threading
import time

from gcs.bus.config import DEFAULT_ROUTER_PORT, BusMode, add_bus_arguments, bus_config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser, mode=None, listen=(f"tcp/0.0.0.0:{DEFAULT_ROUTER_PORT}",))
    parser.add_argument("--watch", action="store_true",
                        help="print a line when a worker of --fleet joins or leaves")
    parser.add_argument("--duration-s", type=float, default=None,
                        help="stop after this many seconds (default: run until a signal)")


def _emit(event: dict) -> None:
    print(json.dumps(event), flush=True)


def run(args: argparse.Namespace) -> int:
    from gcs.bus.zenoh_bus import ZenohBus

    config = bus_config_from_args(args, mode=BusMode.ROUTER)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with ZenohBus(config) as bus:
            if args.watch:
                bus.subscribe_workers(lambda name, alive: _emit(
                    {"event": "worker", "fleet": config.fleet, "name": name, "alive": alive}))
            _emit({"event": "ready", "pid": os.getpid(), "zid": bus.zid,
                   "listen": list(config.listen), "connect": list(config.connect),
                   "lease_s": config.lease_s})
            deadline = None if args.duration_s is None else time.monotonic() + args.duration_s
            while not stop.wait(0.1):
                if deadline is not None and time.monotonic() >= deadline:
                    break
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    _emit({"event": "stopped"})
    return 0
