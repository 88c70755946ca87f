"""The deterministic test kit (gcs.testing): the autojump virtual loop, the in-memory
network and the scripted MAVLink peer. Oracles are plain lists of expected instants and
orders, computed here; nothing of the kit's own bookkeeping is trusted."""

import asyncio
import random
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.clock import SharedClock
from gcs.errors import UserError
from gcs.link import GroundLink, LinkConfig, NetworkConfig, RetryPolicy
from gcs.link.autopilots.base import CommandSpec
from gcs.link.mavlink_env import mavlink
from gcs.testing import (
    MemoryNetwork,
    MemoryPeer,
    VirtualDeadlockError,
    new_virtual_loop,
    random_loss,
    run,
    virtual_clock,
)

# ------------------------------------------------------------ the virtual loop


def test_a_1000_s_sleep_is_instant_and_reads_exactly_plus_1000():
    async def scenario():
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(1000)
        return t0, loop.time()

    wall0 = time.perf_counter()
    t0, t1 = run(scenario(), start_s=12.5)
    wall_s = time.perf_counter() - wall0
    assert (t0, t1) == (12.5, 1012.5)
    assert wall_s < 0.1  # measured 13 ms, a fresh loop included, at load average 6


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=30))
def test_timers_run_at_their_instant_in_time_order_fifo_when_equal(whens_ds):
    """Timers at random tenths of a second (many equal): each runs when the clock reads
    exactly its ``when``, in (when, scheduling order) order."""
    whens = [w / 10 for w in whens_ds]

    async def scenario():
        loop = asyncio.get_running_loop()
        ran = []
        for k, when in enumerate(whens):
            loop.call_at(when, lambda k=k: ran.append((loop.time(), k)))
        await asyncio.sleep(5.0)
        return ran

    ran = run(scenario())
    expected = sorted(((when, k) for k, when in enumerate(whens)))
    assert ran == expected


def test_fifo_among_twenty_timers_due_at_one_instant():
    async def scenario():
        loop = asyncio.get_running_loop()
        ran = []
        for k in range(20):
            loop.call_at(3.0, ran.append, k)
        await asyncio.sleep(4.0)
        return ran

    assert run(scenario()) == list(range(20))


def test_cancelled_call_later_never_runs_and_the_clock_skips_its_instant():
    async def scenario():
        loop = asyncio.get_running_loop()
        ran = []
        doomed = loop.call_later(5.0, ran.append, "cancelled")
        loop.call_later(10.0, lambda: ran.append(("kept", loop.time())))
        doomed.cancel()
        jumps0 = loop.jumps
        await asyncio.sleep(20.0)
        return ran, loop.jumps - jumps0

    ran, jumps = run(scenario())
    assert ran == [("kept", 10.0)]
    assert jumps == 2  # to 10 and to 20: never to the cancelled 5


def test_advance_makes_timers_run_late_and_refuses_going_back():
    async def scenario():
        loop = asyncio.get_running_loop()
        seen = []
        loop.call_later(0.1, lambda: seen.append(("timer", loop.time())))
        loop.call_soon(lambda: loop.advance(0.3))  # a callback that stalls the loop 0.3 s
        await asyncio.sleep(0.05)  # due at 0.05, runs at 0.3 too (after the stall)
        seen.append(("sleep", loop.time()))
        with pytest.raises(ValueError, match="forward"):
            loop.advance(-1.0)
        return seen

    assert run(scenario()) == [("timer", 0.3), ("sleep", 0.3)]


def test_wall_clock_stalls_do_not_move_virtual_time():
    """A callback that burns 50 ms of CPU (what a loaded machine does to every callback)
    leaves the virtual clock where it was: what a test sees does not depend on the load."""

    async def scenario():
        loop = asyncio.get_running_loop()
        seen = []

        def busy():
            wall0 = time.perf_counter()
            while time.perf_counter() - wall0 < 0.05:
                pass
            seen.append(loop.time())

        loop.call_at(1.0, busy)
        loop.call_at(1.0, lambda: seen.append(loop.time()))
        await asyncio.sleep(2.0)
        return seen, loop.time()

    assert run(scenario()) == ([1.0, 1.0], 2.0)


