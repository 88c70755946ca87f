"""`gcs bench fleet`: real-time capacity of simulated fleets, one process per vehicle vs batched.

For each fleet size N the same run measures two layouts of real sim-vehicle processes on
loopback: N single-vehicle processes (the peer) and ``--processes`` processes of K = ceil(N / P)
vehicles each (one batched VehicleBank per process). Every vehicle is armed and taken off by
COMMAND_LONGs, streams PX4 onboard-rate telemetry (``--mavlink-mode``) to one sink socket that
this benchmark drains, and runs for ``--seconds`` of wall time at speedup 1. With ``--gcs-rates``
the sink then sends every vehicle the SET_MESSAGE_INTERVALs the ground station's preflight sends
(``gcs.link.preflight.DEFAULT_NEEDS``; the other streams keep their PX4 defaults). Each
process reports (``--stats-json``): ticks, late ticks (a tick starting more than half a period
after its deadline), how far the bank was behind the clock at each tick, skipped simulated
time, and its CPU time.

Reported per layout: late-tick fraction, lateness p50/p99, behind p50/p99, CPU per vehicle
(% of one core), total cores used, telemetry datagrams received per second; CPU per vehicle
per *simulated* second (robust to a loaded machine: a starved process skips simulated time)
and the vehicles per core that projects to; and the ratio batched / per-process of CPU per
vehicle at equal N. The machine's load average is reported: other work on the cores makes the
real-time figures pessimistic, so the 1-minute load average is recorded before and after
each layout. A layout is *real time* when no simulated
time was skipped and the bank was behind by less than 3 ticks at the 99th percentile. JSON out.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import selectors
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs.errors import UserError
from gcs.link.preflight import DEFAULT_NEEDS
from sim_vehicle.autopilot.mav import Codec, mavlink

START_TIMEOUT_S = 60.0
# The fleet epoch is set this far ahead, so every process has imported and bound its sockets
# before t = 0 and all of them run the same wall-time window (a process waits for the epoch
# before it builds its bank and prints its ready line).
START_BASE_S = 2.0
START_PER_PROCESS_S = 0.6


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    parser.add_argument("--sizes", default="4,8,16,32",
                        help="fleet sizes N to measure, comma separated (default 4,8,16,32)")
    parser.add_argument("--processes", type=int, default=2,
                        help="processes of the batched layout (default 2, one per core here)")
    parser.add_argument("--seconds", type=float, default=6.0,
                        help="wall time each layout runs [s] (default 6)")
    parser.add_argument("--max-single", type=int, default=32,
                        help="skip the one-process-per-vehicle layout above this N (default 32)")
    parser.add_argument("--mavlink-mode", choices=("onboard", "normal"), default="onboard",
                        help="telemetry rates of the vehicles (default onboard, PX4's API link)")
    parser.add_argument("--tick-hz", type=float, default=100.0,
                        help="vehicles' autopilot loop rate (default 100)")
    parser.add_argument("--physics-hz", type=float, default=500.0,
                        help="vehicles' physics rate, simulated time (default 500)")
    parser.add_argument("--gcs-rates", action="store_true",
                        help="set the stream rates the ground station's preflight requests")


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise UserError(f"--sizes {text!r}: expected integers like 4,8,16") from exc
    if not sizes or min(sizes) < 1:
        raise UserError(f"--sizes {text!r}: every size must be >= 1")
    return sizes


class _Sink:
    """One UDP socket that receives every vehicle's telemetry and sends the commands."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.codec = Codec(255, 190)
        self.bytes = 0
        self.datagrams = 0

    def drain(self, seconds: float) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.sock, selectors.EVENT_READ)
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            if not sel.select(min(left, 0.1)):
                continue
            for _ in range(10_000):
                try:
                    data = self.sock.recv(65535)
                except BlockingIOError:
                    break
                self.bytes += len(data)
                self.datagrams += 1
        sel.close()

    def command(self, port: int, sysid: int, command: int, *params: float) -> None:
        values = [*params] + [0.0] * (7 - len(params))
        msg = self.codec.mav.command_long_encode(sysid, 1, command, 0, *values)
        self.sock.sendto(self.codec.pack(msg), ("127.0.0.1", port))

    def close(self) -> None:
        self.sock.close()


