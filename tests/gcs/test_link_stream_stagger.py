"""Staggered streaming: each vehicle has a fixed phase slot in the period, every sub-tick is
on the absolute grid t0 + n·period + slot·period/S, each vehicle gets exactly one setpoint
per period, a late sub-tick is still sent, one more than a period late is skipped (never
bunched). Driven by a fake event loop whose clock is also the stream's shared clock (pure
logic), plus one short real-asyncio run. Budget: < 2 s."""

import asyncio
import heapq
import itertools

import numpy as np
import pytest
from link_testing import run

from gcs.link.frames import FrameOffsets
from gcs.link.stream import SUB_TICKS, SetpointStream

PERIOD_S = 0.05


class _FakeHandle:
    def __init__(self):
        self.cancelled = False

    def cancel(self):
        self.cancelled = True


class _FakeLoop:
    """``time()`` + ``call_at()``; ``run_until(t)`` fires due callbacks in order, each woken
    ``lateness(when)`` seconds after its deadline. Also serves as the shared clock."""

    def __init__(self, t0=100.0, lateness=lambda when: 0.0):
        self.now = t0
        self.lateness = lateness
        self.whens: list[float] = []  # every deadline asked for
        self._queue: list = []
        self._seq = itertools.count()

    def time(self):
        return self.now

    def now_s(self):
        return self.now

    def call_at(self, when, callback):
        handle = _FakeHandle()
        self.whens.append(when)
        heapq.heappush(self._queue, (when, next(self._seq), callback, handle))
        return handle

    def run_until(self, t_end):
        for _ in range(100_000):
            if not self._queue or self._queue[0][0] > t_end:
                return
            when, _, callback, handle = heapq.heappop(self._queue)
            if handle.cancelled:
                continue
            self.now = max(self.now, when + self.lateness(when))
            callback()
        raise AssertionError("fake loop did not settle")


class _RecordingNetwork:
    """Records (send time, target sysid, time_boot_ms) of every setpoint."""

    def __init__(self, clock):
        self.clock = clock
        self.sent: list[tuple[float, int, int]] = []
        self.hooks = []

    def before_read(self, hook):
        self.hooks.append(hook)

    def datagram_arrives(self):  # what a transport does before parsing each datagram
        for hook in self.hooks:
            hook()

    def route(self, sysid):
        return None

    def send(self, msg, sysid):
        self.sent.append((self.clock.now_s(), sysid, msg.time_boot_ms))
        return True


class _Telemetry:
    def snapshot(self, sysid):
        from types import SimpleNamespace

        return SimpleNamespace(has_position=True, pos_ned_m=np.array([0.0, 0.0, -1.0]),
                               yaw_rad=0.0)


def fleet(n, loop, sub_ticks=SUB_TICKS):
    net = _RecordingNetwork(loop)
    stream = SetpointStream(net, _Telemetry(), FrameOffsets(), loop, 1.0 / PERIOD_S,
                            sub_ticks=sub_ticks)
    ids = [10 + k for k in range(n)]
    for s in ids:
        stream.set_point(s, [0.0, 0.0, -2.0])
        stream.enable(s)
    return net, stream, ids


def per_vehicle(net, ids):
    return {s: np.array([t for t, v, _ in net.sent if v == s]) for s in ids}


