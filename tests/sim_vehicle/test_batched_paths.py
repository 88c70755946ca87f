"""The batched fast paths against their references: VehicleBank.snapshots() against per-row
frame conversions (and snapshot(i)), the MAVLink 2 packer against pymavlink's own pack, and the
heap scheduler against a scan of every stream. Budget: < 3 s."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_vehicle import frames
from sim_vehicle.autopilot.autopilot import Autopilot, VehicleConfig
from sim_vehicle.autopilot.mav import Codec, mavlink, pack_v2
from sim_vehicle.autopilot.messages import BUILDERS, statustext_chunks
from sim_vehicle.autopilot.telemetry import DEFAULT_RATES_HZ, LinkMode, TelemetryScheduler
from sim_vehicle.control.attitude import wrap_pi
from sim_vehicle.core import Target, VehicleBank
from sim_vehicle.dynamics.model import body_rates_flu
from sim_vehicle.params import load_airframe

M = mavlink


def _mixed_bank() -> VehicleBank:
    """Seven vehicles: five flying to different targets (with yaw), two left on the ground."""
    home = np.array([[3.0 * k, -2.0 * k, 0.0] for k in range(7)])
    bank = VehicleBank(load_airframe(), home)
    for k in range(5):
        bank.set_armed(k, True)
        bank.set_target(k, Target(pos_ned_m=home[k] + [2.0 - k, 1.0 + k, -3.0 - k],
                                  yaw_rad=0.7 * k - 1.5))
    bank.step(1.3)
    return bank


def test_batched_snapshot_rows_equal_per_row_conversions_and_snapshot_i():
    bank = _mixed_bank()
    st_ = bank.state
    batch = bank.snapshots()
    assert batch.count == bank.count == 7
    assert batch.t_s == bank.t_s
    for k in range(bank.count):
        one = bank.snapshot(k)
        row = batch.vehicle(k)
        # Reference: the per-vehicle conversions, one row at a time.
        att = frames.euler_nwu_to_ned(st_.att[k])
        rates = frames.rates_flu_to_frd(body_rates_flu(st_.att[k], st_.att_rate[k]))
        ref = {
            "pos_ned_m": frames.vec_nwu_to_ned(st_.pos[k]),
            "vel_ned_m_s": frames.vec_nwu_to_ned(st_.vel[k]),
            "acc_ned_m_s2": frames.vec_nwu_to_ned(bank.acc_m_s2[k]),
            "rates_frd_rad_s": rates,
            "motor_omega_rad_s": st_.omega[k],
        }
        for snap in (one, row):
            for name, value in ref.items():
                np.testing.assert_allclose(getattr(snap, name), value, rtol=1e-12, atol=1e-12,
                                           err_msg=f"vehicle {k} {name}")
            assert math.isclose(snap.roll_rad, att[0], abs_tol=1e-12)
            assert math.isclose(snap.pitch_rad, att[1], abs_tol=1e-12)
            assert math.isclose(snap.yaw_rad, float(wrap_pi(att[2])), abs_tol=1e-12)
            assert math.isclose(snap.rotor_power_w,
                                float(bank.model.rotor_power_w(st_.omega[k])), rel_tol=1e-12)
            assert snap.energy_j == float(st_.energy[k])
            assert snap.landed == bool(bank.resting[k])
            assert snap.armed == bool(bank.armed[k])
            assert isinstance(snap.roll_rad, float)
            assert isinstance(snap.landed, bool)
        for name in one.__dataclass_fields__:  # snapshot(i) and the batch row agree exactly
            assert np.array_equal(getattr(one, name), getattr(row, name)), name
    assert batch.vehicle(5).landed
    assert not batch.vehicle(0).landed
    assert not batch.vehicle(6).armed
    assert batch.vehicle(4).armed


def test_batched_snapshot_is_a_copy_that_outlives_the_next_step():
    bank = _mixed_bank()
    batch = bank.snapshots()
    row = batch.vehicle(0)
    pos_before = row.pos_ned_m.copy()
    omega_before = batch.motor_omega_rad_s.copy()
    bank.step(0.5)
    np.testing.assert_array_equal(row.pos_ned_m, pos_before)
    np.testing.assert_array_equal(batch.motor_omega_rad_s, omega_before)
    assert not np.array_equal(bank.snapshots().pos_ned_m[0], pos_before)  # it did move


def _pymavlink_frame(msg: M.MAVLink_message, seq: int, sysid: int) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    return bytes(msg.pack(mav))


def test_every_streamed_message_packs_as_pymavlink_does():
    bank = _mixed_bank()
    airframe = load_airframe()
    for k in (0, 6):  # a flying and a grounded vehicle
        cfg = VehicleConfig(k + 3, np.array(bank.snapshot(k).pos_ned_m))
        ap = Autopilot(cfg, airframe, bank.snapshot(k), 0.0)
        ap.tick(1.3, bank.snapshot(k))
        built = [BUILDERS[mid](ap.view) for mid in BUILDERS]
        built += statustext_chunks(ap.codec.mav, 2, "x" * 120, 9)  # chunked text
        built += [ap.codec.mav.param_value_encode(b"MPC_XY_VEL_MAX", 12.0, 9, 30, 4),
                  ap.codec.mav.command_ack_encode(400, 0, 0, 0, 255, 190)]
        for seq, msg in enumerate(built):
            frame = pack_v2(msg, seq, cfg.sysid, 1)
            assert frame == _pymavlink_frame(msg, seq, cfg.sysid), msg.get_type()
    codec = Codec(4)
    a = codec.pack(built[0])
    b = codec.pack(built[0])
    assert a[4] + 1 == b[4]  # the sequence number advances


finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)


@settings(max_examples=150, deadline=None)
@given(t=st.integers(0, 2**32 - 1), vals=st.lists(finite, min_size=7, max_size=7),
       seq=st.integers(0, 255), sysid=st.integers(1, 255),
       text=st.binary(min_size=0, max_size=50), ints=st.lists(st.integers(-2**31, 2**31 - 1),
                                                              min_size=4, max_size=4))
def test_packer_matches_pymavlink_on_random_values(t, vals, seq, sysid, text, ints):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msgs = [
        mav.attitude_encode(t, *vals[:6]),
        mav.attitude_quaternion_encode(t, *vals[:7], vals[:4]),  # with the array extension
        mav.global_position_int_encode(t, *ints, ints[0] & 0x7FFF, 0, -1, 35999),
        mav.local_position_ned_encode(t, *vals[:6]),
        mav.heartbeat_encode(2, 12, t & 0xFF, t, 4),
        mav.statustext_encode(t % 8, text, t & 0xFFFF, seq),
    ]
    parser = M.MAVLink(None)
    for msg in msgs:
        frame = pack_v2(msg, seq, sysid, 1)
        assert frame == _pymavlink_frame(msg, seq, sysid), msg.get_type()
        back = parser.parse_char(frame)
        assert back is not None
        assert back.get_type() == msg.get_type()
        assert back.get_srcSystem() == sysid
        assert back.get_seq() == seq


class _ScanScheduler:
    """The reference: every stream checked on every call (the scheduler's contract)."""

    def __init__(self, mode: LinkMode, t0_s: float) -> None:
        self.interval = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ[mode].items()}
        self.defaults = dict(self.interval)
        self.next = dict.fromkeys(self.interval, t0_s)

    def set_interval_us(self, mid: int, us: float, t_s: float) -> None:
        self.interval[mid] = None if us < 0 else (self.defaults.get(mid) if us == 0
                                                  else us * 1e-6)
        self.next[mid] = t_s

    def due(self, t_s: float) -> list[int]:
        out = []
        for mid, interval in self.interval.items():
            if interval is None or self.next[mid] > t_s:
                continue
            out.append(mid)
            nxt = self.next[mid] + interval
            self.next[mid] = nxt if nxt > t_s else t_s + interval
        return out


streamable = sorted(set(BUILDERS) - {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION})
events = st.lists(st.tuples(st.floats(0.0, 0.05),  # time step [s]
                            st.none() | st.tuples(st.sampled_from(streamable),
                                                  st.sampled_from([-1, 0, 4000, 20000, 1e6]))),
                  min_size=1, max_size=300)


@settings(max_examples=60, deadline=None)
@given(mode=st.sampled_from(list(LinkMode)), steps=events)
def test_heap_scheduler_sends_what_a_scan_of_every_stream_sends(mode, steps):
    heap = TelemetryScheduler(mode, 0.0)
    scan = _ScanScheduler(mode, 0.0)
    t = 0.0
    for dt, change in steps:
        t += dt
        if change is not None:
            heap.set_interval_us(*change, t)
            scan.set_interval_us(*change, t)
        assert sorted(heap.due(t)) == sorted(scan.due(t))
