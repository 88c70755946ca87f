"""Acked commands and parameters over loopback UDP against raw pymavlink peers that answer
with a scripted policy (drop, delay, reject): retries, typed results, concurrency."""

import asyncio
import itertools
import struct

import pytest
from link_testing import RawPeer, run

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

FAST = RetryPolicy(attempts=3, timeout_s=0.1)
ARM = CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


async def responder(peer: RawPeer, to, policy):
    """Answer every message the peer receives with ``policy(msg)`` (a list of replies)."""
    while True:
        for msg in peer.drain():
            for reply in policy(msg):
                peer.send(reply, to)
        await asyncio.sleep(0.002)


def ack(cmd, result, progress=0):
    return mavlink.MAVLink_command_ack_message(cmd.command, result, progress, 0, 255, 190)


async def setup(peers_policies, retry=FAST):
    net = Network()
    transport = await net.add("udpin:127.0.0.1:0")
    client = CommandClient(net, lambda s: PX4Profile(), retry)
    tasks = []
    for peer, policy in peers_policies:
        peer.heartbeat(transport.local_address)
        tasks.append(asyncio.create_task(responder(peer, transport.local_address, policy)))
    while len(net.vehicles()) < len(peers_policies):
        await asyncio.sleep(0.005)
    return net, client, tasks


async def teardown(net, tasks, peers):
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    for p in peers:
        p.close()
    await net.close()


def commands_of(peer):
    return [m for m in peer.inbox if m.get_type() == "COMMAND_LONG"]


def test_retry_after_lost_commands_then_accepted():
    async def scenario():
        peer = RawPeer(1)
        seen = []

        def policy(m):
            if m.get_type() != "COMMAND_LONG":
                return []
            seen.append(m.confirmation)
            return [ack(m, 0)] if len(seen) == 3 else []  # the first two "lost"

        net, client, tasks = await setup([(peer, policy)])
        try:
            result = await client.command(1, ARM)
            assert result.attempts == 3
            assert seen == [0, 1, 2]  # confirmation counts retransmissions
        finally:
            await teardown(net, tasks, [peer])

    run(scenario())


@pytest.mark.parametrize("result", [MavResult.DENIED, MavResult.TEMPORARILY_REJECTED,
                                    MavResult.UNSUPPORTED, MavResult.FAILED])
def test_rejection_is_typed_and_not_retried(result):
    async def scenario():
        peer = RawPeer(2)

        def policy(m):
            return [ack(m, int(result))] if m.get_type() == "COMMAND_LONG" else []

        net, client, tasks = await setup([(peer, policy)])
        try:
            with pytest.raises(CommandRejected) as info:
                await client.command(2, ARM)
            assert info.value.result is result
            assert info.value.command == ARM.command
            assert len(commands_of(peer)) == 1
        finally:
            await teardown(net, tasks, [peer])

    run(scenario())


def test_in_progress_then_accepted_and_acks_for_others_ignored():
    async def scenario():
        peer = RawPeer(3)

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

        net, client, tasks = await setup([(peer, policy)], RetryPolicy(3, 0.15))
        try:
            task = asyncio.create_task(client.command(3, ARM))
            await peer.wait_for("COMMAND_LONG")
            for _ in range(8):  # the vehicle keeps reporting progress, beyond two timeouts
                await asyncio.sleep(0.05)
                peer.send(ack(commands_of(peer)[0], int(MavResult.IN_PROGRESS), 60),
                          net.transports[0].local_address)
            assert not task.done()
            assert len(commands_of(peer)) == 1  # IN_PROGRESS: no resend
            peer.send(ack(commands_of(peer)[0], 0), net.transports[0].local_address)
            result = await task
            assert result.attempts == 1
        finally:
            await teardown(net, tasks, [peer])

    run(scenario())


def test_dead_vehicle_times_out_after_all_attempts():
    async def scenario():
        net, client, tasks = await setup([])
        try:
            loop = asyncio.get_running_loop()
            t0 = loop.time()
            with pytest.raises(CommandTimeout) as info:
                await client.command(77, ARM)
            assert info.value.attempts == 3
            assert 0.3 <= loop.time() - t0 < 1.0
        finally:
            await teardown(net, tasks, [])

    run(scenario())


def test_many_vehicles_concurrently_each_gets_its_own_ack():
    async def scenario():
        peers = [RawPeer(10 + k) for k in range(6)]

        def make_policy(k):
            def policy(m):
                if m.get_type() != "COMMAND_LONG":
                    return []
                assert m.target_system == 10 + k
                return [ack(m, 0 if k % 2 == 0 else int(MavResult.DENIED))]
            return policy

        net, client, tasks = await setup([(p, make_policy(k)) for k, p in enumerate(peers)],
                                         RetryPolicy(3, 0.3))
        try:
            outcomes = await asyncio.gather(*(client.command(p.mav.srcSystem, ARM)
                                              for p in peers), return_exceptions=True)
            for k, outcome in enumerate(outcomes):
                if k % 2 == 0:
                    assert outcome.sysid == 10 + k
                else:
                    assert isinstance(outcome, CommandRejected)
                    assert outcome.sysid == 10 + k
            assert all(len(commands_of(p)) == 1 for p in peers)
        finally:
            await teardown(net, tasks, peers)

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
        peer, store = RawPeer(4), ParamPeer(clamp={"COM_OF_LOSS_T": 5.0})
        net, client, tasks = await setup([(peer, store)])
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
            await teardown(net, tasks, [peer])

    run(scenario())


def test_param_read_of_silent_vehicle_times_out():
    async def scenario():
        peer = RawPeer(5)
        net, client, tasks = await setup([(peer, lambda m: [])])
        try:
            with pytest.raises(CommandTimeout, match="PARAM_REQUEST_READ COM_OF_LOSS_T"):
                await client.param_read(5, "COM_OF_LOSS_T")
            assert len([m for m in peer.inbox if m.get_type() == "PARAM_REQUEST_READ"]) == 3
        finally:
            await teardown(net, tasks, [peer])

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
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",), retry=FAST))
        await link.start()
        peer = RawPeer(1)
        to = link.network.transports[0].local_address
        seen = []

        def policy(msg):
            if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                seen.append(sum(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                                for m in peer.inbox))
                return [ack(msg, answers[len(seen) - 1].value)]
            return []

        async def telemetry():
            while True:
                peer.heartbeat(to)
                peer.send(mavlink.MAVLink_local_position_ned_message(0, 1, 2, -3, 0, 0, 0), to)
                await asyncio.sleep(0.05)

        tasks = [asyncio.create_task(responder(peer, to, policy)),
                 asyncio.create_task(telemetry())]
        try:
            await link.wait_for_vehicles(sysids=[1], timeout_s=5)
            for _ in range(100):
                if link.telemetry.snapshot(1) is not None and \
                        link.telemetry.snapshot(1).has_position:
                    break
                await asyncio.sleep(0.01)
            if raises is None:
                await link.vehicle(1).start_offboard()
            else:
                with pytest.raises(CommandRejected) as info:
                    await link.vehicle(1).start_offboard()
                assert info.value.result is raises
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await link.close()
            peer.close()
        assert len(seen) == switches
        assert seen[0] >= 1  # a setpoint before the first switch
        assert all(b > a for a, b in itertools.pairwise(seen))  # streamed between attempts

    run(scenario())
