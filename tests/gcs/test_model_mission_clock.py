"""gcs.model.mission_clock: plan time ↔ shared time, ordering by epoch, validation.

Budget: < 1 s.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs.model.mission_clock import MAX_EPOCH, MissionClock

seconds = st.floats(-1e7, 1e7, allow_nan=False)
epochs = st.integers(0, MAX_EPOCH)


whole_seconds = st.integers(-10**7, 10**7).map(float)  # exact in float64: sums are exact


@given(whole_seconds, whole_seconds, epochs)
def test_plan_time_starts_at_the_offset_and_runs_with_shared_time(offset_s, d_s, epoch):
    # Independent of the formula: plan time is 0 at shared time offset_s and d seconds of
    # shared time later it is d (sums of whole seconds below 2**53 are exact, so ==).
    clock = MissionClock(offset_s, epoch)
    assert clock.plan_time_s(offset_s) == 0.0
    assert clock.plan_time_s(offset_s + d_s) == d_s
    assert clock.shared_time_s(d_s) == offset_s + d_s
    assert clock.shared_time_s(0.0) == offset_s


@given(seconds, seconds, epochs)
def test_plan_time_and_shared_time_are_inverse(offset_s, t_s, epoch):
    clock = MissionClock(offset_s, epoch)
    tau = clock.plan_time_s(t_s)
    # One subtraction and one addition round each: at most 2 ulp of the largest magnitude
    # involved (|t|, |offset| ≤ 1e7, so ≤ 2 · 2**-29 ≈ 3.7e-9 s), never more.
    ulp = math.ulp(max(abs(t_s), abs(offset_s), abs(tau)))
    assert abs(clock.shared_time_s(tau) - t_s) <= 2 * ulp
    assert abs(clock.plan_time_s(clock.shared_time_s(tau)) - tau) <= 4 * ulp


def test_the_offset_moves_plan_time_zero():
    clock = MissionClock(100.0, epoch=1)
    assert clock.shared_time_s(0.0) == 100.0
    assert clock.plan_time_s(105.0) == 5.0


@given(epochs, epochs, seconds, seconds)
def test_only_a_strictly_higher_epoch_replaces_the_clock_held(a, b, offset_a, offset_b):
    held, new = MissionClock(offset_a, a), MissionClock(offset_b, b)
    assert new.replaces(held) == (b > a)
    assert new.replaces(None)
    assert not held.replaces(held)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"offset_s": math.nan}, "offset_s nan must be finite"),
    ({"offset_s": math.inf}, "offset_s inf must be finite"),
    ({"offset_s": "3"}, "offset_s '3' must be a number"),
    ({"offset_s": True}, "offset_s True must be a number"),
    ({"offset_s": 1.0, "epoch": -1}, "epoch -1 must be an int"),
    ({"offset_s": 1.0, "epoch": 2**64}, "epoch 18446744073709551616 must be an int"),
    ({"offset_s": 1.0, "epoch": 1.5}, "epoch 1.5 must be an int"),
])
def test_bad_clocks_are_value_errors_naming_field_and_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MissionClock(**kwargs)


def test_an_int_offset_is_kept_as_float_seconds():
    clock = MissionClock(7, epoch=0)
    assert isinstance(clock.offset_s, float)
    assert clock == MissionClock(7.0, epoch=0)
