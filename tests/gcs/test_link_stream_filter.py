"""The stream's setpoint-filter hook, on the virtual clock and in-memory network of
test_link_stream's rig, to a scripted pymavlink peer: the filter sees
every sampled and hold setpoint and its answer is what goes out; a filtered answer the fence
refuses is refused like any sample (the vehicle holds)."""

import numpy as np
from test_link_stream import next_setpoints, report_position, rig, xyz

from gcs.model.trajectory import Setpoint
from gcs.testing import run


def test_filter_sees_every_setpoint_and_its_answer_is_sent():
    async def scenario():
        net, stream, tel, peer, to, refused = await rig()
        seen = []

        def shift(sysid, t_s, sp):
            seen.append((sysid, t_s, sp.pos_ned_m.copy()))
            return Setpoint(sp.t_s, sp.pos_ned_m + np.array([0, 1.0, 0]), sp.vel_ned_m_s,
                            sp.acc_ned_m_s2 + np.array([0, 0, 0.5]), sp.yaw_rad)

        stream.set_filter(shift)
        net.start()
        stream.start()
        try:
            await report_position(peer, to, tel, (1.0, 2.0, -3.0))
            stream.set_point(1, [4.0, 0.0, -2.0])
            stream.enable(1)
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [4.0, 1.0, -2.0], atol=1e-5)
            np.testing.assert_allclose([m.afx, m.afy, m.afz], [0, 0, 0.5], atol=1e-6)
            assert seen[-1][0] == 1
            np.testing.assert_allclose(seen[-1][2], [4.0, 0.0, -2.0])
            # a hold (expired reference) is filtered too
            stream.set_point(1, [4.0, 0.0, -2.0], valid_for_s=0.0)
            await next_setpoints(peer, 2)
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [1.0, 3.0, -3.0], atol=1e-5)
            # a filtered sample outside the fence (±20 m) is refused: the vehicle holds
            stream.set_filter(lambda s, t, sp: Setpoint(sp.t_s, sp.pos_ned_m + np.array([50, 0, 0]),
                                                        sp.vel_ned_m_s, sp.acc_ned_m_s2))
            stream.set_point(1, [4.0, 0.0, -2.0])
            await next_setpoints(peer, 2)
            assert refused
            assert "geofence" in refused[-1].reason
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [1.0, 2.0, -3.0], atol=1e-5)  # unfiltered hold
            stream.set_filter(None)
            stream.set_point(1, [4.0, 0.0, -2.0])
            await next_setpoints(peer, 2)
            (m,) = await next_setpoints(peer)
            np.testing.assert_allclose(xyz(m), [4.0, 0.0, -2.0], atol=1e-5)
        finally:
            stream.close()
            await net.close()

    run(scenario())
