"""Pure link logic with injected clocks: liveness timing, sequence-drop counting, message
rate, and the command retry/deadline state machine; and the network's loss detection on
the virtual clock (gcs.testing), at the exact check instant."""

import asyncio
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.link.commands import MavResult, PendingRequest, RetryPolicy, Step
from gcs.link.network import Network, NetworkConfig, VehicleBack, VehicleDiscovered, VehicleLost
from gcs.link.quality import Liveness, LiveState, RateMeter, SequenceTracker, Transition
from gcs.testing import MemoryNetwork, MemoryPeer, run, virtual_clock


def test_lost_after_exactly_the_silence_and_back_on_next_message():
    live = Liveness(now_s=0.0, lost_after_s=3.0)
    assert live.check(2.99) is Transition.NONE
    assert live.heard(2.5) is Transition.NONE
    # Checked every 0.1 s: reported at the first check at or after 2.5 + 3.0.
    checks = [round(0.1 * k, 1) for k in range(50, 60)]
    reported = [t for t in checks if live.check(t) is Transition.LOST]
    assert reported == [5.5]
    assert live.state is LiveState.LOST
    assert live.check(9.0) is Transition.NONE  # reported once
    assert live.heard(9.2) is Transition.BACK
    assert live.heard(9.3) is Transition.NONE
    assert live.state is LiveState.ALIVE


@given(st.floats(0.2, 10.0), st.floats(0.0, 100.0))
def test_loss_reported_within_one_check_period(lost_after_s, last_heard_s):
    live = Liveness(0.0, lost_after_s)
    live.heard(last_heard_s)
    period = 0.1
    t = last_heard_s
    while live.check(t) is Transition.NONE:
        t += period
    assert lost_after_s <= t - last_heard_s < lost_after_s + period + 1e-9


def test_liveness_rejects_bad_timeout():
    with pytest.raises(ValueError, match="lost_after_s"):
        Liveness(0.0, 0.0)


@given(st.integers(0, 255), st.lists(st.booleans(), min_size=1, max_size=700))
def test_drops_counted_from_sequence_gaps_across_wraparound(start, kept):
    """A sender numbers frames start, start+1, ... (mod 256); ``kept`` says which arrive.
    Every lost frame between two received ones is counted, as long as fewer than 128 are
    lost in a row (beyond that a gap is indistinguishable from a reordering)."""
    seqs = [(start + k) % 256 for k in range(len(kept))]
    tracker = SequenceTracker()
    run = 0
    for seq, keep in zip(seqs, kept, strict=True):
        run = 0 if keep else run + 1
        if run >= 127:
            return  # outside the property's domain
        if keep:
            tracker.update(seq)
    received = [k for k, keep in enumerate(kept) if keep]
    if not received:
        assert tracker.received == 0
        return
    expected_drops = received[-1] - received[0] + 1 - len(received)
    assert tracker.received == len(received)
    assert tracker.dropped == expected_drops


def test_duplicate_or_reordered_frame_is_not_a_drop():
    tracker = SequenceTracker()
    for seq in (10, 11, 12, 11, 13):
        tracker.update(seq)
    assert tracker.dropped == 0
    assert tracker.reordered == 1
    tracker.update(16)  # 14, 15 lost
    assert tracker.dropped == 2
    assert tracker.drop_ratio == pytest.approx(2 / 8)


def test_rate_meter_over_sliding_window():
    meter = RateMeter(window_s=1.0)
    count = 0
    for k in range(1, 31):  # 30 Hz for 3 s, sampled at 10 Hz
        t = k / 10
        count += 3
        meter.sample(t, count)
    assert meter.rate_hz == pytest.approx(30.0)
    for k in range(31, 61):  # then silence
        meter.sample(k / 10, count)
    assert meter.rate_hz == 0.0


# ------------------------------------------------------------ command retries


def test_retries_then_timeout_after_all_attempts():
    req = PendingRequest(RetryPolicy(attempts=3, timeout_s=0.5), now_s=0.0)
    assert req.on_wakeup(0.3) is Step.WAIT  # woke early (spurious): keep waiting
    assert req.on_wakeup(0.5) is Step.RESEND
    assert req.attempts == 2
    assert req.on_wakeup(1.0) is Step.RESEND
    assert req.attempts == 3
    assert req.on_wakeup(1.49) is Step.WAIT
    assert req.on_wakeup(1.5) is Step.TIMEOUT


