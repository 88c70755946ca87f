"""Eight simulated vehicles as real processes, started by gcs.runtime's supervisor (sim-fleet,
batched 4 per process) on two link schemes at once: four with their own local origins on ONE
shared UDP port (``--gcs udpout:... --no-api-peer``) and four on per-vehicle ports. One
ground station (FROM_HOME frames) discovers them, runs preflight (rates + failsafe params set
to the policy and read back), arms and takes off all eight concurrently, flies straight legs
in step through the stream, lands them on planned spots through the operator and disarms.
Then the per-vehicle fleet's vehicle process is SIGKILLed: each of its vehicles is reported
lost within 3.5 s, commands to it end in CommandTimeout, and when the fleet is restarted each
is back.
Counters of the shared-port vehicles show that no message meant for one reached another; the
tlog shows every vehicle's LOCAL_POSITION_NED. Budget: ~25 s wall on 2 cores.
"""

import asyncio
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from link_testing import LOSS_REPORTED_WITHIN_S, LOST_AFTER_S, run

from gcs.clock import SharedClock
from gcs.link import CommandTimeout, FrameMode, GroundLink, LinkConfig, VehicleBack, VehicleLost
from gcs.link.mavlink_env import mavutil
from gcs.link.preflight import FailsafePolicy, PolicyAction, Verdict, run_preflight
from gcs.link.samples import GeodeticPosition
from gcs.model.separation import SeparationSpec
from gcs.model.world import Bounds
from gcs.runtime.legs import StraightLinePlanner, check_leg
from gcs.runtime.operator import Operator
from gcs.runtime.supervisor import FleetLaunch, SimSupervisor

pytestmark = pytest.mark.integration

ORIGIN = GeodeticPosition(47.397742, 8.545594, 488.0)  # sim-vehicle's default --origin
SEP = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
FENCE = Bounds([-20, -20, -10], [20, 20, 0.5])
# Measured sizes: 3 runs, 2026-12-18, 8 vehicles each (printed from the test's variables).
# FROM_HOME positions come from HOME_POSITION's latitude/longitude in 1e-7 degree steps,
# 0.0111 m of latitude; measured 0.0113 m from the spawn point (one step); bar 3 steps.
HOME_FRAME_TOL_M = 3 * 0.0111
# Positions that are exactly 0 or a spawn point before anything moved (own frames, the tlog's
# first sample) cross the wire as float32: measured 0.0 m; bar far above float32 rounding.
AT_REST_TOL_M = 1e-3
# The slot bar of the project (0.3 m, ../shared/tools/tlog_mission.py SLOT_TOL_M), used as
# "arrived"; the same figure as Operator._transit's "above its landing spot".
ARRIVED_M = 0.3
# Landing: the leg ends within ARRIVED_M of the goal and Operator.land_all plans a spot at the
# current position (no transit within TRANSIT_TOL_M = 0.1 m), then PX4-like Land descends
# there: up to 0.4 m by construction; measured 0.230 m (under 2x, kept).
LANDED_NEAR_GOAL_M = ARRIVED_M + 0.1


