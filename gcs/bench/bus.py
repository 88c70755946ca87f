"""``gcs bench bus``: state fan-in of 100 vehicles × 30 Hz through the Zenoh swarm bus,
between two processes, against a raw UDP socket pair measured in the same run.

A publisher process (``multiprocessing`` *spawn*, never fork) plays the link: every 1/30 s it
stamps and publishes one :class:`VehicleState` per vehicle. This process plays a planning
worker: it subscribes to all states. Two transports, same bytes (:mod:`gcs.bus.wire`), same
pacing, same stamps:

- ``zenoh``: :class:`~gcs.bus.zenoh_bus.ZenohBus` peer ↔ peer over ``tcp/127.0.0.1``; the
  receive side is the bus itself (decode, key check, latest-value cache, callback);
- ``zenoh-batched``: the same bus, but the publisher sends each tick's 100 states as one
  :meth:`~gcs.bus.base.SwarmBus.publish_states` batch (one Zenoh sample per tick); the
  receiver still sees (and caches) single states;
- ``zenoh-raw``: the per-state publisher; the receiver is a bare ``zenoh`` session whose callback
  only decodes — the difference to ``zenoh`` is what our bus layer costs;
- ``udp``: one ``sendto`` per state on a bare UDP socket; the receiver thread decodes with
  the same :func:`gcs.bus.wire.decode`. That is the floor a bus on this machine could reach.

Figures: one-way latency (receive time − the state's ``t_s``, shared monotonic clock) p50 /
p99 / max over every state of the paced phase (this includes the wait behind the tick's
earlier states in a Python receiver), and of the first state of each tick alone (the
transport's own latency, nothing queued before it); receiver CPU per state (process CPU time of
this process over the phase / states received); then a burst of ``--burst`` states sent as
fast as possible (in ticks of ``--vehicles`` states): states/s received and the fraction
delivered. Ratios: zenoh / udp, zenoh / zenoh-raw, zenoh-batched / udp.
Also the wire codec (encode + decode of one state) against ``pickle`` of the same object.
"""

from __future__ import annotations

import argparse
import json
import pickle
import platform
import socket
import threading
import time
from dataclasses import dataclass, field
from multiprocessing import get_context
from multiprocessing.connection import Connection

import numpy as np

from gcs.bench.stats import MAX, percentiles
from gcs.bus import BusConfig, wire
from gcs.clock import SharedClock
from gcs.model.vehicle import LandedState, VehicleState

FLEET = "bench"
TRANSPORTS = ("zenoh", "zenoh-batched", "zenoh-raw", "udp")
SOURCE = "bench"
_WAIT_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, default=100)
    parser.add_argument("--rate-hz", type=float, default=30.0, help="states per vehicle per s")
    parser.add_argument("--seconds", type=float, default=3.0, help="paced phase per transport")
    parser.add_argument("--burst", type=int, default=20000, help="states in the burst phase")
    parser.add_argument("--port", type=int, default=17747,
                        help="first of 4 loopback ports (TCP and UDP)")
    parser.add_argument("--codec-repeats", type=int, default=20000,
                        help="encode+decode round trips timed for the codec figures")


def _state(vehicle_id: int, k: int, t_s: float) -> VehicleState:
    return VehicleState(vehicle_id, t_s, np.array([vehicle_id * 1.0, 0.01 * k, -10.0]),
                        np.array([0.0, 1.0, 0.0]), 0.5, armed=True, mode="OFFBOARD",
                        landed=LandedState.IN_AIR)


# ------------------------------------------------------------------------- publisher process
class _Sender:
    """Sends encoded states on one transport (in the publisher process)."""

    def __init__(self, transport: str, port: int, vehicles: int) -> None:
        self.transport = transport
        if transport != "udp":
            from gcs.bus.zenoh_bus import ZenohBus

            self.bus = ZenohBus(BusConfig(fleet=FLEET, connect=(f"tcp/127.0.0.1:{port}",),
                                          open_delay_s=0.05))
            keys = ([self.bus.keys.state_batch(SOURCE)] if transport == "zenoh-batched" else
                    [self.bus.keys.vehicle_state(v) for v in range(vehicles)])
            for key in keys:
                if not self.bus.wait_subscribed(key, _WAIT_S):
                    raise RuntimeError(f"no subscriber for {key} after {_WAIT_S} s")
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.address = ("127.0.0.1", port)

    def send(self, vehicles: list[int], k: int, clock: SharedClock) -> int:
        """Send the k-th state of each of ``vehicles``, each stamped just before it goes
        (a batch: just before the batch goes); returns how many states were sent."""
        if self.transport == "zenoh-batched":
            now = clock.now_s()
            self.bus.publish_states([_state(v, k, now) for v in vehicles], source=SOURCE)
        elif self.transport == "udp":
            for v in vehicles:
                self.sock.sendto(wire.encode_state(_state(v, k, clock.now_s())), self.address)
        else:
            for v in vehicles:
                self.bus.publish_state(_state(v, k, clock.now_s()))
        return len(vehicles)

    def close(self) -> None:
        if self.transport != "udp":
            self.bus.close()
        else:
            self.sock.close()


