"""Acked commands and parameters on the virtual clock, against scripted pymavlink peers on
the in-memory network (gcs.testing) that answer with a policy (drop, delay, reject):
retries at exact instants, exact retry counts, typed results, concurrency. The same client
over real loopback UDP is proven in test_link_integration*.py."""

import asyncio
import itertools
import struct

import pytest

from gcs.link.autopilots import PX4Profile
from gcs.link.autopilots.base import CommandSpec
from gcs.link.commands import (
    CommandClient,
    CommandRejected,
    CommandTimeout,
    MavResult,
    ParamRejected,
    RetryPolicy,
)
from gcs.link.mavlink_env import mavlink
from gcs.link.network import Network
from gcs.testing import MemoryNetwork, MemoryPeer, run, virtual_clock

FAST = RetryPolicy(attempts=3, timeout_s=0.1)
ARM = CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
GCS = ("127.0.0.1", 14550)
RETRY_ABS_S = 1e-12  # deadlines are now + timeout_s sums; this test's t0 + k·timeout_s rounds
# differently, by a few ulps (measured: at most 1.1e-16 s)


def ack(cmd, result, progress=0):
    return mavlink.MAVLink_command_ack_message(cmd.command, result, progress, 0, 255, 190)


async def setup(policies, retry=FAST):
    """A client on an in-memory network and one scripted peer per (sysid, policy): the peer
    answers each message it receives with ``policy(msg)`` (a list of replies), at once."""
    memnet = MemoryNetwork()
    net = Network(monotonic=virtual_clock().time_source,
                  transport_factory=memnet.transport_factory)
    await net.add(f"udpin:{GCS[0]}:{GCS[1]}")
    client = CommandClient(net, lambda s: PX4Profile(), retry)
    peers = []
    for sysid, policy in policies:
        peer = MemoryPeer(memnet, sysid)
        peer.reply(policy)
        peer.heartbeat(GCS)
        peers.append(peer)
    await asyncio.sleep(0.001)  # the heartbeats are delivered
    assert net.vehicles() == sorted(s for s, _ in policies)
    return net, client, peers


async def teardown(net, peers):
    for p in peers:
        p.close()
    await net.close()


def commands_of(peer):
    return [r for r in peer.inbox if r.msg.get_type() == "COMMAND_LONG"]


def test_retry_after_lost_commands_then_accepted_at_exact_instants():
    async def scenario():
        seen = []

        def policy(m):
            if m.get_type() != "COMMAND_LONG":
                return []
            seen.append(m.confirmation)
            return [ack(m, 0)] if len(seen) == 3 else []  # the first two "lost"

        net, client, (peer,) = await setup([(1, policy)])
        loop = asyncio.get_running_loop()
        try:
            t0 = loop.time()
            result = await client.command(1, ARM)
            assert result.attempts == 3
            assert seen == [0, 1, 2]  # confirmation counts retransmissions
            sent_s = [r.t_s for r in commands_of(peer)]
            assert sent_s == pytest.approx([t0, t0 + 0.1, t0 + 0.2], abs=RETRY_ABS_S)
            assert loop.time() == sent_s[-1]  # the ack came back at once
        finally:
            await teardown(net, [peer])

    run(scenario())


@pytest.mark.parametrize("result", [MavResult.DENIED, MavResult.TEMPORARILY_REJECTED,
                                    MavResult.UNSUPPORTED, MavResult.FAILED])
def test_rejection_is_typed_and_not_retried(result):
    async def scenario():
        def policy(m):
            return [ack(m, int(result))] if m.get_type() == "COMMAND_LONG" else []

        net, client, (peer,) = await setup([(2, policy)])
        loop = asyncio.get_running_loop()
        try:
            t0 = loop.time()
            with pytest.raises(CommandRejected) as info:
                await client.command(2, ARM)
            assert info.value.result is result
            assert info.value.command == ARM.command
            await asyncio.sleep(1.0)  # long past every retry deadline
            assert len(commands_of(peer)) == 1
            assert commands_of(peer)[0].t_s == t0
        finally:
            await teardown(net, [peer])

    run(scenario())


