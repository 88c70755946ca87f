"""The link against real ``sim-vehicle`` processes on loopback (each a separate process,
stopped by PID): discovery, concurrent arm + takeoff, offboard flight with the stream, land,
disarm; a dead sysid times out; a shared port keeps setpoints apart; own-origin frames;
lost and back; the tlog parses back with pymavlink. Budget: < 60 s on 2 cores."""

import asyncio
import json

import numpy as np
import pytest
from link_testing import LOSS_REPORTED_WITHIN_S, LOST_AFTER_S, SimProcess, run

from gcs.clock import SharedClock
from gcs.link import (
    CommandRejected,
    CommandTimeout,
    FrameMode,
    GroundLink,
    LinkConfig,
    MavResult,
    VehicleBack,
    VehicleLost,
)
from gcs.link.codec import MSG_ID_LOCAL_POSITION_NED
from gcs.link.mavlink_env import mavutil
from gcs.link.samples import GeodeticPosition
from gcs.model.vehicle import LandedState
from gcs.model.world import Bounds

pytestmark = pytest.mark.integration


@pytest.fixture
def sims():
    """Every SimProcess a test starts; the finaliser stops them all by PID, whatever happened."""
    started: list[SimProcess] = []
    yield started
    for sim in started:
        sim.stop()

FENCE = Bounds([-15, -15, -8], [15, 15, 0.5])
ORIGIN = GeodeticPosition(47.397742, 8.545594, 488.0)
ORIGIN_ARG = "47.397742,8.545594,488.0"


def near(target, tol_m):
    return lambda s: s.has_position and np.linalg.norm(s.pos_ned_m - target[s.sysid]) < tol_m


async def fly_out_and_back(link, ids, homes, height_m=2.0):
    """Arm, take off to ``height_m``, fly offboard to 1 m north, 0.5 m east of home at 3 m
    height, land, disarm."""
    fleet = link.fleet(ids)
    (await fleet.arm()).raise_first()
    (await fleet.takeoff(height_m)).raise_first()
    climbed = await fleet.wait_for(
        lambda s: s.pos_ned_m[2] < -(height_m - 0.2) and abs(s.vel_ned_m_s[2]) < 0.3, 15,
        "climbed")
    climbed.raise_first()
    targets = {s: np.asarray(homes[s], float) + np.array([1.0, 0.5, -3.0]) for s in ids}
    for s in ids:
        link.vehicle(s).set_point(targets[s])
    (await fleet.start_offboard()).raise_first()
    (await fleet.wait_for(near(targets, 0.15), 20, "at target")).raise_first()
    assert {link.telemetry.snapshot(s).mode for s in ids} == {"OFFBOARD"}
    (await fleet.land()).raise_first()
    (await fleet.wait_for(lambda s: s.landed is LandedState.ON_GROUND, 25, "landed")
     ).raise_first()
    for s in ids:
        link.stream.disable(s)
    (await fleet.disarm()).raise_first()
    (await fleet.wait_for(lambda s: not s.armed, 5, "disarmed")).raise_first()
    return targets


def test_per_vehicle_links_fly_concurrently_and_tlog_shows_every_vehicle(tmp_path, sims):
    tlog = tmp_path / "fleet.tlog"
    homes = {1: (0, 0, 0), 2: (0, 2, 0), 3: (2, 0, 0), 4: (2, 2, 0)}

    async def scenario():
        clock = SharedClock()
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",) * 4, tlog_path=tlog,
                                     geofence=FENCE), clock)
        await link.start()
        try:
            for k, transport in enumerate(link.network.transports):
                home = ",".join(str(v) for v in homes[k + 1])
                sims.append(SimProcess(k, transport.local_address[1], "--home-ned", home,
                                       epoch=clock.epoch_s))
            ids = await link.wait_for_vehicles(count=4, timeout_s=10)
            assert ids == [1, 2, 3, 4]
            links = {link.network.route(s).transport for s in ids}
            assert len(links) == 4  # each vehicle on its own link
            assert {link.profile(s).name for s in ids} == {"px4"}
            await fly_out_and_back(link, ids, homes)
            with pytest.raises(CommandTimeout):
                await link.vehicle(99).arm()
            assert link.stream.stats.refused == 0
        finally:
            await link.close()
            for sim in sims:
                sim.stop()

    run(scenario(), timeout_s=75)
    reader = mavutil.mavlink_connection(str(tlog))
    positions = {s: [] for s in homes}
    setpoints = 0
    while (m := reader.recv_match()) is not None:
        if m.get_type() == "LOCAL_POSITION_NED":
            positions[m.get_srcSystem()].append((m.x, m.y, m.z))
        elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            setpoints += 1
    for sysid, home in homes.items():
        track = np.array(positions[sysid])
        assert len(track) > 20, sysid  # 30 Hz when the machine is idle; far fewer under load
        assert track[:, 2].min() < -2.8  # the offboard leg at 3 m is in the log
        # The leg's target in the tlog: the wait above ended within 0.15 m of it; measured
        # ≤ 0.017 m (|dN| + |dE|, 3 runs, 2026-12-18); bar ~3x that.
        assert np.abs(track[:, :2] - np.add(home[:2], [1.0, 0.5])).sum(axis=1).min() < 0.05
        # The first sample is the spawn point before anything moved (float32 on the wire):
        # measured 0.0 m.
        np.testing.assert_allclose(track[0, :2], home[:2], atol=1e-3)
    assert setpoints > 50