def test_a_deadlocked_scenario_fails_fast_in_virtual_time():
    async def forever():
        await asyncio.get_running_loop().create_future()

    wall0 = time.perf_counter()
    with pytest.raises(TimeoutError):
        run(forever(), timeout_s=600.0)  # 600 virtual seconds
    assert time.perf_counter() - wall0 < 0.5  # measured 5 ms (600 virtual s)

    loop = new_virtual_loop(idle_wall_s=0.05)  # no timer at all: nothing can ever wake it
    try:
        with pytest.raises(VirtualDeadlockError, match="no timer"):
            loop.run_until_complete(forever())
    finally:
        loop.close()


def test_virtual_clock_reads_the_loop_and_a_foreign_clock_is_refused_by_the_link():
    async def scenario():
        clock = virtual_clock(speedup=4.0)
        await asyncio.sleep(2.5)
        assert (clock.now_s(), clock.wall_s()) == (10.0, 2.5)
        link = GroundLink(LinkConfig(), SharedClock())  # reads time.monotonic, not the loop
        with pytest.raises(ValueError, match=r"time_source=loop\.time"):
            await link.start()
        await link.close()

    run(scenario())


# ------------------------------------------------------------ the in-memory network


class _Sink(asyncio.DatagramProtocol):
    def __init__(self):
        self.got = []

    def datagram_received(self, data, addr):
        self.got.append((asyncio.get_running_loop().time(), data, addr))


def test_datagrams_arrive_whole_in_order_after_the_latency():
    async def scenario():
        loop = asyncio.get_running_loop()
        net = MemoryNetwork(latency_s=0.25)
        a, b = _Sink(), _Sink()
        ea = net.bind(a, ("127.0.0.1", 0))
        eb = net.bind(b, ("127.0.0.1", 0))
        sent = []
        for k in range(50):
            payload = bytes([k]) * (1 + k * 7)  # up to 344 bytes, each whole
            ea.sendto(payload, eb.address)
            sent.append((loop.time() + 0.25, payload, ea.address))
            await asyncio.sleep(0.01 if k % 3 else 0.0)  # some sent at one instant
        await asyncio.sleep(1.0)
        return sent, b.got, a.got, (ea.address, eb.address)

    sent, got, other, addresses = run(scenario())
    assert got == sent  # same bytes, same order, each exactly 0.25 s after its send
    assert other == []
    assert addresses == (("127.0.0.1", 40000), ("127.0.0.1", 40001))  # ports in bind order


def test_loss_injection_drop_next_and_seeded_random_loss():
    async def scenario(seed):
        net = MemoryNetwork(loss=random_loss(0.3, seed))
        sink = _Sink()
        src = net.bind(_Sink(), ("127.0.0.1", 0))
        dst = net.bind(sink, ("127.0.0.1", 0))
        for k in range(400):
            src.sendto(k.to_bytes(2, "big"), dst.address)
        net.drop_next(2, where=lambda d: d.data[0] == 0xAA)
        for tag in (0xAA, 0xBB, 0xAA, 0xAA, 0xBB):
            net.loss = None
            src.sendto(bytes([tag]), dst.address)
        src.sendto(b"x", ("127.0.0.1", 9))  # nobody bound there: lost, logged
        await asyncio.sleep(0.1)
        return [data for _, data, _ in sink.got], net.log

    got, log = run(scenario(seed=7))
    draws = random.Random(7)  # an independent generator with the same seed
    kept = [k.to_bytes(2, "big") for k in range(400) if not draws.random() < 0.3]
    assert got[:-3] == kept
    assert got[-3:] == [b"\xbb", b"\xaa", b"\xbb"]  # the first two 0xAA were dropped
    assert log[-1].dropped
    assert log[-1].dst == ("127.0.0.1", 9)
    assert [d.dropped for d in log].count(True) == 400 - len(kept) + 2 + 1
    assert run(scenario(seed=7))[0] == got  # same seed, same losses
    assert run(scenario(seed=8))[0] != got


def test_bound_address_taken_is_a_user_error():
    async def scenario():
        net = MemoryNetwork()
        net.bind(_Sink(), ("127.0.0.1", 14550))
        with pytest.raises(UserError, match="14550 already in use"):
            net.bind(_Sink(), ("localhost", 14550))
        with pytest.raises(UserError, match="UDP only"):
            net.transport_factory("tcp:127.0.0.1:5760")

    run(scenario())