def test_in_progress_then_accepted_and_acks_for_others_ignored():
    async def scenario():
        def policy(m):
            if m.get_type() != "COMMAND_LONG":
                return []
            return [
                # Addressed to another ground station (sysid 42): must not count.
                mavlink.MAVLink_command_ack_message(m.command, 0, 0, 0, 42, 190),
                # Another command's ack: must not count.
                mavlink.MAVLink_command_ack_message(511, 0, 0, 0, 255, 190),
                ack(m, int(MavResult.IN_PROGRESS), 50),
            ]

        net, client, (peer,) = await setup([(3, policy)], RetryPolicy(3, 0.15))
        try:
            task = asyncio.create_task(client.command(3, ARM))
            (first,) = await peer.wait_for("COMMAND_LONG")
            for _ in range(8):  # the vehicle keeps reporting progress, beyond two timeouts
                await asyncio.sleep(0.1)
                peer.send(ack(first.msg, int(MavResult.IN_PROGRESS), 60), GCS)
            await asyncio.sleep(0.1)  # 0.8 s in: 0.1 s after the last IN_PROGRESS, < 0.15
            assert not task.done()
            assert len(commands_of(peer)) == 1  # IN_PROGRESS: no resend
            peer.send(ack(first.msg, 0), GCS)
            result = await task
            assert result.attempts == 1
        finally:
            await teardown(net, [peer])

    run(scenario())


def test_in_progress_then_silence_resends_one_timeout_after_the_last_progress():
    async def scenario():
        def policy(m):
            if m.get_type() != "COMMAND_LONG":
                return []
            return [ack(m, int(MavResult.IN_PROGRESS), 10)] if m.confirmation == 0 else []

        net, client, (peer,) = await setup([(3, policy)], RetryPolicy(2, 0.15))
        loop = asyncio.get_running_loop()
        try:
            t0 = loop.time()
            with pytest.raises(CommandTimeout) as info:
                await client.command(3, ARM)
            sent_s = [r.t_s for r in commands_of(peer)]
            # progress at t0 moves the deadline to t0 + 0.15; the resend then waits 0.15.
            assert sent_s == pytest.approx([t0, t0 + 0.15], abs=RETRY_ABS_S)
            assert info.value.attempts == 2
            assert info.value.waited_s == pytest.approx(0.30, abs=RETRY_ABS_S)
        finally:
            await teardown(net, [peer])

    run(scenario())


def test_dead_vehicle_times_out_after_exactly_all_attempts():
    async def scenario():
        net, client, _ = await setup([])
        loop = asyncio.get_running_loop()
        try:
            t0 = loop.time()
            with pytest.raises(CommandTimeout) as info:
                await client.command(77, ARM)
            assert info.value.attempts == 3
            assert loop.time() - t0 == pytest.approx(0.3, abs=RETRY_ABS_S)  # 3 × 0.1 s
            assert info.value.waited_s == pytest.approx(0.3, abs=RETRY_ABS_S)
        finally:
            await teardown(net, [])

    run(scenario())


def test_many_vehicles_concurrently_each_gets_its_own_ack():
    async def scenario():
        def make_policy(k):
            def policy(m):
                if m.get_type() != "COMMAND_LONG":
                    return []
                assert m.target_system == 10 + k
                return [ack(m, 0 if k % 2 == 0 else int(MavResult.DENIED))]
            return policy

        net, client, peers = await setup([(10 + k, make_policy(k)) for k in range(6)],
                                         RetryPolicy(3, 0.3))
        try:
            outcomes = await asyncio.gather(*(client.command(p.sysid, ARM)
                                              for p in peers), return_exceptions=True)
            for k, outcome in enumerate(outcomes):
                if k % 2 == 0:
                    assert outcome.sysid == 10 + k
                else:
                    assert isinstance(outcome, CommandRejected)
                    assert outcome.sysid == 10 + k
            assert all(len(commands_of(p)) == 1 for p in peers)
        finally:
            await teardown(net, peers)

    run(scenario())


class ParamPeer:
    """Parameter store of a raw peer: PX4-style bytewise INT32 and REAL32 values."""

    def __init__(self, clamp=None):
        self.values = {"COM_OBL_RC_ACT": (0, mavlink.MAV_PARAM_TYPE_INT32),
                       "COM_OF_LOSS_T": (1.0, mavlink.MAV_PARAM_TYPE_REAL32)}
        self.clamp = clamp or {}

    def wire(self, name):
        value, ptype = self.values[name]
        if ptype == mavlink.MAV_PARAM_TYPE_INT32:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return value

    def reply(self, name):
        return mavlink.MAVLink_param_value_message(name.encode(), self.wire(name),
                                                   self.values[name][1], 2, 0)

    def __call__(self, m):
        kind = m.get_type()
        if kind == "PARAM_REQUEST_READ":
            return [self.reply(m.param_id)]
        if kind == "PARAM_SET":
            name = m.param_id
            ptype = self.values[name][1]
            if ptype == mavlink.MAV_PARAM_TYPE_INT32:
                value = struct.unpack("<i", struct.pack("<f", m.param_value))[0]
            else:
                value = m.param_value
            self.values[name] = (min(value, self.clamp.get(name, value)), ptype)
            return [self.reply(name)]
        return []


