"""The Bridge's cross-thread path: worker trajectories arrive on Zenoh's thread while the
link's setpoint stream holds the vehicle; the re-install of the guided reference must happen
on the link's event loop, and only for the vehicle's current guided reference.

Real parts: two Zenoh sessions on loopback (the worker publishes, the bridge subscribes), a
GroundLink on a UDP port and a bare pymavlink peer as the vehicle (tests/gcs/link_testing.py).
"""

from __future__ import annotations

import asyncio
import threading

import numpy as np
from bus_testing import open_listening_bus
from link_testing import RawPeer, run

from gcs.bus import VehicleTrajectory
from gcs.bus.config import BusConfig
from gcs.bus.zenoh_bus import ZenohBus
from gcs.link import GroundLink, LinkConfig
from gcs.link.mavlink_env import mavlink
from gcs.model.trajectory import Trajectory
from gcs.workers.bridge import Bridge

HOVER = np.array([0.0, 0.0, -2.0])
GOAL = np.array([3.0, 0.0, -2.0])


async def until(predicate, timeout_s: float = 5.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise TimeoutError("condition not met")
        await asyncio.sleep(0.01)


def test_reinstall_runs_on_the_loop_and_only_for_the_current_reference():
    sub, where = open_listening_bus(
        lambda listen: BusConfig(fleet="bt", listen=(listen,), open_delay_s=0.05))
    pub = ZenohBus(BusConfig(fleet="bt", connect=(where,), open_delay_s=0.05))

    async def scenario():
        assert pub.wait_connected(5.0)
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",)))
        await link.start()
        peer = RawPeer(1)
        to = link.network.transports[0].local_address
        loop_thread = threading.get_ident()

        async def telemetry():
            while True:
                peer.heartbeat(to, custom_mode=6 << 16)
                peer.send(mavlink.MAVLink_local_position_ned_message(0, *HOVER, 0, 0, 0), to)
                await asyncio.sleep(0.05)

        task = asyncio.create_task(telemetry())
        installs: list[tuple[object, int]] = []  # (reference, thread) of every set_reference
        arrivals: list[int] = []  # the thread each trajectory arrived on

        class SpyBridge(Bridge):
            def _on_trajectory(self, message):
                arrivals.append(threading.get_ident())
                super()._on_trajectory(message)

        bridge = SpyBridge(link, sub, [1])
        real_set = link.stream.set_reference

        def spy_set(sysid, reference):
            installs.append((reference, threading.get_ident()))
            real_set(sysid, reference)

        link.stream.set_reference = spy_set
        try:
            await until(lambda: link.telemetry.snapshot(1) is not None
                        and link.telemetry.snapshot(1).has_position)
            bridge.start()
            link.stream.enable(1)
            now = link.clock.now_s()
            bridge.guide({1: Trajectory.hold(now - 10.0, HOVER, 1.0)})  # a plan that ended
            first = bridge.guided[1]
            await until(lambda: link.stream.is_holding(1))
            installs.clear()

            # A worker publishes fresh trajectories; the fleet leaves the plan after the
            # hold-off (1 s) and the vehicle is sent the worker's points.
            def sent_goal() -> bool:
                return any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                           and abs(m.x - GOAL[0]) < 1e-3 for m in peer.drain())

            for _ in range(80):
                pub.publish_trajectory(1, Trajectory.hold(link.clock.now_s(), GOAL, 2.0))
                await asyncio.sleep(0.05)
                if sent_goal():
                    break
            else:
                raise AssertionError("the worker's trajectory was never flown")
            assert arrivals
            assert all(t != loop_thread for t in arrivals)
            assert installs, "no re-install while the stream held the vehicle"
            assert all(ref is first and t == loop_thread for ref, t in installs)

            # A trajectory for the old reference whose re-install is queued while the loop is
            # busy; before it runs, the mission installs a new guided reference.
            bridge.guide({1: Trajectory.hold(link.clock.now_s() - 10.0, HOVER, 1.0)})
            second = bridge.guided[1]
            await until(lambda: link.stream.is_holding(1))
            bridge.guided[1] = first  # the old one is current when the message arrives ...
            msg = VehicleTrajectory(1, Trajectory.hold(link.clock.now_s(), GOAL, 2.0))
            worker = threading.Thread(target=bridge._on_trajectory, args=(msg,))
            worker.start()
            worker.join()  # the loop is blocked: the re-install is queued, not run
            bridge.guided[1] = second  # ... and replaced before the loop runs the re-install
            installs.clear()
            await asyncio.sleep(0.2)
            assert [ref for ref, _ in installs] == []  # neither the stale one nor a repeat
            assert link.stream.is_holding(1)

            # After release, trajectories are neither counted nor installed.
            bridge.release()
            received = bridge.received
            pub.publish_trajectory(1, Trajectory.hold(link.clock.now_s(), GOAL, 2.0))
            await asyncio.sleep(0.3)
            assert bridge.received == received
            assert installs == []
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await bridge.stop()
            await link.close()
            peer.close()

    try:
        run(scenario(), timeout_s=30)
    finally:
        pub.close()
        sub.close()