def grid(first_n: float, count: int = 4) -> np.ndarray:
    return np.array([[first_n + 2.0 * (k // 2), 2.0 * (k % 2), 0.0] for k in range(count)])


def test_eight_vehicles_shared_and_per_vehicle_ports_fly_land_lose_and_return(tmp_path,
                                                                             instances):
    # Instances (sysid = instance + 1) of this run's block: ports no other test uses.
    shared_first, per_first = instances.take(4), instances.take(4)
    tlog = tmp_path / "fleet.tlog"
    stats = tmp_path / "shared.json"
    spawn = {**{shared_first + 1 + k: p for k, p in enumerate(grid(0.0))},
             **{per_first + 1 + k: p for k, p in enumerate(grid(4.0))}}
    shared_ids = [shared_first + 1 + k for k in range(4)]
    per_ids = [per_first + 1 + k for k in range(4)]
    ids = shared_ids + per_ids
    per_urls = tuple(f"udpin:127.0.0.1:{20000 + i}" for i in range(per_first, per_first + 4))
    sups = []

    async def scenario():
        clock = SharedClock()
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0", *per_urls),
                                     geofence=FENCE, tlog_path=tlog,
                                     frame_mode=FrameMode.FROM_HOME, fleet_origin=ORIGIN), clock)
        await link.start()
        events = []
        link.on_event(events.append)
        loop = asyncio.get_running_loop()
        try:
            port = link.network.transports[0].local_address[1]
            shared = SimSupervisor(FleetLaunch(
                4, shared_first, grid(0.0), 4, f"udpout:127.0.0.1:{port}", own_origin=True,
                extra_args=("--stats-json", str(stats))), clock)
            per = SimSupervisor(FleetLaunch(4, per_first, grid(4.0), 4), clock)
            sups.extend([shared, per])
            await asyncio.gather(shared.start_async(), per.start_async())
            assert await link.wait_for_vehicles(sysids=ids, timeout_s=15) == ids
            shared_link = link.network.route(shared_ids[0]).transport
            assert all(link.network.route(s).transport is shared_link for s in shared_ids)
            assert len({link.network.route(s).transport for s in per_ids}) == 4

            report = await run_preflight(link, ids, FailsafePolicy(action=PolicyAction.SET))
            assert not report.rate_failures
            assert not report.problems
            corrected = {(f.sysid, f.param) for f in report.findings
                         if f.verdict is Verdict.CORRECTED}
            assert {p for _, p in corrected} == {"COM_OBL_RC_ACT", "NAV_DLL_ACT"}
            assert (await link.vehicle(ids[-1]).param_read("NAV_DLL_ACT")).value == 3  # Land

            # Frames: own-origin vehicles report ~0 in their frame, the fleet frame is shared.
            for s in ids:
                await link.vehicle(s).wait_for(lambda t: t.has_position, 5, "offset")
                np.testing.assert_allclose(link.telemetry.snapshot(s).pos_ned_m, spawn[s],
                                           atol=HOME_FRAME_TOL_M)
            np.testing.assert_allclose(link.telemetry.snapshot(shared_ids[3]).pos_own_ned_m,
                                       [0, 0, 0], atol=AT_REST_TOL_M)

            fleet = link.fleet(ids)
            (await fleet.arm()).raise_first()
            (await fleet.takeoff(2.0)).raise_first()
            (await fleet.wait_for(lambda t: t.pos_ned_m[2] < -1.7, 20, "climbed")).raise_first()
            starts = {s: link.telemetry.snapshot(s).pos_ned_m for s in ids}
            goals = {s: np.array([spawn[s][0] + 3.0, spawn[s][1] - 1.0, -3.0]) for s in ids}
            assert check_leg(starts, goals, SEP).min_ratio >= 1.0
            planner = StraightLinePlanner(1.5, 1.5)
            for s, ref in planner.plan(clock.now_s(), starts, goals).items():
                link.vehicle(s).set_reference(ref)
            (await fleet.start_offboard()).raise_first()
            (await fleet.wait_for(
                lambda t: np.linalg.norm(t.pos_ned_m - goals[t.sysid]) < ARRIVED_M, 25,
                "at goal")).raise_first()
            assert {link.telemetry.snapshot(s).mode for s in ids} == {"OFFBOARD"}

            operator = Operator(link, ids, SEP)
            spots = operator.landing_plan()
            pts = np.array([spots[s] for s in ids])
            assert SEP.pairwise_min_ratio(pts)[0] >= 1.0
            (await operator.land_all(timeout_s=30)).raise_first()
            for s in ids:
                snap = link.telemetry.snapshot(s)
                assert not snap.armed
                assert snap.pos_ned_m[2] > -0.15
                np.testing.assert_allclose(snap.pos_ned_m[:2], goals[s][:2],
                                           atol=LANDED_NEAR_GOAL_M)
            assert link.stream.stats.refused == 0

            # The per-vehicle fleet's vehicle process is killed (SIGKILL: no goodbye); its
            # four vehicles are reported lost (3 s of silence, plus the check period and the
            # stated scheduling slack) and commands to them time out.
            children = Path(f"/proc/{per.pid}/task/{per.pid}/children").read_text().split()
            assert len(children) == 1  # 4 vehicles batched in one process
            os.kill(int(children[0]), signal.SIGKILL)
            stopped_at = loop.time()
            while {e.sysid for e in events if isinstance(e, VehicleLost)} < set(per_ids):
                assert loop.time() - stopped_at <= LOSS_REPORTED_WITHIN_S, "loss not reported"
                await asyncio.sleep(0.02)
            await asyncio.to_thread(per.stop)  # sim-fleet exits once a child died
            lost_at = {e.sysid: e.silence_s for e in events if isinstance(e, VehicleLost)}
            assert all(LOST_AFTER_S <= lost_at[s] <= LOSS_REPORTED_WITHIN_S for s in per_ids)
            assert not set(lost_at) & set(shared_ids)
            with pytest.raises(CommandTimeout):
                await link.vehicle(per_ids[0]).arm()
            restarted = SimSupervisor(FleetLaunch(4, per_first, grid(4.0), 4), clock)
            sups.append(restarted)
            await restarted.start_async()
            while {e.sysid for e in events if isinstance(e, VehicleBack)} < set(per_ids):
                assert loop.time() - stopped_at < 20.0, "return not reported"
                await asyncio.sleep(0.02)
            assert (await link.vehicle(per_ids[0]).param_read("COM_OF_LOSS_T")).value == 1.0
        finally:
            await link.close()
            for sup in sups:
                sup.stop()

    try:
        run(scenario(), timeout_s=110)
    finally:
        for sup in sups:
            sup.stop()
    for sup in sups:
        assert not sup.alive()

    counters = json.loads(stats.read_text())["vehicles"]
    assert [c["instance"] for c in counters] == list(range(shared_first, shared_first + 4))
    for c in counters:  # nothing addressed to another vehicle arrived at this one
        assert c["ignored_other_system"] == 0
        assert c["setpoints"].get("ACCEPTED", 0) > 50
        assert set(c["setpoints"]) == {"ACCEPTED"}

    reader = mavutil.mavlink_connection(str(tlog))
    tracks: dict[int, list] = {s: [] for s in ids}
    while (m := reader.recv_match(type="LOCAL_POSITION_NED")) is not None:
        tracks[m.get_srcSystem()].append((m.x, m.y, m.z))
    for s in ids:
        track = np.array(tracks[s])
        assert len(track) > 100, s
        assert track[:, 2].min() < -2.7  # the flight at 3 m is in the log
        own_home = np.zeros(2) if s in shared_ids else spawn[s][:2]
        np.testing.assert_allclose(track[0, :2], own_home, atol=AT_REST_TOL_M)