def _start(first: int, count: int, sink: _Sink, seconds: float, stats: Path,
           epoch: float, extra: list[str]) -> subprocess.Popen:
    args = [sys.executable, "-m", "sim_vehicle.cli", "--instance", str(first), "--count",
            str(count), "--epoch", repr(epoch), "--run-for", str(seconds), "--stats-json",
            str(stats), *extra]
    for k in range(count):
        n = first + k
        args += ["--bind-port", "0", "--peer-port", str(sink.port),
                 "--home-ned", f"{3.0 * (n // 10)},{3.0 * (n % 10)},0"]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run_layout(vehicles: int, per_process: int, seconds: float, workdir: Path,
                extra: list[str], gcs_rates: bool) -> dict:
    load_before = os.getloadavg()[0]
    sink = _Sink()
    procs: list[subprocess.Popen] = []
    stats_files: list[Path] = []
    try:
        epoch = time.monotonic() + START_BASE_S + START_PER_PROCESS_S * math.ceil(
            vehicles / per_process)
        for first in range(0, vehicles, per_process):
            stats = workdir / f"n{vehicles}-k{per_process}-{first}.json"
            stats_files.append(stats)
            procs.append(_start(first, min(per_process, vehicles - first), sink, seconds,
                                stats, epoch, extra))
        deadline = epoch + START_TIMEOUT_S
        ready_after_epoch_s = 0.0
        for proc in procs:
            line = proc.stdout.readline() if time.monotonic() < deadline else ""
            if not line:
                raise UserError(f"sim-vehicle process {proc.pid} did not start: "
                                f"{proc.stderr.read().strip()[-300:]}")
            ready_after_epoch_s = max(ready_after_epoch_s, time.monotonic() - epoch)
            for v in json.loads(line)["vehicles"]:
                port = int(v["bind"].rsplit(":", 1)[1])
                sink.command(port, v["sysid"], mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                sink.command(port, v["sysid"], mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0,
                             math.nan, math.nan, math.nan, math.nan)
                for need in DEFAULT_NEEDS if gcs_rates else ():
                    sink.command(port, v["sysid"], mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                 need.msg_id, 1e6 / need.rate_hz)
        t0 = time.monotonic()
        sink.drain(seconds + 1.0)
        received_s = time.monotonic() - t0
        for proc in procs:
            proc.wait(30)
        reports = [json.loads(f.read_text())["loop"] for f in stats_files]
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
                proc.wait(10)
            proc.stdout.close()
            proc.stderr.close()
        sink.close()
    out = _aggregate(vehicles, per_process, reports, sink, received_s)
    out["load_avg_1min_before_after"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    # Above ~1 s some processes started late, so the layout did not run as one window.
    out["last_ready_after_epoch_s"] = round(ready_after_epoch_s, 2)
    return out


def _aggregate(vehicles: int, per_process: int, reports: list[dict], sink: _Sink,
               received_s: float) -> dict:
    ticks = sum(r["ticks"] for r in reports)
    late = sum(r["late_ticks"] for r in reports)
    cpu = sum(r["cpu_s"] for r in reports)
    wall = max(r["wall_s"] for r in reports)
    behind_p99 = max(r["behind_p99_s"] for r in reports)
    skipped = sum(r["skipped_sim_s"] for r in reports)
    # Simulated vehicle-seconds actually computed (speedup 1): a starved process skips time,
    # so CPU per simulated second is what a vehicle needs, not what it was given.
    simulated = sum(r["vehicles"] * (r["wall_s"] - r["skipped_sim_s"]) for r in reports)
    need = cpu / max(simulated, 1e-9)
    return {
        "vehicles": vehicles,
        "per_process": per_process,
        "processes": len(reports),
        "late_tick_fraction": round(late / max(1, ticks), 4),
        "lateness_p50_ms": round(1e3 * max(r["lateness_p50_s"] for r in reports), 2),
        "lateness_p99_ms": round(1e3 * max(r["lateness_p99_s"] for r in reports), 2),
        "behind_p50_ms": round(1e3 * max(r["behind_p50_s"] for r in reports), 2),
        "behind_p99_ms": round(1e3 * behind_p99, 2),
        "skipped_sim_s": round(skipped, 3),
        "cpu_cores": round(cpu / wall, 3),
        "cpu_per_vehicle_pct": round(100.0 * cpu / wall / vehicles, 2),
        "cpu_per_vehicle_per_sim_s_pct": round(100.0 * need, 2),
        "projected_vehicles_per_core": round(1.0 / need, 1),
        "telemetry_datagrams_per_s": round(sink.datagrams / received_s),
        "telemetry_kbytes_per_s": round(sink.bytes / received_s / 1e3, 1),
    }


def run(args: argparse.Namespace) -> int:
    sizes = _sizes(args.sizes)
    if args.processes < 1:
        raise UserError(f"--processes {args.processes}: must be >= 1")
    if not (math.isfinite(args.seconds) and args.seconds >= 1.0):
        raise UserError(f"--seconds {args.seconds!r}: must be >= 1")
    if not (math.isfinite(args.tick_hz) and args.tick_hz > 0):
        raise UserError(f"--tick-hz {args.tick_hz!r}: must be > 0")
    if not (math.isfinite(args.physics_hz) and args.physics_hz >= args.tick_hz):
        raise UserError(f"--physics-hz {args.physics_hz!r}: must be >= --tick-hz")
    extra = ["--mavlink-mode", args.mavlink_mode, "--tick-hz", repr(args.tick_hz),
             "--physics-hz", repr(args.physics_hz),
             "--control-hz", repr(min(250.0, args.physics_hz))]
    trials = []
    ratios = []
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        for n in sizes:
            batched = _run_layout(n, math.ceil(n / args.processes), args.seconds, Path(tmp),
                                  extra, args.gcs_rates)
            batched["layout"] = "batched"
            trials.append(batched)
            if n > args.max_single:
                continue
            single = _run_layout(n, 1, args.seconds, Path(tmp), extra, args.gcs_rates)
            single["layout"] = "process_per_vehicle"
            trials.append(single)
            ratios.append({
                "vehicles": n,
                "cpu_per_sim_s_batched_over_single": round(
                    batched["cpu_per_vehicle_per_sim_s_pct"]
                    / max(single["cpu_per_vehicle_per_sim_s_pct"], 1e-9), 3),
                "cpu_per_vehicle_batched_over_single": round(
                    batched["cpu_per_vehicle_pct"] / max(single["cpu_per_vehicle_pct"], 1e-9),
                    3),
                "late_tick_fraction_batched": batched["late_tick_fraction"],
                "late_tick_fraction_single": single["late_tick_fraction"],
            })
    tick_s = 1.0 / args.tick_hz
    for t in trials:
        t["real_time"] = t["skipped_sim_s"] == 0.0 and t["behind_p99_ms"] < 3e3 * tick_s
    capacity = {layout: max([t["vehicles"] for t in trials
                             if t["layout"] == layout and t["real_time"]], default=0)
                for layout in ("batched", "process_per_vehicle")}
    report = {
        "benchmark": "fleet",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "load_avg_1min": round(os.getloadavg()[0], 2)},
        "seconds_per_layout": args.seconds,
        "batched_processes": args.processes,
        "telemetry": (f"PX4 {args.mavlink_mode} rates"
                      + (" with the ground station's preflight rates " + ", ".join(
                          f"{n.name} {n.rate_hz:g} Hz" for n in DEFAULT_NEEDS)
                         if args.gcs_rates else "")
                      + f", tick {args.tick_hz:g} Hz, physics {args.physics_hz:g} Hz"),
        "trials": trials,
        "ratios": ratios,
        "real_time_capacity_measured": capacity,
        "note": "capacity = largest measured N that ran in real time; the sizes tried bound it",
    }
    print(json.dumps(report, indent=1))
    return 0
