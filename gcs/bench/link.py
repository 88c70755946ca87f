"""``gcs bench link``: one ground station, 100 vehicles, 20 Hz setpoints out, 30 Hz
LOCAL_POSITION_NED in. Two runs: ``sim`` — the vehicles are sim-vehicle processes (sim-fleet,
batched 25 per process; SET_MESSAGE_INTERVAL asks for 30 Hz position); ``emulated`` — one
bare-socket process plays the 100 vehicles (HEARTBEAT + 30 Hz position each), so the ground
station gets the full inbound load even when the machine cannot simulate 100 vehicles in real
time (on a loaded 2-core machine the sim run delivers a few Hz per vehicle: see
``position_in_hz_per_vehicle`` and ``targets.fleet_delivered_30hz``).

Measured over a window of ``--seconds`` (after a warm-up), in one run:

- the ground station's CPU: process CPU time (user + system, ``getrusage``) / wall time of
  this process, which runs nothing but the link's event loop during the window;
- setpoint timing: the stream's tick lateness (each sub-tick's wake time − its absolute
  deadline; the stream sends each period in ``stream.sub_ticks`` staggered sub-ticks, one phase
  slot of the fleet each), and per probe vehicle the interval between consecutive setpoints,
  |Δt − 50 ms|, both as sent (``interval_jitter_ms``, send stamps) and as received at the
  vehicle end (``arrival_jitter_ms``, receive stamps), p50/p99; the peer:
  the same lateness of a bare ``time.sleep`` loop (the raw sender below) in the same run,
  which shows what the machine's scheduler alone costs;
- one-way setpoint latency, send stamp → receive stamp at the vehicle end: two probe vehicles
  (a bare-socket process of their own, :mod:`gcs.bench.link_peers`) are streamed to like the
  100 others: probe A (JSON key ``first_in_tick``) is the first vehicle of phase slot 0, probe
  B (``last_in_tick``) the last of its own slot (slot 1 with 10 sub-ticks: the keys keep their
  names, "tick" now meaning the probe's sub-tick; ``probes`` in the JSON says which slot and
  place); the send stamp is taken just before the link's ``sendto``. The peer: pymavlink's own
  ``udpout`` connection sending the same message from its own process at 20 Hz, 0.2 ms after
  each slot-0 sub-tick starts (inside that sub-tick's burst of traffic), received by the same
  probe code in a receiver process of its own (sharing the probes' receiver let whichever
  datagram came first pay for waking it, which made the ratio depend on arrival order).
  Ratios ours/raw at p50 and p99. ``tick_start_to_receive_last_us``: from the start
  of probe B's sub-tick to its receive.

Every process started here is stopped by its PID (the fleet through
:class:`~gcs.runtime.supervisor.SimSupervisor`).
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gcs.bench.stats import P50_P99, OnEmpty, percentiles
from gcs.clock import SharedClock
from gcs.errors import UserError
from gcs.link import GroundLink, LinkConfig, sitl_api_url
from gcs.link.mavlink_env import mavlink
from gcs.runtime.supervisor import FleetLaunch, SimSupervisor

SETPOINT_ID = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
PROBE_SYSIDS = (250, 251)  # A: first of phase slot 0; B: last of its slot (enabled last)
RAW_OFFSET_S = 0.0002  # the raw peer sends this long after each slot-0 sub-tick starts
QUIET = (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_VFR_HUD,
         mavlink.MAVLINK_MSG_ID_ALTITUDE, mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
         mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (the only format)")
    parser.add_argument("--vehicles", type=int, default=100)
    parser.add_argument("--per-process", type=int, default=25)
    parser.add_argument("--first-instance", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=30.0, help="measurement window")
    parser.add_argument("--warmup", type=float, default=4.0)
    parser.add_argument("--rate", type=float, default=20.0, help="setpoint rate [Hz]")
    parser.add_argument("--sub-ticks", type=int, default=10,
                        help="staggered phase slots per stream period (1: one burst per tick)")
    parser.add_argument("--no-serve-on-read", action="store_true",
                        help="serve send deadlines from the timer only, not also before each "
                             "inbound datagram is parsed (an A/B of that rule)")
    parser.add_argument("--sim-nice", type=int, default=0, metavar="N",
                        help="run the simulated vehicles at nice N (sim-vehicle --nice): they "
                             "stand in for separate hardware and should not preempt the ground "
                             "station; 0 = same priority")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--gc-freeze", action="store_true",
                        help="gc.collect() + gc.freeze() before the window (an experiment: how "
                             "much of the jitter is the garbage collector's)")
    parser.add_argument("--modes", default="sim,emulated",
                        help="sim (sim-vehicle processes) and/or emulated (bare-socket "
                             "vehicles played by one emulator process)")


def _pcts(values, scale: float = 1.0) -> dict[str, float]:
    """p50, p99 (of the samples times ``scale``, rounded to 4 places) and n; {"n": 0} if none."""
    return percentiles(np.asarray(values, float) * scale, P50_P99, ndigits=4, count_key="n",
                       on_empty=OnEmpty.COUNT_ONLY)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def match_latencies(sent: list[tuple[int, int]], received: list[tuple[int, int]]) -> list[int]:
    """One-way latencies [ns]: each send (seq, t) with the next receive of the same seq
    (both in order; a send without its receive within 8 datagrams counts as lost)."""
    out, j = [], 0
    for seq, t_send in sent:
        while j < len(received) and received[j][1] < t_send:
            j += 1  # received before this send: not its datagram
        for k in range(j, min(j + 8, len(received))):
            if received[k][0] == seq:
                out.append(received[k][1] - t_send)
                j = k + 1
                break
    return out


class _SendStamps:
    """Wraps one transport's ``send_to``: (seq, t_ns) of every setpoint it sends."""

    def __init__(self, transport) -> None:
        self.stamps: list[tuple[int, int]] = []
        self._send = transport.send_to
        transport.send_to = self

    def __call__(self, buf: bytes, address) -> None:
        if buf[0] == 0xFD and int.from_bytes(buf[7:10], "little") == SETPOINT_ID:
            self.stamps.append((buf[4], time.monotonic_ns()))
        self._send(buf, address)


