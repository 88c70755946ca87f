"""The safety supervisor on a real link with two real ``sim-vehicle`` processes (stopped by
PID): commanded head-on through each other, they stop apart; the separation is checked from
the tlog's LOCAL_POSITION_NED with the ratio written here (not SeparationSpec.ratio)."""

import asyncio
import math

import numpy as np
import pytest
from link_testing import SimProcess, run
from test_link_integration import sims  # noqa: F401 (the fixture: stops every sim by PID)

from gcs.clock import SharedClock
from gcs.link import GroundLink, LinkConfig
from gcs.link.mavlink_env import mavutil
from gcs.model.separation import SeparationSpec
from gcs.model.vehicle import LandedState
from gcs.model.world import Bounds
from gcs.safety.supervisor import SafetySupervisor, SupervisorParams

pytestmark = pytest.mark.integration

FENCE = Bounds([-15, -15, -8], [15, 15, 0.5])
HOMES = {1: (0.0, -5.0, 0.0), 2: (0.0, 5.0, 0.0)}
SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)


def tlog_min_ratio(path, t_from, t_to):
    """Smallest max(d_h/0.8, |d_z|/1.5) between the two vehicles' LOCAL_POSITION_NED, vehicle
    2 interpolated at vehicle 1's receive times within [t_from, t_to] (tlog time, s); the
    interpolation error is ≤ v·Δt/2 between 30 Hz samples (≤ 5 cm at 3 m/s)."""
    reader = mavutil.mavlink_connection(str(path))
    track = {1: [], 2: []}
    while (m := reader.recv_match(type="LOCAL_POSITION_NED")) is not None:
        track[m.get_srcSystem()].append((m._timestamp, m.x, m.y, m.z))
    a, b = np.array(track[1]), np.array(track[2])
    a = a[(a[:, 0] >= t_from) & (a[:, 0] <= t_to)]
    b_at = np.column_stack([np.interp(a[:, 0], b[:, 0], b[:, k]) for k in (1, 2, 3)])
    d = a[:, 1:] - b_at
    ratio = np.maximum(np.hypot(d[:, 0], d[:, 1]) / 0.8, np.abs(d[:, 2]) / 1.5)
    return float(ratio.min()), len(a)


def test_supervisor_stops_a_head_on_pair_apart(tmp_path, sims):  # noqa: F811
    tlog = tmp_path / "headon.tlog"

    async def scenario():
        clock = SharedClock()
        link = GroundLink(LinkConfig(connections=("udpin:127.0.0.1:0",) * 2, tlog_path=tlog,
                                     geofence=FENCE), clock)
        await link.start()
        sup = None
        try:
            for k, transport in enumerate(link.network.transports):
                home = ",".join(str(v) for v in HOMES[k + 1])
                sims.append(SimProcess(k, transport.local_address[1], "--home-ned", home,
                                       epoch=clock.epoch_s))
            ids = await link.wait_for_vehicles(count=2, timeout_s=10)
            fleet = link.fleet(ids)
            (await fleet.arm()).raise_first()
            (await fleet.takeoff(3.0)).raise_first()
            (await fleet.wait_for(lambda s: s.pos_ned_m[2] < -2.8 and abs(s.vel_ned_m_s[2])
                                  < 0.3, 15, "climbed")).raise_first()
            sup = SafetySupervisor(link, ids, SPEC, SupervisorParams(), clock)
            sup.start()
            for s in ids:  # each through the other's position, to the far side
                link.vehicle(s).set_point([0.0, -HOMES[s][1] * 1.2, -3.0])
            (await fleet.start_offboard()).raise_first()
            await asyncio.sleep(8.0)
            held_apart = sup.active  # still holding them apart against their commands
            for s in ids:  # back to their own sides: the supervisor lets go
                link.vehicle(s).set_point([0.0, HOMES[s][1], -3.0])
            for _ in range(100):
                if not sup.active:
                    break
                await asyncio.sleep(0.1)
            assert not sup.active
            sup.close()
            (await fleet.land()).raise_first()
            (await fleet.wait_for(lambda s: s.landed is LandedState.ON_GROUND, 25, "landed")
             ).raise_first()
            for s in ids:
                link.stream.disable(s)
            (await fleet.disarm()).raise_first()
            return sup.stats.summary(), held_apart
        finally:
            if sup is not None:
                sup.close()
            await link.close()
            for sim in sims:
                sim.stop()

    summary, held_apart = run(scenario(), timeout_s=90)
    ratio, samples = tlog_min_ratio(tlog, -math.inf, math.inf)
    assert samples > 100
    assert ratio >= 1.0, (ratio, summary)
    assert held_apart
    assert summary["interventions"] >= 1
    assert summary["escalations"] == 0
    assert summary["braking_steps"] == 0