def _publisher(transport: str, port: int, epoch_s: float, vehicles: int, rate_hz: float,
               seconds: float, burst: int, conn: Connection) -> None:
    """Spawn target: paced phase, then burst phase, each on the parent's word."""
    clock = SharedClock(epoch_s)
    sender = _Sender(transport, port, vehicles)
    try:
        conn.send("ready")
        assert conn.recv() == "paced"
        sent, late = 0, 0
        t0 = time.monotonic()
        for tick in range(round(seconds * rate_hz)):
            due = t0 + tick / rate_hz
            pause = due - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            else:
                late += 1
            sent += sender.send(list(range(vehicles)), tick, clock)
        conn.send({"sent": sent, "late_ticks": late})
        assert conn.recv() == "burst"
        burst_sent = 0
        for k in range(max(burst // vehicles, 1)):
            burst_sent += sender.send(list(range(vehicles)), k, clock)
        conn.send({"sent": burst_sent})
        assert conn.recv() == "stop"
    finally:
        sender.close()


# -------------------------------------------------------------------------- receiving side
@dataclass
class _Inbox:
    clock: SharedClock
    latencies_s: list[float] = field(default_factory=list)
    arrivals_s: list[float] = field(default_factory=list)
    first_in_tick_s: list[float] = field(default_factory=list)  # vehicle 0: sent first

    def take(self, state: VehicleState) -> None:
        now = self.clock.now_s()
        self.latencies_s.append(now - state.t_s)
        self.arrivals_s.append(now)
        if state.vehicle_id == 0:
            self.first_in_tick_s.append(now - state.t_s)

    def reset(self) -> None:
        self.latencies_s, self.arrivals_s, self.first_in_tick_s = [], [], []


class _Receiver:
    """The subscribing side of one transport (this process)."""

    def __init__(self, transport: str, port: int, inbox: _Inbox) -> None:
        self.transport = transport
        self._stop = threading.Event()
        if transport in ("zenoh", "zenoh-batched"):
            from gcs.bus.zenoh_bus import ZenohBus

            self.bus = ZenohBus(BusConfig(fleet=FLEET, listen=(f"tcp/127.0.0.1:{port}",),
                                          open_delay_s=0.05))
            self.bus.subscribe_states(inbox.take)
        elif transport == "zenoh-raw":
            import zenoh

            from gcs.bus.keys import SwarmKeys, Topic
            from gcs.bus.zenoh_bus import zenoh_config

            self.session = zenoh.open(zenoh_config(BusConfig(
                fleet=FLEET, listen=(f"tcp/127.0.0.1:{port}",), open_delay_s=0.05)))
            self.session.declare_subscriber(
                SwarmKeys(FLEET).all_of(Topic.VEHICLE_STATE),
                zenoh.handlers.Callback(lambda sample: inbox.take(wire.decode(
                    sample.payload.to_bytes(), expect=wire.Kind.VEHICLE_STATE)),
                    indirect=False))
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            self.sock.bind(("127.0.0.1", port))
            self.sock.settimeout(0.1)
            self.thread = threading.Thread(target=self._udp_loop, args=(inbox,), daemon=True)
            self.thread.start()

    def _udp_loop(self, inbox: _Inbox) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(2048)
            except TimeoutError:
                continue
            inbox.take(wire.decode(data, expect=wire.Kind.VEHICLE_STATE))

    def close(self) -> None:
        if self.transport in ("zenoh", "zenoh-batched"):
            self.bus.close()
        elif self.transport == "zenoh-raw":
            self.session.close()
        else:
            self._stop.set()
            self.thread.join(timeout=2)
            self.sock.close()


def _settle(inbox: _Inbox, expected: int, timeout_s: float) -> None:
    """Wait until ``expected`` states arrived or nothing more comes for 0.3 s."""
    deadline = time.monotonic() + timeout_s
    seen, quiet_since = -1, time.monotonic()
    while len(inbox.latencies_s) < expected and time.monotonic() < deadline:
        if len(inbox.latencies_s) != seen:
            seen, quiet_since = len(inbox.latencies_s), time.monotonic()
        elif time.monotonic() - quiet_since > 0.3:
            return
        time.sleep(0.01)


def _run_transport(transport: str, args: argparse.Namespace, port: int) -> dict:
    ctx = get_context("spawn")  # Zenoh and fork() do not mix
    clock = SharedClock()
    inbox = _Inbox(clock)
    receiver = _Receiver(transport, port, inbox)
    parent, child_end = ctx.Pipe()
    child = ctx.Process(target=_publisher, args=(
        transport, port, clock.epoch_s, args.vehicles, args.rate_hz, args.seconds, args.burst,
        child_end))
    child.start()
    try:
        if not parent.poll(_WAIT_S) or parent.recv() != "ready":
            raise RuntimeError(f"{transport} publisher (pid {child.pid}) did not get ready")
        cpu0 = time.process_time()
        parent.send("paced")
        if not parent.poll(args.seconds + _WAIT_S):
            raise RuntimeError(f"{transport} publisher (pid {child.pid}) hung")
        paced = parent.recv()
        _settle(inbox, paced["sent"], 2.0)
        cpu_s = time.process_time() - cpu0
        lat_us = np.array(inbox.latencies_s) * 1e6
        first_us = np.array(inbox.first_in_tick_s) * 1e6
        received = len(lat_us)
        inbox.reset()
        parent.send("burst")
        if not parent.poll(_WAIT_S * 3):
            raise RuntimeError(f"{transport} publisher (pid {child.pid}) hung in the burst")
        burst = parent.recv()
        _settle(inbox, burst["sent"], 3.0)
        arrivals = np.array(inbox.arrivals_s)
        parent.send("stop")
        child.join(_WAIT_S)
    finally:
        if child.is_alive():
            child.kill()
            child.join(5)
        receiver.close()
    span = float(arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else float("nan")
    return {
        "paced": {
            "sent": paced["sent"], "received": received, "late_ticks": paced["late_ticks"],
            "latency_us": _percentiles(lat_us),
            "first_in_tick_latency_us": _percentiles(first_us),
            "receiver_cpu_us_per_state": 1e6 * cpu_s / max(received, 1),
        },
        "burst": {"sent": burst["sent"], "received": len(arrivals),
                  "delivered": len(arrivals) / burst["sent"],
                  "states_per_s": (len(arrivals) - 1) / span if span > 0 else float("nan")},
    }


def _percentiles(values_us: np.ndarray) -> dict:
    """Latencies in microseconds: p50, p99, max."""
    return percentiles(values_us, {"p50": 50, "p99": 99, "max": MAX})


def _codec(repeats: int = 20000) -> dict:
    state = _state(7, 3, 12.5)
    timings = {}
    for name, enc, dec in (("wire", wire.encode_state, wire.decode),
                           ("pickle", pickle.dumps, pickle.loads)):
        per, block = [], max(repeats // 5, 1)
        for _ in range(5):  # median of 5 blocks
            t0 = time.perf_counter()
            for _ in range(block):
                dec(enc(state))
            per.append((time.perf_counter() - t0) / block * 1e6)
        timings[name] = {"round_trip_us": float(np.median(per)), "bytes": len(enc(state))}
    timings["ratio_wire_over_pickle"] = (timings["wire"]["round_trip_us"]
                                         / timings["pickle"]["round_trip_us"])
    return timings


def run(args: argparse.Namespace) -> int:
    results = {t: _run_transport(t, args, args.port + k) for k, t in enumerate(TRANSPORTS)}
    z, u = results["zenoh"], results["udp"]
    ratios = {"over_udp": _ratios(z, u), "over_zenoh_raw": _ratios(z, results["zenoh-raw"]),
              "batched_over_udp": _ratios(results["zenoh-batched"], u)}
    print(json.dumps({
        "bench": "bus", "python": platform.python_version(), "machine": platform.machine(),
        "setup": {"vehicles": args.vehicles, "rate_hz": args.rate_hz, "seconds": args.seconds,
                  "burst": args.burst, "state_bytes": len(wire.encode_state(_state(1, 0, 0)))},
        **results, "ratio_zenoh": ratios,
        "codec": _codec(args.codec_repeats),
    }, indent=2))
    return 0


def _ratios(z: dict, u: dict) -> dict:
    return {
        "latency_p50": z["paced"]["latency_us"]["p50"] / u["paced"]["latency_us"]["p50"],
        "latency_p99": z["paced"]["latency_us"]["p99"] / u["paced"]["latency_us"]["p99"],
        "first_in_tick_latency_p50": (z["paced"]["first_in_tick_latency_us"]["p50"]
                                      / u["paced"]["first_in_tick_latency_us"]["p50"]),
        "first_in_tick_latency_p99": (z["paced"]["first_in_tick_latency_us"]["p99"]
                                      / u["paced"]["first_in_tick_latency_us"]["p99"]),
        "receiver_cpu": (z["paced"]["receiver_cpu_us_per_state"]
                         / u["paced"]["receiver_cpu_us_per_state"]),
        "burst_states_per_s": z["burst"]["states_per_s"] / u["burst"]["states_per_s"],
    }