def _spawn_peer(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "gcs.bench.link_peers", *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen | None) -> None:
    if proc is None:
        return
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


async def _bench(args: argparse.Namespace, tmp: Path, mode: str) -> dict:
    """One run. ``mode`` "sim": the vehicles are sim-vehicle processes (sim-fleet);
    "emulated": the probe process plays them with bare sockets (HEARTBEAT + 30 Hz
    LOCAL_POSITION_NED each), which delivers the full inbound load however busy the machine."""
    n, first = args.vehicles, args.first_instance
    ids = [first + k + 1 for k in range(n)]
    urls = tuple(sitl_api_url(first + k) for k in range(n))
    clock = SharedClock()
    link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0", "udpin:127.0.0.1:0", *urls),
                                 stream_rate_hz=args.rate, stream_sub_ticks=args.sub_ticks,
                                 stream_serve_on_read=not args.no_serve_on_read),
                      clock)
    spawn = np.array([[2.0 * (k // 10), 2.0 * (k % 10), 0.0] for k in range(n)])
    # The vehicles stand on the ground: their physics is not what is measured, so it runs at
    # 250/125 Hz to leave CPU for the ground station on a small machine.
    sim_args = ("--mavlink-mode", "normal", "--physics-hz", "250", "--control-hz", "125",
                "--tick-hz", "30")
    if args.sim_nice:
        sim_args += ("--nice", str(args.sim_nice))
    sup = None
    if mode == "sim":
        sup = SimSupervisor(FleetLaunch(n, first, spawn, args.per_process, extra_args=sim_args),
                            clock)
    probe = raw_probe = raw = emulator = None
    raw_port = _free_udp_port()
    window_s = args.seconds
    try:
        await link.start()
        probe_ports = [t.local_address[1] for t in link.network.transports[:2]]
        stamps = [_SendStamps(t) for t in link.network.transports[:2]]
        probe_args = ["probe", "--out", str(tmp / "probe.json"),
                      "--seconds", str(window_s + args.warmup + 120)]
        for sysid, port in zip(PROBE_SYSIDS, probe_ports, strict=True):
            probe_args += ["--sysid", str(sysid), "--gcs-port", str(port)]
        probe = _spawn_peer(*probe_args)
        raw_probe = _spawn_peer("probe", "--raw-port", str(raw_port), "--out",
                                str(tmp / "raw_probe.json"),
                                "--seconds", str(window_s + args.warmup + 120))
        if sup is None:  # emulated: another process plays the fleet on the per-vehicle ports
            emu_args = ["emulate", "--seconds", str(window_s + args.warmup + 120)]
            for sysid, t in zip(ids, link.network.transports[2:], strict=True):
                emu_args += ["--sysid", str(sysid), "--gcs-port", str(t.local_address[1])]
            emulator = _spawn_peer(*emu_args)
        t_start = time.monotonic()
        if sup is not None:
            await sup.start_async(60.0)
        await link.wait_for_vehicles(sysids=[*PROBE_SYSIDS, *ids], timeout_s=60)
        startup_s = time.monotonic() - t_start
        fleet = link.fleet(ids)
        failed = 0
        if sup is not None:  # the emulated vehicles already send 30 Hz and nothing else
            rates = await fleet.run(lambda v: v.set_message_interval(
                mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0))
            failed = len(rates.failed)
            for msg_id in QUIET:
                await fleet.run(lambda v, m=msg_id: v.set_message_interval(m, 0))
        stream = link.stream
        order = [PROBE_SYSIDS[0], *ids, PROBE_SYSIDS[1]]
        for s in order:
            snap = link.telemetry.snapshot(s)
            if snap is not None and snap.has_position:
                stream.set_point(s, snap.pos_ned_m)
            stream.enable(s)
        probes = {}
        for key, sysid in zip(("first_in_tick", "last_in_tick"), PROBE_SYSIDS, strict=True):
            slot = stream.slot_of(sysid)
            members = [v for v in order if stream.slot_of(v) == slot]
            probes[key] = {"sysid": sysid, "slot": slot, "place": members.index(sysid) + 1,
                           "of": len(members)}
        ticks: list[int] = []  # starts of slot-0 sub-ticks (the period grid), ns
        probe_b_ticks: list[int] = []  # starts of probe B's sub-tick, ns
        slot_b = stream.slot_of(PROBE_SYSIDS[1])
        tick_slot = stream.tick_slot

        def stamped_tick_slot(slot: int, t_s: float | None = None) -> None:
            now_ns = time.monotonic_ns()
            if slot == 0:
                ticks.append(now_ns)
            if slot == slot_b:
                probe_b_ticks.append(now_ns)
            tick_slot(slot, t_s)

        stream.tick_slot = stamped_tick_slot
        await asyncio.sleep(args.warmup)

        positions = [0]
        vehicle_ids = set(ids)

        def count_position(route, sample) -> None:
            if route.sysid in vehicle_ids:
                positions[0] += 1

        link.network.subscribe(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, count_position)
        if args.gc_freeze:  # move everything allocated so far out of the collector's sight
            gc.collect()
            gc.freeze()
        lateness_from = len(stream.stats.lateness_s)
        early_from = stream.stats.served_early
        sent_from = stream.stats.sent
        stamp_from = [len(s.stamps) for s in stamps]
        # The raw peer sends RAW_OFFSET_S after each slot-0 sub-tick starts: inside that
        # sub-tick's burst of setpoints, so both paths meet the same contention.
        period_ns = 1e9 / args.rate
        phase_s = float(np.median(np.asarray(ticks[-40:], float) % period_ns)) / 1e9
        raw = _spawn_peer("raw", "--raw-port", str(raw_port), "--rate", str(args.rate),
                          "--seconds", str(window_s), "--out", str(tmp / "raw.json"),
                          "--phase-s", repr(phase_s + RAW_OFFSET_S))
        ru0, w0, w0_ns = resource.getrusage(resource.RUSAGE_SELF), time.monotonic(), \
            time.monotonic_ns()
        await asyncio.sleep(window_s)
        ru1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        wall = w1 - w0
        cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        lateness = list(stream.stats.lateness_s)[lateness_from:] \
            if len(stream.stats.lateness_s) < stream.stats.lateness_s.maxlen else \
            list(stream.stats.lateness_s)[-int(window_s * args.rate * stream.sub_ticks):]
        sent = stream.stats.sent - sent_from
        served_early = stream.stats.served_early - early_from
        positions_in = positions[0]
        window_ticks = [t for t in probe_b_ticks if t >= w0_ns]
        await asyncio.to_thread(raw.wait, 30)
    finally:
        await link.close()
        if sup is not None:
            await asyncio.to_thread(sup.stop)
        _stop(raw)
        _stop(probe)
        _stop(raw_probe)
        _stop(emulator)
    received = json.loads((tmp / "probe.json").read_text())["received"]
    received.update(json.loads((tmp / "raw_probe.json").read_text())["received"])
    raw_sent = json.loads((tmp / "raw.json").read_text())

    def recv(name: str) -> list[tuple[int, int]]:
        return [(seq, t) for seq, mid, t in received[name] if mid == SETPOINT_ID]

    ours = {}
    for label, sysid, st, k in (("first_in_tick", PROBE_SYSIDS[0], stamps[0], 0),
                                ("last_in_tick", PROBE_SYSIDS[1], stamps[1], 1)):
        window = st.stamps[stamp_from[k]:]
        got = recv(f"vehicle{sysid}")
        lat = match_latencies(window, got)
        period_ms = 1000.0 / args.rate
        intervals = np.diff([t for _, t in window]) / 1e6  # between sends (ground station)
        arrivals = np.diff([t for _, t in got if window and t >= window[0][1]]) / 1e6
        ours[label] = {"latency_us": _pcts(lat, 1e-3), "lost": len(window) - len(lat),
                       "interval_jitter_ms": _pcts(np.abs(intervals - period_ms)),
                       "arrival_jitter_ms": _pcts(np.abs(arrivals - period_ms))}
    last_recv = recv(f"vehicle{PROBE_SYSIDS[1]}")
    tick_to_recv = _tick_to_receive(window_ticks, last_recv)
    raw_lat = match_latencies([(s, t) for s, t, _ in raw_sent], recv("raw"))
    raw_pcts = _pcts(raw_lat, 1e-3)
    first_lat = ours["first_in_tick"]["latency_us"]
    last_lat = ours["last_in_tick"]["latency_us"]
    late_ms = _pcts(lateness, 1e3)
    report = {
        "vehicles": n,
        "mode": mode,
        "gc_freeze": bool(args.gc_freeze),
        "per_process": args.per_process,
        "window_s": round(wall, 3),
        "startup_s": round(startup_s, 2),
        "rate_commands_failed": failed,
        "gcs_cpu_fraction": round(cpu / wall, 4),
        "setpoints_out_hz_per_vehicle": round(sent / wall / (n + 2), 2),
        "position_in_hz_per_vehicle": round(positions_in / wall / n, 2),
        "sub_ticks": stream.sub_ticks,
        "serve_on_read": not args.no_serve_on_read,
        "sim_nice": args.sim_nice if mode == "sim" else None,
        "sub_ticks_served_on_read": served_early,
        "probes": probes,
        "tick_lateness_ms": late_ms,
        "raw_timer_lateness_ms": _pcts([late for _, _, late in raw_sent], 1e3),
        "ours": ours,
        "tick_start_to_receive_last_us": _pcts(tick_to_recv, 1e-3),
        "raw_pymavlink": {"latency_us": raw_pcts, "lost": len(raw_sent) - len(raw_lat)},
        "latency_ratio_first_vs_raw": _ratios(first_lat, raw_pcts),
        "latency_ratio_last_vs_raw": _ratios(last_lat, raw_pcts),
    }
    report["targets"] = {
        "gcs_under_one_core": report["gcs_cpu_fraction"] < 1.0,
        "tick_jitter_p99_under_5ms": late_ms.get("p99", 1e9) < 5.0,
        "latency_p50_within_2x_raw": report["latency_ratio_first_vs_raw"].get("p50", 1e9) <= 2,
        # Not a ground-station figure: whether the simulated fleet kept up (30 Hz in); when it
        # did not (a loaded machine), the CPU figure is for a lighter inbound load.
        "fleet_delivered_30hz": report["position_in_hz_per_vehicle"] >= 27.0,
    }
    return report


def _ratios(ours: dict, raw: dict) -> dict[str, float]:
    if not ours.get("n") or not raw.get("n"):
        return {}
    return {q: round(ours[q] / raw[q], 3) for q in ("p50", "p99")}


def _tick_to_receive(ticks_ns: list[int], received: list[tuple[int, int]]) -> list[int]:
    """For each receive, the time since the latest tick start before it."""
    t = np.asarray(ticks_ns, np.int64)
    out = []
    for _, r in received:
        k = int(np.searchsorted(t, r)) - 1
        if 0 <= k < len(t) and r - t[k] < 50_000_000:
            out.append(r - int(t[k]))
    return out


def run(args: argparse.Namespace) -> int:
    report: dict = {"bench": "link", "cpu_count": os.cpu_count()}
    if args.sub_ticks < 1:
        raise UserError(f"--sub-ticks {args.sub_ticks}: expected an integer ≥ 1")
    if not 0 <= args.sim_nice <= 19:
        raise UserError(f"--sim-nice {args.sim_nice}: expected 0..19")
    for mode in args.modes.split(","):
        if mode not in ("sim", "emulated"):
            raise UserError(f"--modes {args.modes!r}: expected sim and/or emulated")
        with tempfile.TemporaryDirectory(prefix="gcs-bench-link-") as tmp:
            report[mode] = asyncio.run(_bench(args, Path(tmp), mode))
        report[mode]["load_avg_1m"] = round(os.getloadavg()[0], 2)
    text = json.dumps(report, indent=2)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0
