"""Console scripts ``sim-vehicle`` (one process, 1..K vehicles) and ``sim-fleet`` (N vehicles).

``sim-vehicle`` prints one JSON line when its sockets are bound::

    {"event": "ready", "pid": ..., "vehicles": [{"instance": 0, "sysid": 1,
     "bind": "127.0.0.1:14580", "peers": ["127.0.0.1:14540"]}]}

and then runs until SIGINT/SIGTERM. Bad options end with one ``sim-vehicle: error: ...`` line
(exit code 2). ``sim-fleet`` prints one such line per vehicle and stops all its children on
SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from sim_vehicle import fleet as fleet_mod
from sim_vehicle.autopilot.autopilot import VehicleConfig
from sim_vehicle.autopilot.geo import GeoOrigin, OriginError
from sim_vehicle.autopilot.ports import PortBases, PortError, default_ports, parse_peer_url
from sim_vehicle.autopilot.runner import Rates, VehicleHost
from sim_vehicle.autopilot.telemetry import LinkMode
from sim_vehicle.clock import ClockError, SimClock
from sim_vehicle.core import CONTROL_HZ_DEFAULT, PHYSICS_HZ_DEFAULT, BankError
from sim_vehicle.faults import FaultInput
from sim_vehicle.lifetime import ORPHAN_MAX_SIM_S, OrphanError, OrphanRule
from sim_vehicle.params import ParamsError, load_airframe

SETUP_ERRORS = (ParamsError, ClockError, OriginError, PortError, BankError,
                fleet_mod.FleetError, OrphanError)


class OptionError(Exception):
    """A command-line value that parses but makes no sense (names the option)."""


def _triple(option: str, text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as exc:
        raise OptionError(f"{option} {text!r}: expected three numbers A,B,C") from exc
    if len(values) != 3 or not all(map(math.isfinite, values)):
        raise OptionError(f"{option} {text!r}: expected three finite numbers A,B,C")
    return values  # type: ignore[return-value]


def _add_clock_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--epoch", type=float, default=None,
                   help="fleet epoch, a time.monotonic() reading [s] (default: now)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="simulated seconds per wall second (default 1)")


def _add_orphan_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--exit-without-gcs", type=float, default=None, metavar="SIM_S",
                   help="exit once no GCS HEARTBEAT was heard for SIM_S simulated seconds "
                        "(counted from the start) and every vehicle is disarmed, e.g. after "
                        "the ground station died and the vehicles' failsafe landed them "
                        "(default: never; gcs fly passes it)")
    p.add_argument("--exit-without-gcs-max", type=float, default=ORPHAN_MAX_SIM_S,
                   metavar="SIM_S",
                   help="with --exit-without-gcs: exit after SIM_S simulated seconds without "
                        "a GCS even if vehicles are still armed (a failsafe that never lands, "
                        "e.g. NAV_DLL_ACT 0 or 1; default %(default)g)")


def _orphan_args(args: argparse.Namespace) -> list[str]:
    """The options above as sim-fleet forwards them to each vehicle process."""
    if args.exit_without_gcs is None:
        return []
    return ["--exit-without-gcs", repr(args.exit_without_gcs),
            "--exit-without-gcs-max", repr(args.exit_without_gcs_max)]


def vehicle_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim-vehicle", description="Simulated PX4-like quadrotor(s).")
    p.add_argument("--instance", type=int, default=0, help="first instance (sysid = instance+1)")
    p.add_argument("--count", type=int, default=1, help="vehicles in this process (batched)")
    p.add_argument("--home-ned", action="append", default=[], metavar="N,E,D",
                   help="spawn point in the fleet NED frame [m]; once per vehicle")
    p.add_argument("--params", type=Path, default=None, help="airframe TOML (default 450 mm)")
    _add_clock_args(p)
    p.add_argument("--gcs", action="append", default=[], metavar="URL",
                   help="extra peer, e.g. udpout:127.0.0.1:14550 (repeatable)")
    p.add_argument("--no-api-peer", action="store_true",
                   help="do not send to the API peer port (only to --gcs peers)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind and of the API peer")
    p.add_argument("--bind-port", type=int, action="append", default=[],
                   help="override the bind port, once per vehicle (0 = any free port)")
    p.add_argument("--peer-port", type=int, action="append", default=[],
                   help="override the API peer port, once per vehicle")
    for name, default in (("api-bind-base", 14580), ("api-peer-base", 14540),
                          ("swarm-bind-base", 30000), ("swarm-peer-base", 20000)):
        p.add_argument(f"--{name}", type=int, default=default, help=f"default {default}")
    p.add_argument("--own-origin", action="store_true",
                   help="local frame starts at the spawn point (as a freshly booted PX4)")
    p.add_argument("--origin", default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                   help="geodetic position of the fleet frame origin")
    p.add_argument("--mavlink-mode", choices=[m.value for m in LinkMode], default="onboard",
                   help="default stream rates as PX4's mavlink -m (default onboard)")
    p.add_argument("--physics-hz", type=float, default=PHYSICS_HZ_DEFAULT,
                   help=f"RK4 physics rate, simulated time (default {PHYSICS_HZ_DEFAULT:g}: 4 ms "
                        "steps as PX4 SITL's Gazebo and jMAVSim; within 4.3 mm of an exact "
                        "integration over a 10 s manoeuvre, sim_vehicle/core.py)")
    p.add_argument("--control-hz", type=float, default=CONTROL_HZ_DEFAULT,
                   help=f"onboard cascade rate, simulated time (default {CONTROL_HZ_DEFAULT:g})")
    p.add_argument("--tick-hz", type=float, default=100.0,
                   help="autopilot/telemetry loop rate, simulated time")
    p.add_argument("--stats-json", type=Path, default=None,
                   help="write loop timing and counters here on exit; '{instance}' in the "
                        "path becomes the first instance (sim-fleet -- --stats-json "
                        "DIR/sim-{instance}.json gives each process its own file)")
    p.add_argument("--run-for", type=float, default=None, help="stop after this many wall s")
    p.add_argument("--fault-port", type=int, default=None, metavar="PORT",
                   help="take fault requests (JSON datagrams: silence, kill, drop, delay, "
                        "clear; sim_vehicle/faults.py) on 127.0.0.1:PORT (0 = any free port, "
                        "reported as fault_port in the ready line)")
    p.add_argument("--fault-seed", type=int, default=0,
                   help="seed of the drop fault's random draws (with the instance)")
    _add_orphan_args(p)
    p.add_argument("--nice", type=int, default=0, metavar="N",
                   help="lower this process's CPU priority by N (os.nice, 0-19) so that a "
                        "ground station on the same machine is not preempted by the vehicles "
                        "that stand in for separate hardware")
    return p


def _per_vehicle(option: str, values: list, count: int) -> list:
    if values and len(values) != count:
        raise OptionError(f"{option} given {len(values)} times for --count {count}")
    return values


def build_vehicles(args: argparse.Namespace):
    if args.count < 1:
        raise OptionError(f"--count {args.count}: must be >= 1")
    homes = [_triple("--home-ned", h) for h in _per_vehicle("--home-ned", args.home_ned,
                                                           args.count)]
    if not homes:
        homes = [(0.0, 0.0, 0.0)] * args.count if args.count == 1 else list(
            fleet_mod.layout(args.count, "grid", 2.0))
    binds = _per_vehicle("--bind-port", args.bind_port, args.count)
    peers_override = _per_vehicle("--peer-port", args.peer_port, args.count)
    geo = GeoOrigin(*_triple("--origin", args.origin))
    bases = PortBases(args.api_bind_base, args.api_peer_base, args.swarm_bind_base,
                      args.swarm_peer_base)
    extra = [parse_peer_url(u) for u in args.gcs]
    out = []
    for k in range(args.count):
        instance = args.instance + k
        bind_port, peer_port = default_ports(instance, bases)
        bind_port = binds[k] if binds else bind_port
        peer_port = peers_override[k] if peers_override else peer_port
        peers = ([] if args.no_api_peer else [(args.host, peer_port)]) + extra
        cfg = VehicleConfig(instance, np.array(homes[k], float), geo, args.own_origin,
                            LinkMode(args.mavlink_mode))
        out.append((cfg, (args.host, bind_port), peers))
    return out


class _StopFlag:
    """Set by SIGINT/SIGTERM while installed; the previous handlers come back on exit."""

    def __init__(self) -> None:
        self.stop = False
        self._previous = {}

    def __call__(self, *_: object) -> None:
        self.stop = True

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._previous[sig] = signal.signal(sig, self)
        return self

    def __exit__(self, *_: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def vehicle_main(argv: list[str] | None = None) -> int:
    args = vehicle_parser().parse_args(argv)
    with _StopFlag() as stop:
        return _run_vehicles(args, stop)


def _run_vehicles(args: argparse.Namespace, stop: _StopFlag) -> int:
    try:
        if not 0 <= args.nice <= 19:
            raise OptionError(f"--nice {args.nice}: must be 0..19")
        if args.nice:
            os.nice(args.nice)
        vehicles = build_vehicles(args)
        clock = SimClock.from_options(args.epoch, args.speedup)
        rates = Rates(args.physics_hz, args.control_hz, args.tick_hz)
        orphan = OrphanRule.from_options(args.exit_without_gcs, args.exit_without_gcs_max)
        faults = None
        if args.fault_port is not None:
            faults = FaultInput(args.fault_port, [cfg.instance for cfg, _, _ in vehicles],
                                args.fault_seed, clock.now_s)
        try:
            host = VehicleHost(clock, load_airframe(args.params), vehicles, rates, faults)
        except BaseException:
            if faults is not None:
                faults.close()
            raise
    except (OptionError, *SETUP_ERRORS) as exc:
        print(f"sim-vehicle: error: {exc}", file=sys.stderr)
        return 2
    try:
        ready = {"event": "ready", "pid": os.getpid(), "vehicles": host.describe()}
        if faults is not None:
            ready["fault_port"] = faults.port
        print(json.dumps(ready), flush=True)
        host.run(lambda: stop.stop or orphan.done(host), args.run_for)
        if orphan.reason:
            _say(f"sim-vehicle: exiting: {orphan.reason}")
    finally:
        host.close()
        if faults is not None:
            faults.close()
        if args.stats_json is not None:
            report = {"loop": host.stats.summary(host.count), "vehicles": host.counters()}
            path = Path(str(args.stats_json).replace("{instance}", str(args.instance)))
            path.write_text(json.dumps(report, indent=1), encoding="utf-8")
    return 0


def fleet_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim-fleet", description="N simulated vehicles.")
    p.add_argument("--count", type=int, required=True, help="vehicles (instances F..F+N-1)")
    p.add_argument("--first-instance", type=int, default=0, help="F: the first instance")
    p.add_argument("--per-process", type=int, default=None,
                   help="vehicles per process, batched (default: about 2 processes per core)")
    p.add_argument("--layout", default="grid", help="grid, line or csv:PATH (north,east,down)")
    p.add_argument("--spacing", type=float, default=2.0, help="grid/line spacing [m]")
    _add_clock_args(p)
    _add_orphan_args(p)
    return p


def fleet_main(argv: list[str] | None = None) -> int:
    """Options after ``--`` are passed to every vehicle process (e.g. ``-- --gcs URL``)."""
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    args = fleet_parser().parse_args(argv)
    with _StopFlag() as stop:
        return _run_fleet(args, extra, stop)


def _run_fleet(args: argparse.Namespace, extra: list[str], stop: _StopFlag) -> int:
    try:
        homes = fleet_mod.layout(args.count, args.layout, args.spacing)
        per = args.per_process or fleet_mod.auto_per_process(args.count)
        clock = SimClock.from_options(args.epoch, args.speedup)
        plans = [fleet_mod.ProcessPlan(p.first_instance + args.first_instance, p.homes_ned_m)
                 for p in fleet_mod.plan(args.count, per, homes)]
        OrphanRule.from_options(args.exit_without_gcs, args.exit_without_gcs_max)
        run = fleet_mod.Fleet(plans, clock.epoch_monotonic_s, clock.speedup,
                              _orphan_args(args) + extra)
        run.start()
    except SETUP_ERRORS as exc:
        print(f"sim-fleet: error: {exc}", file=sys.stderr)
        return 2
    try:
        for vehicle in run.vehicles:
            print(json.dumps({"event": "ready", **vehicle}), flush=True)
        reported: set[int] = set()
        while not stop.stop:
            codes = [c.poll() for c in run.children]
            for child, code in zip(run.children, codes, strict=True):
                if code not in (None, 0) and child.pid not in reported:
                    # A vehicle process died (a crash, a kill): its vehicles are gone, as a
                    # real vehicle that lost power; the others fly on.
                    reported.add(child.pid)
                    _say(f"sim-fleet: vehicle process {child.pid} exited with code {code}; "
                         "the others go on")
            if all(c is not None for c in codes):
                if all(c == 0 for c in codes):  # each exited by itself (--run-for, orphaned)
                    _say("sim-fleet: every vehicle process exited by itself")
                    return 0
                return 1
            time.sleep(0.2)
        return 0
    finally:
        run.stop()


def _say(line: str) -> None:
    """One line to stderr, which may be the pipe of a ground station that is gone."""
    with contextlib.suppress(OSError):
        print(line, file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(vehicle_main())