def test_param_read_and_set_confirmed_by_param_value():
    async def scenario():
        store = ParamPeer(clamp={"COM_OF_LOSS_T": 5.0})
        net, client, (peer,) = await setup([(4, store)])
        try:
            read = await client.param_read(4, "COM_OF_LOSS_T")
            assert (read.value, read.param_type) == (1.0, mavlink.MAV_PARAM_TYPE_REAL32)
            # INT32 set without a type: read first, then bytewise-encoded set.
            done = await client.param_set(4, "COM_OBL_RC_ACT", 5)
            assert done.value == 5
            assert store.values["COM_OBL_RC_ACT"] == (5, mavlink.MAV_PARAM_TYPE_INT32)
            negative = await client.param_set(4, "COM_OBL_RC_ACT", -1)  # a NaN bit pattern
            assert negative.value == -1
            assert store.values["COM_OBL_RC_ACT"][0] == -1
            with pytest.raises(ParamRejected) as info:
                await client.param_set(4, "COM_OF_LOSS_T", 9.0)
            assert info.value.actual == 5.0
        finally:
            await teardown(net, [peer])

    run(scenario())


def test_param_read_of_silent_vehicle_times_out():
    async def scenario():
        net, client, (peer,) = await setup([(5, lambda m: [])])
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        try:
            with pytest.raises(CommandTimeout, match="PARAM_REQUEST_READ COM_OF_LOSS_T"):
                await client.param_read(5, "COM_OF_LOSS_T")
            sent_s = [r.t_s for r in peer.of_type("PARAM_REQUEST_READ")]
            assert sent_s == pytest.approx([t0, t0 + 0.1, t0 + 0.2], abs=RETRY_ABS_S)
            assert loop.time() - t0 == pytest.approx(0.3, abs=RETRY_ABS_S)
        finally:
            await teardown(net, [peer])

    run(scenario())


# ------------------------------------------------------------ offboard switch
@pytest.mark.parametrize(("answers", "switches", "raises"), [
    ([MavResult.TEMPORARILY_REJECTED] * 2 + [MavResult.ACCEPTED], 3, None),
    ([MavResult.TEMPORARILY_REJECTED] * 9, 4, MavResult.TEMPORARILY_REJECTED),
    ([MavResult.DENIED, MavResult.ACCEPTED], 1, MavResult.DENIED),
])
def test_offboard_switch_is_retried_only_while_temporarily_rejected(answers, switches, raises):
    """PX4 answers TEMPORARILY_REJECTED to OFFBOARD while its last setpoint is stale: the
    switch is tried again (up to 4 times) with the stream running in between; a DENIED (or
    the last temporary rejection) raises CommandRejected with that result."""
    from gcs.link import GroundLink, LinkConfig

    async def scenario():
        memnet = MemoryNetwork()
        link = GroundLink(LinkConfig(connections=(f"udpin:{GCS[0]}:{GCS[1]}",), retry=FAST),
                          virtual_clock(), memnet.transport_factory)
        await link.start()
        loop = asyncio.get_running_loop()
        peer = MemoryPeer(memnet, 1)
        seen, switched_s = [], []

        def policy(msg):
            if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                seen.append(len(peer.of_type("SET_POSITION_TARGET_LOCAL_NED")))
                switched_s.append(loop.time())
                return [ack(msg, answers[len(seen) - 1].value)]
            return []

        peer.reply(policy)
        peer.every(0.05, lambda: (peer.heartbeat(GCS), peer.send(
            mavlink.MAVLink_local_position_ned_message(0, 1, 2, -3, 0, 0, 0), GCS)))
        try:
            await link.wait_for_vehicles(sysids=[1], timeout_s=5)
            await asyncio.sleep(0.001)  # the first position is delivered
            assert link.telemetry.snapshot(1).has_position
            t_enable = loop.time()
            if raises is None:
                await link.vehicle(1).start_offboard()
            else:
                with pytest.raises(CommandRejected) as info:
                    await link.vehicle(1).start_offboard()
                assert info.value.result is raises
        finally:
            await link.close()
            peer.close()
        assert len(seen) == switches
        assert seen[0] >= 1  # a setpoint before the first switch
        assert all(b > a for a, b in itertools.pairwise(seen))  # streamed between attempts
        # 1.5 stream periods after enabling, then 3 periods after each temporary rejection
        want_s = [t_enable + 0.075 + 0.15 * k for k in range(switches)]
        assert switched_s == pytest.approx(want_s, abs=RETRY_ABS_S)

    run(scenario())