def test_each_vehicle_is_sent_once_per_period_at_its_own_fixed_phase():
    loop = _FakeLoop()
    net, stream, ids = fleet(25, loop)
    stream.start(loop)
    t0 = loop.now + PERIOD_S
    loop.run_until(t0 + 20 * PERIOD_S - 1e-9)  # exactly 20 periods
    sends = per_vehicle(net, ids)
    for k, s in enumerate(ids):
        assert stream.slot_of(s) == k % SUB_TICKS
        t = sends[s]
        assert len(t) == 20  # exactly one per period
        np.testing.assert_allclose(np.diff(t), PERIOD_S, atol=1e-9)
        assert t[0] - t0 == pytest.approx((k % SUB_TICKS) * PERIOD_S / SUB_TICKS, abs=1e-9)
    # slices are offset from each other by period / S
    firsts = np.array([sends[ids[s]][0] for s in range(SUB_TICKS)])
    np.testing.assert_allclose(np.diff(firsts), PERIOD_S / SUB_TICKS, atol=1e-9)
    # sampled (and stamped) at the send instant, not at the period start
    for t, _, stamp_ms in net.sent:
        assert stamp_ms == int(t * 1000.0)
    assert stream.stats.ticks == 20
    assert stream.stats.skipped_ticks == 0
    assert max(stream.stats.lateness_s) == pytest.approx(0.0, abs=1e-9)


def test_late_wakes_do_not_drift_the_grid():
    rng = np.random.default_rng(7)
    late = {}

    def lateness(when):  # up to 4 ms late, fixed per deadline
        return late.setdefault(round(when, 9), float(rng.uniform(0.0, 0.004)))

    loop = _FakeLoop(lateness=lateness)
    net, stream, ids = fleet(30, loop)
    stream.start(loop)
    t0 = loop.now + PERIOD_S
    loop.run_until(t0 + 40 * PERIOD_S - 1e-9)
    grid = t0 + np.arange(40 * SUB_TICKS) * PERIOD_S / SUB_TICKS
    assert len(loop.whens) == len(grid) + 1  # the next one is already asked for
    np.testing.assert_allclose(loop.whens[:-1], grid, atol=1e-9)  # absolute, never relative
    sends = per_vehicle(net, ids)
    for k, s in enumerate(ids):
        t = sends[s]
        assert len(t) == 40
        intended = t0 + np.arange(40) * PERIOD_S + (k % SUB_TICKS) * PERIOD_S / SUB_TICKS
        assert np.all(t >= intended - 1e-12)
        assert np.all(t - intended <= 0.004 + 1e-9)  # only its own wake's lateness
    lat = np.array(stream.stats.lateness_s)
    assert len(lat) == 40 * SUB_TICKS
    assert lat.min() >= 0.0
    assert lat.max() <= 0.004 + 1e-9
    assert stream.stats.skipped_ticks == 0


def test_a_stall_longer_than_a_period_skips_sub_ticks_never_bunches():
    stall_at = None

    def lateness(when):  # one wake is 0.12 s late (2.4 periods)
        return 0.12 if stall_at is not None and abs(when - stall_at) < 1e-9 else 0.0

    loop = _FakeLoop(lateness=lateness)
    net, stream, ids = fleet(20, loop)
    stream.start(loop)
    t0 = loop.now + PERIOD_S
    stall_at = t0 + 5 * PERIOD_S + 3 * PERIOD_S / SUB_TICKS  # slot 3 of period 5
    loop.run_until(t0 + 20 * PERIOD_S - 1e-9)
    # the stalled wake serves slot 3's latest passed deadline (period 7); the 20 woken
    # sub-ticks in between (2 periods × 10 slots) are skipped, not sent in a bunch
    assert stream.stats.skipped_ticks == 2 * SUB_TICKS
    for k, t in enumerate(per_vehicle(net, ids).values()):
        assert len(t) == 18  # 20 periods, 2 of them skipped for every vehicle
        assert np.all(np.diff(t) > 0.0)
        phase0 = t0 + (k % SUB_TICKS) * PERIOD_S / SUB_TICKS
        served = np.floor((t - phase0) / PERIOD_S + 1e-9)  # the period each send belongs to
        assert len(set(served)) == len(served)  # never two setpoints for one period
    # after the stall the schedule is back on the grid
    tail = [w for w in loop.whens if w > stall_at + 0.12]
    phase = (np.array(tail) - t0) / (PERIOD_S / SUB_TICKS)
    np.testing.assert_allclose(phase, np.round(phase), atol=1e-6)