def test_shared_port_own_origin_frames_and_setpoints_reach_only_their_vehicle(tmp_path, sims):
    # Vehicle 1 booted at fleet (0, 3, 0) with its own local origin there; vehicle 2 at (0, 0, 0).
    homes = {1: (0, 3, 0), 2: (0, 0, 0)}

    async def scenario():
        clock = SharedClock()
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",), geofence=FENCE,
                                     frame_mode=FrameMode.FROM_HOME, fleet_origin=ORIGIN), clock)
        await link.start()
        port = link.network.transports[0].local_address[1]
        try:
            for k in (0, 1):
                home = ",".join(str(v) for v in homes[k + 1])
                sims.append(SimProcess(k, port, "--home-ned", home, "--own-origin",
                                       "--origin", ORIGIN_ARG, "--stats-json",
                                       str(tmp_path / f"v{k + 1}.json"), epoch=clock.epoch_s))
            ids = await link.wait_for_vehicles(count=2, timeout_s=10)
            assert link.network.route(1).transport is link.network.route(2).transport
            await link.vehicle(1).wait_for(
                lambda s: s.has_position and link.frames.offset(1) is not None, 5, "offset")
            np.testing.assert_allclose(link.frames.offset(1), [0, 3, 0], atol=0.05)
            snap = link.telemetry.snapshot(1)
            np.testing.assert_allclose(snap.pos_own_ned_m, [0, 0, 0], atol=0.05)
            np.testing.assert_allclose(snap.pos_ned_m, [0, 3, 0], atol=0.05)
            targets = await fly_out_and_back(link, [1], homes)
            assert ids == [1, 2]
            np.testing.assert_allclose(targets[1], [1, 3.5, -3], atol=1e-9)  # fleet frame
        finally:
            await link.close()
            for sim in sims:
                sim.stop()

    run(scenario(), timeout_s=60)
    v1 = json.loads((tmp_path / "v1.json").read_text())["vehicles"][0]
    v2 = json.loads((tmp_path / "v2.json").read_text())["vehicles"][0]
    assert sum(v1["setpoints"].values()) > 50
    assert v2["setpoints"] == {}  # not one of vehicle 1's setpoints reached vehicle 2
    assert v2["ignored_other_system"] == 0  # nor its commands
    assert v1["ignored_other_system"] == 0


def test_killed_vehicle_reported_lost_and_back_after_restart(sims):
    async def scenario():
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",)))
        await link.start()
        port = link.network.transports[0].local_address[1]
        sims.append(SimProcess(5, port))
        events = []
        link.on_event(events.append)
        loop = asyncio.get_running_loop()
        try:
            await link.wait_for_vehicles(sysids=[6], timeout_s=10)
            sims[0].kill()
            killed_at = loop.time()
            while not any(isinstance(e, VehicleLost) for e in events):
                assert loop.time() - killed_at <= LOSS_REPORTED_WITHIN_S, "loss not reported"
                await asyncio.sleep(0.02)
            lost = next(e for e in events if isinstance(e, VehicleLost))
            assert LOST_AFTER_S <= lost.silence_s <= LOSS_REPORTED_WITHIN_S
            sims.append(await asyncio.to_thread(SimProcess, 5, port))  # restarted: new port
            while not any(isinstance(e, VehicleBack) for e in events):
                assert loop.time() - killed_at < 10.0, "return not reported"
                await asyncio.sleep(0.02)
            # Commands follow the vehicle to its new address.
            vehicle = link.vehicle(6)
            value = await vehicle.param_read("COM_OF_LOSS_T")
            assert value.value == pytest.approx(1.0)
            assert (await vehicle.param_set("COM_OF_LOSS_T", 2.0)).value == pytest.approx(2.0)
            assert (await vehicle.param_read("COM_OF_LOSS_T")).value == pytest.approx(2.0)
            with pytest.raises(CommandRejected) as info:  # no setpoint stream yet
                await vehicle.set_mode("OFFBOARD")
            assert info.value.result is MavResult.TEMPORARILY_REJECTED
            heard = []
            link.network.subscribe(MSG_ID_LOCAL_POSITION_NED, lambda r, m: heard.append(r.sysid))
            await asyncio.sleep(1.0)
            at_default = len(heard)
            await vehicle.set_message_interval(MSG_ID_LOCAL_POSITION_NED, 4.0)
            await asyncio.sleep(0.3)
            heard.clear()
            await asyncio.sleep(1.0)
            assert len(heard) <= 6 < at_default  # ~4 at 4 Hz, down from 30 Hz
        finally:
            await link.close()

    run(scenario(), timeout_s=30)