# ------------------------------------------------------------ a whole link, twice

ARM = CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


async def _flight_log(seed):
    """A ground link and two scripted vehicles on a lossy in-memory network: discovery,
    telemetry, a retried command, streaming, a vehicle going silent and coming back."""
    loop = asyncio.get_running_loop()
    memnet = MemoryNetwork(latency_s=0.003, loss=random_loss(0.1, seed))
    config = LinkConfig(connections=("udpin:127.0.0.1:14550",),
                        network=NetworkConfig(lost_after_s=1.0),
                        retry=RetryPolicy(attempts=6, timeout_s=0.1))
    link = GroundLink(config, virtual_clock(), memnet.transport_factory)
    events = []
    link.on_event(lambda e: events.append((loop.time(), repr(e))))
    await link.start()
    gcs = ("127.0.0.1", 14550)
    peers = [MemoryPeer(memnet, sysid) for sysid in (1, 2)]
    for peer in peers:
        peer.reply(lambda m: [mavlink.MAVLink_command_ack_message(m.command, 0, 0, 0, 255, 190)]
                   if m.get_type() == "COMMAND_LONG" else [])
        peer.every(0.2, lambda p=peer: (p.heartbeat(gcs), p.send(
            mavlink.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0), gcs)))
    await link.wait_for_vehicles(count=2, timeout_s=5)
    outcome = await link.fleet([1, 2]).arm()
    link.vehicle(1).set_point([1.0, 2.0, -4.0])
    link.stream.enable(1)
    await asyncio.sleep(0.5)
    peers[1].stop()
    await asyncio.sleep(2.0)
    peers[1].every(0.2, lambda: peers[1].heartbeat(gcs))
    await asyncio.sleep(0.5)
    await link.close()
    for peer in peers:
        peer.close()
    wire = [(d.seq, d.t_sent_s, d.src, d.dst, d.data, d.dropped) for d in memnet.log]
    return wire, events, {s: repr(o) for s, o in outcome.outcomes.items()}


def test_two_runs_of_a_lossy_scenario_give_identical_logs():
    first, second = run(_flight_log(3)), run(_flight_log(3))
    assert first == second
    wire, events, outcomes = first
    assert len(wire) > 100  # traffic,
    assert any(d[5] for d in wire)  # some of it lost
    kinds = [e.split("(")[0] for _, e in events]
    assert kinds.count("VehicleDiscovered") == 2
    assert kinds.count("VehicleLost") == 1
    assert kinds.count("VehicleBack") == 1
    assert all("CommandAccepted" in o for o in outcomes.values())
    assert run(_flight_log(4))[0] != wire  # another loss seed: another run


def test_ground_link_measures_liveness_on_its_clocks_source():
    """GroundLink hands the shared clock's time source to its network: on a virtual loop
    at speedup 4, a vehicle last heard at wall +1.0 s reads last_heard_s = 4.0 shared-clock
    seconds, and with lost_after 2.95 wall seconds it is lost at the first check after
    +3.95 s: the one at +4.0 s (checks every 0.1 s from 0)."""

    async def scenario():
        loop = asyncio.get_running_loop()
        memnet = MemoryNetwork()
        config = LinkConfig(connections=("udpin:127.0.0.1:14550",),
                            network=NetworkConfig(lost_after_s=2.95))
        link = GroundLink(config,
                          virtual_clock(speedup=4.0), memnet.transport_factory)
        lost_at = []
        link.on_event(lambda e: lost_at.append(loop.time()) if type(e).__name__ ==
                      "VehicleLost" else None)
        await link.start()
        peer = MemoryPeer(memnet, 1)
        loop.call_at(1.0, peer.heartbeat, ("127.0.0.1", 14550))
        await asyncio.sleep(2.5)
        snap = link.telemetry.snapshot(1)
        await asyncio.sleep(2.0)
        await link.close()
        peer.close()
        return snap.last_heard_s, lost_at

    last_heard_s, lost_at = run(scenario())
    assert last_heard_s == 4.0
    assert lost_at == [pytest.approx(4.0, abs=1e-12)]  # a running sum of 0.1s: a few ulps off