def test_in_progress_extends_the_deadline_without_resending():
    req = PendingRequest(RetryPolicy(attempts=2, timeout_s=0.5), now_s=0.0)
    assert req.on_answer(MavResult.IN_PROGRESS, 0.4) is Step.WAIT
    assert req.on_wakeup(0.5) is Step.WAIT  # deadline moved to 0.9
    assert req.attempts == 1
    assert req.on_answer(MavResult.DENIED, 0.6) is Step.DONE
    assert req.on_wakeup(0.7) is Step.DONE
    assert req.result == MavResult.DENIED


def test_answer_on_last_attempt_wins_over_timeout():
    req = PendingRequest(RetryPolicy(attempts=1, timeout_s=0.5), now_s=0.0)
    assert req.on_answer(MavResult.ACCEPTED, 0.49) is Step.DONE
    assert req.on_wakeup(0.6) is Step.DONE


def test_unknown_mav_result_is_typed():
    assert MavResult.of(77) is MavResult.UNKNOWN
    assert MavResult.of(2) is MavResult.DENIED
    with pytest.raises(ValueError, match="attempts"):
        RetryPolicy(attempts=0)


# ------------------------------------------------------------ loss detection, virtual clock

GCS = ("127.0.0.1", 14550)
CHECK_ABS_S = 1e-12  # the checks run on a running sum t_start + 0.1 + 0.1 + ...; this test's
# t_start + k·0.1 rounds differently, by a few ulps (measured: 1.8e-15 s after 51 checks)


async def _silent_vehicle(lost_after_s, first_s, last_s, back_s, period_s=0.5):
    """A network checking every 0.1 s from t_start; vehicle 1 sends a HEARTBEAT every
    ``period_s`` from t_start + ``first_s`` to + ``last_s``, then one at + ``back_s``.
    Returns t_start and the events with the loop time each was reported at."""
    loop = asyncio.get_running_loop()
    memnet = MemoryNetwork()
    net = Network(NetworkConfig(lost_after_s=lost_after_s, check_period_s=0.1),
                  monotonic=virtual_clock().time_source,
                  transport_factory=memnet.transport_factory)
    events = []
    net.on_event(lambda e: events.append((loop.time(), e)))
    await net.add(f"udpin:{GCS[0]}:{GCS[1]}")
    peer = MemoryPeer(memnet, 1)
    t_start = loop.time()
    net.start()
    n = math.floor((last_s - first_s) / period_s + 1e-9) + 1
    for k in range(n):
        loop.call_at(t_start + first_s + k * period_s, peer.heartbeat, GCS)
    loop.call_at(t_start + back_s, peer.heartbeat, GCS)
    await asyncio.sleep(back_s + 0.5)
    peer.close()
    await net.close()
    return t_start, events


def test_network_reports_the_loss_at_the_first_check_after_the_silence_and_the_return_at_once():
    """Last heartbeat at +2.05 s, lost_after 3.0 s, checks every 0.1 s: the loss is reported
    at the check at +5.1 s (silence 3.05 s), the return at the next message, +7.33 s."""

    async def scenario():
        t_start, events = await _silent_vehicle(3.0, first_s=0.05, last_s=2.05, back_s=7.33)
        assert [type(e) for _, e in events] == [VehicleDiscovered, VehicleLost, VehicleBack]
        (t_found, _), (t_lost, lost), (t_back, back) = events
        assert t_found == pytest.approx(t_start + 0.05, abs=CHECK_ABS_S)
        assert t_lost == pytest.approx(t_start + 5.1, abs=CHECK_ABS_S)
        assert lost.silence_s == pytest.approx(3.05, abs=CHECK_ABS_S)
        assert t_back == pytest.approx(t_start + 7.33, abs=CHECK_ABS_S)
        assert back.silence_s == pytest.approx(7.33 - 2.05, abs=CHECK_ABS_S)

    run(scenario())


@settings(max_examples=25, deadline=None)
@given(lost_after_ds=st.integers(2, 60), last_cs=st.integers(0, 300))
def test_network_loss_report_lies_within_one_check_period_of_the_timeout(lost_after_ds, last_cs):
    """For any timeout (0.2–6 s, whole tenths) and last message (whole hundredths, off the
    check grid by 0.005 s so no instant sits on a comparison boundary): the loss is reported
    at the first check instant t_start + 0.1·k at or after last + lost_after."""
    lost_after_s = lost_after_ds / 10
    last_s = last_cs / 100 + 0.005

    async def scenario():
        t_start, events = await _silent_vehicle(lost_after_s, first_s=last_s, last_s=last_s,
                                                back_s=last_s + lost_after_s + 1.0)
        t_lost = next(t for t, e in events if isinstance(e, VehicleLost))
        k = math.ceil((last_s + lost_after_s) / 0.1)  # the first check at or after the timeout
        assert t_lost == pytest.approx(t_start + 0.1 * k, abs=CHECK_ABS_S)

    run(scenario())
