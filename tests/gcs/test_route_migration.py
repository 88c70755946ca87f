"""Route migration over real loopback sockets: a vehicle that was lost and comes back from
another address (a restarted process on a new port, or another link) is followed — commands,
setpoints and telemetry move to the new address — while a second source of the same sysid
that is not lost is refused (DuplicateSysid), before and after the move.

Peers are bare pymavlink on sockets (tests/gcs/link_testing.py); nothing of gcs.link speaks
for them.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from link_testing import RawPeer, run

from gcs.clock import SharedClock
from gcs.link import codec
from gcs.link.autopilots import PX4Profile
from gcs.link.frames import FrameOffsets
from gcs.link.mavlink_env import mavlink
from gcs.link.network import (
    DuplicateSysid,
    Network,
    NetworkConfig,
    VehicleBack,
    VehicleDiscovered,
    VehicleLost,
)
from gcs.link.telemetry import Telemetry
from gcs.model.trajectory import Setpoint

LOST_AFTER_S = 0.3
HOLD = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER
OFFBOARD = 6 << 16


async def until(predicate, timeout_s: float = 3.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise TimeoutError("condition not met")
        await asyncio.sleep(0.005)


def position(x: float, y: float, z: float):
    return mavlink.MAVLink_local_position_ned_message(0, x, y, z, 0, 0, 0)


def setpoint(x: float):
    return codec.encode_setpoint(Setpoint(0, np.array([x, 0, -1.0]), np.zeros(3), np.zeros(3)),
                                 1, 1, 0)


def setpoints_at(peer: RawPeer) -> list[float]:
    return [m.x for m in peer.drain() if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]


@pytest.mark.parametrize("other_link", [False, True], ids=["new-port", "other-link"])
def test_a_lost_vehicle_is_followed_to_its_new_address(other_link):
    async def scenario():
        net = Network(NetworkConfig(lost_after_s=LOST_AFTER_S))
        first = await net.add("udpin:127.0.0.1:0")
        second = await net.add("udpin:127.0.0.1:0") if other_link else first
        events: list = []
        net.on_event(events.append)
        tel = Telemetry(net, SharedClock(), FrameOffsets(), lambda s: PX4Profile())
        net.start()
        old, new = RawPeer(1), RawPeer(1)  # the same vehicle before and after a restart
        try:
            old.heartbeat(first.local_address, custom_mode=OFFBOARD)
            old.send(position(1.0, 2.0, -3.0), first.local_address)
            await until(lambda: tel.snapshot(1) is not None and tel.snapshot(1).has_position)
            assert net.route(1).address == ("127.0.0.1", old.port)

            # While the first is heard, a second source of sysid 1 is refused.
            new.heartbeat(second.local_address, custom_mode=HOLD)
            new.send(position(9.0, 9.0, -9.0), second.local_address)
            await until(lambda: any(isinstance(e, DuplicateSysid) for e in events))
            np.testing.assert_allclose(tel.snapshot(1).pos_ned_m, [1, 2, -3])
            net.send(setpoint(1.0), 1)
            await old.wait_for("SET_POSITION_TARGET_LOCAL_NED")
            await asyncio.sleep(0.05)
            assert setpoints_at(new) == []

            # The first goes silent: lost after LOST_AFTER_S; then the second is followed.
            await until(lambda: any(isinstance(e, VehicleLost) for e in events))
            new.heartbeat(second.local_address, custom_mode=HOLD)
            new.send(position(9.0, 9.0, -9.0), second.local_address)
            await until(lambda: any(isinstance(e, VehicleBack) for e in events))
            back = next(e for e in events if isinstance(e, VehicleBack))
            assert back.sysid == 1
            assert back.silence_s >= LOST_AFTER_S
            route = net.route(1)
            assert route.transport is second
            assert route.address == ("127.0.0.1", new.port)
            assert net.vehicles() == [1]
            assert sum(isinstance(e, VehicleDiscovered) for e in events) == 1
            await until(lambda: tel.snapshot(1).mode == "AUTO.LOITER")  # its HEARTBEAT counts
            np.testing.assert_allclose(tel.snapshot(1).pos_ned_m, [9, 9, -9])
            old.drain()
            net.send(setpoint(2.0), 1)
            await new.wait_for("SET_POSITION_TARGET_LOCAL_NED")
            assert [m.x for m in new.inbox if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"] \
                == [2.0]
            await asyncio.sleep(0.05)
            assert setpoints_at(old) == []

            # The old address speaks again while the new one is heard: refused, route kept.
            dups = sum(isinstance(e, DuplicateSysid) for e in events)
            old.heartbeat(first.local_address, custom_mode=OFFBOARD)
            old.send(position(1.0, 2.0, -3.0), first.local_address)
            await until(lambda: sum(isinstance(e, DuplicateSysid) for e in events) == dups + 1)
            assert net.route(1).address == ("127.0.0.1", new.port)
            await asyncio.sleep(0.05)
            np.testing.assert_allclose(tel.snapshot(1).pos_ned_m, [9, 9, -9])
            assert tel.snapshot(1).mode == "AUTO.LOITER"
        finally:
            old.close()
            new.close()
            await net.close()

    run(scenario())