def test_a_passed_deadline_is_served_before_the_next_datagram_is_parsed():
    # The loop's timer fires 4 ms late (a long iteration of inbound reads); a datagram
    # arriving 0.3 ms after a deadline gets the sub-tick served first, on the grid's slot.
    loop = _FakeLoop(lateness=lambda when: 0.004)
    net, stream, ids = fleet(20, loop)
    stream.start(loop)
    assert net.hooks == [stream.poll_due]
    t0 = loop.now + PERIOD_S
    sub = PERIOD_S / SUB_TICKS
    arrivals = []  # (time, a deadline has passed): 0.3 ms after / before slots 0..2
    for n in range(4):
        for slot in range(3):
            deadline = t0 + n * PERIOD_S + slot * sub
            arrivals += [(deadline - 0.0003, False), (deadline + 0.0003, True)]
    for t, due in sorted(arrivals):
        loop.run_until(t - 0.004)  # the timers that, 4 ms late, fire by t
        loop.now = max(loop.now, t)
        before = len(net.sent)
        net.datagram_arrives()
        assert (len(net.sent) > before) == due
    sends = per_vehicle(net, ids)
    for k, s in enumerate(ids):
        slot = k % SUB_TICKS
        if slot < 3:  # served from the receive path, 0.3 ms after its deadline
            intended = t0 + np.arange(4) * PERIOD_S + slot * sub
            np.testing.assert_allclose(sends[s][:4], intended + 0.0003, atol=1e-9)
    assert stream.stats.served_early == 12
    assert max(list(stream.stats.lateness_s)[:3]) == pytest.approx(0.0003, abs=1e-9)
    # the cancelled timers never send a second setpoint for the same period
    loop.run_until(t0 + 6 * PERIOD_S)
    for t in per_vehicle(net, ids).values():
        assert np.all(np.diff(t) > sub)


def test_one_sub_tick_is_the_old_single_burst():
    loop = _FakeLoop()
    net, stream, _ = fleet(12, loop, sub_ticks=1)
    stream.start(loop)
    t0 = loop.now + PERIOD_S
    loop.run_until(t0 + 5 * PERIOD_S - 1e-9)
    times = {t for t, _, _ in net.sent}
    np.testing.assert_allclose(sorted(times), t0 + np.arange(5) * PERIOD_S, atol=1e-9)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="sub_ticks"):
            SetpointStream(net, _Telemetry(), FrameOffsets(), loop, 20.0, sub_ticks=bad)


def test_real_event_loop_sends_each_vehicle_at_the_period_with_slots_offset():
    class _MonoClock:
        def now_s(self):
            return asyncio.get_running_loop().time()

    async def scenario():
        clock = _MonoClock()
        net = _RecordingNetwork(clock)
        stream = SetpointStream(net, _Telemetry(), FrameOffsets(), clock, 20.0)
        ids = list(range(1, 21))
        for s in ids:
            stream.set_point(s, [0.0, 0.0, -2.0])
            stream.enable(s)
        stream.start()
        await asyncio.sleep(0.6)
        stream.close()
        sends = per_vehicle(net, ids)
        for t in sends.values():
            assert 9 <= len(t) <= 13  # 20 Hz for ~0.55 s
            assert np.median(np.diff(t)) == pytest.approx(PERIOD_S, abs=0.003)
        # slot s is sent s·5 ms after slot 0 of the same period (median over periods; the
        # tolerance allows a loaded 2-core machine's wake-up jitter — exact grid: above)
        t_slot0 = sends[ids[0]]
        offsets = []
        for s in range(1, SUB_TICKS):
            t = sends[ids[s]]
            m = min(len(t), len(t_slot0))
            offsets.append(float(np.median(t[:m] - t_slot0[:m])))
            assert offsets[-1] == pytest.approx(s * PERIOD_S / SUB_TICKS, abs=0.004)
        assert np.all(np.diff(offsets) > 0.0)

    run(scenario())
