"""Helpers of the bus tests: loopback ports, deterministic samples, and a peer program.

Run as a script it is a separate bus process (``python tests/gcs/bus_testing.py --help``):
it opens a ZenohBus, optionally declares a worker token, prints one JSON ``ready`` line and
publishes :func:`sample_state` of its vehicles at a fixed rate until its duration ends.
:func:`spawned_publisher` does the same as a ``multiprocessing`` spawn target.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from collections.abc import Callable
from multiprocessing.connection import Connection

import numpy as np

from gcs.bus.config import BusConfig, add_bus_arguments, bus_config_from_args
from gcs.bus.zenoh_bus import BusOpenError, ZenohBus
from gcs.model.vehicle import LandedState, VehicleState

_HANDED_OUT: set[int] = set()  # ports free_port gave this process (each test gets a new one)


def free_port() -> int:
    """A TCP port on loopback that the OS chose just now (bind port 0, read it, close), never
    one this process was given before (no lingering connection of an earlier test reaches it).
    Another process may bind it before the caller does: :func:`open_listening_bus` retries."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _HANDED_OUT:
            _HANDED_OUT.add(port)
            return port


def _binds(port: int) -> bool:
    """Whether ``port`` binds on loopback now for both TCP and UDP."""
    for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def free_port_run(count: int) -> int:
    """The first of ``count`` consecutive loopback ports (TCP and UDP) that all bind now,
    starting at a port the OS chose (for programs that take a first port and count on)."""
    for _ in range(100):
        first = free_port()
        if all(_binds(p) for p in range(first, first + count)):
            _HANDED_OUT.update(range(first, first + count))
            return first
    raise RuntimeError(f"no {count} consecutive free loopback ports in 100 tries")


def open_listening_bus(make_config: Callable[[str], BusConfig]) -> tuple[ZenohBus, str]:
    """A ZenohBus listening on a free loopback port: ``make_config(endpoint)`` gives its
    config. Returns (bus, endpoint). If another process bound the port between
    :func:`free_port` and Zenoh's bind (BusOpenError), it tries once more on a new port."""
    where = endpoint(free_port())
    try:
        return ZenohBus(make_config(where)), where
    except BusOpenError:  # taken in between by another process: once more, on a new port
        where = endpoint(free_port())
        return ZenohBus(make_config(where)), where


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def sample_state(vehicle_id: int, k: int) -> VehicleState:
    """The k-th state a test publisher sends for ``vehicle_id`` (t_s = k / 100)."""
    return VehicleState(vehicle_id, k / 100.0, np.array([float(vehicle_id), 0.5 * k, -2.0]),
                        np.array([0.0, 50.0, -0.25 * vehicle_id]), yaw_rad=(0.01 * k) % 3.0,
                        armed=True, mode="OFFBOARD", landed=LandedState.IN_AIR)


def sample_index(state: VehicleState) -> int:
    return round(state.t_s * 100.0)


def publish_loop(config: BusConfig, vehicles: list[int], worker: str | None,
                 rate_hz: float, duration_s: float,
                 ready: Callable[[ZenohBus], None]) -> None:
    """Publish ``sample_state(v, k)`` for k = 0, 1, … at ``rate_hz`` for ``duration_s``."""
    with ZenohBus(config) as bus:
        if worker:
            bus.declare_worker(worker)
        ready(bus)
        deadline = time.monotonic() + duration_s
        k = 0
        while time.monotonic() < deadline:
            for v in vehicles:
                bus.publish_state(sample_state(v, k))
            k += 1
            time.sleep(1.0 / rate_hz)


def spawned_publisher(config: BusConfig, vehicles: list[int], duration_s: float,
                      conn: Connection) -> None:
    """A ``multiprocessing`` (spawn) target: reports its zid on ``conn`` when ready."""
    publish_loop(config, vehicles, None, 100.0, duration_s, lambda bus: conn.send(bus.zid))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bus_arguments(parser)
    parser.add_argument("--vehicles", default="", help="comma-separated vehicle ids")
    parser.add_argument("--worker", default=None, help="declare this worker's token")
    parser.add_argument("--rate-hz", type=float, default=100.0)
    parser.add_argument("--duration-s", type=float, default=10.0)
    args = parser.parse_args(argv)
    vehicles = [int(v) for v in args.vehicles.split(",") if v]

    def ready(bus: ZenohBus) -> None:
        print(json.dumps({"event": "ready", "zid": bus.zid}), flush=True)

    publish_loop(bus_config_from_args(args), vehicles, args.worker, args.rate_hz,
                 args.duration_s, ready)
    return 0


if __name__ == "__main__":
    sys.exit(main())
