"""gcs.bench.stats.percentiles against NumPy, and the benches' own summaries through it.

Budget: about 2 s (mostly importing the bench modules; no benchmark is run).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.bench import global_planning, link, mpc, multi, sim
from gcs.bench.stats import MAX, MEDIAN, MIN, P50_P99, OnEmpty, percentiles

SAMPLES = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]  # sorted: 1 1 2 3 4 5 6 9


def _random(n: int = 101, seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).lognormal(-7.0, 1.5, n)


def test_statistics_equal_numpy_exactly_in_key_order():
    a = _random()
    got = percentiles(a, {"lo": MIN, "med": MEDIAN, "p50": 50, "p90": 90, "p99": 99, "top": 100,
                          "hi": MAX})
    assert list(got) == ["lo", "med", "p50", "p90", "p99", "top", "hi"]
    assert got == {"lo": float(a.min()), "med": float(np.median(a)),
                   "p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
                   "p99": float(np.percentile(a, 99)), "top": float(np.percentile(a, 100)),
                   "hi": float(a.max())}
    assert all(type(v) is float for v in got.values())


def test_default_keys_and_literal_values():
    # Linear interpolation: p99 sits at index 0.99 * 7 = 6.93 between 6 and 9.
    got = percentiles(SAMPLES)
    assert list(got) == list(P50_P99) == ["p50", "p99"]
    assert got["p50"] == 3.5
    assert got["p99"] == pytest.approx(8.79, abs=1e-12)


def test_scale_multiplies_each_statistic():
    a = _random()
    got = percentiles(a, {"median": MEDIAN, "p99": 99, "max": MAX}, scale=1e3)
    assert got == {"median": float(np.median(a)) * 1e3, "p99": float(np.percentile(a, 99)) * 1e3,
                   "max": float(a.max()) * 1e3}
    # Quantiles commute with a positive scale, up to floating-point rounding.
    assert got["p99"] == pytest.approx(float(np.percentile(a * 1e3, 99)), rel=1e-12)


def test_ndigits_rounds_with_python_round_and_not_the_count():
    a = _random()
    got = percentiles(a, scale=1e6, ndigits=4, count_key="n")
    assert got == {"p50": round(float(np.percentile(a, 50)) * 1e6, 4),
                   "p99": round(float(np.percentile(a, 99)) * 1e6, 4), "n": 101}
    assert type(got["n"]) is int
    # 2.675 is stored as 2.67499999...: Python's round gives 2.67 (np.round would give 2.68).
    assert percentiles([2.675], {"m": MEDIAN}, ndigits=2) == {"m": 2.67}


def test_count_key_counts_samples():
    assert percentiles(SAMPLES, {"m": MEDIAN}, count_key="repeats") == {"m": 3.5, "repeats": 8}


def test_empty_input_per_policy():
    with pytest.raises(ValueError, match="no samples for p50, p99"):
        percentiles([])
    assert percentiles([], {"median": MEDIAN, "p99": 99}, on_empty=OnEmpty.NONE) == {
        "median": None, "p99": None}
    assert percentiles(np.array([]), {"median": MEDIAN, "p99": 99}, count_key="n",
                       on_empty=OnEmpty.NONE) == {"median": None, "p99": None, "n": 0}
    assert percentiles([], count_key="n", on_empty=OnEmpty.COUNT_ONLY) == {"n": 0}


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"values": [[1.0, 2.0]]}, r"1-D, got shape \(1, 2\)"),
    ({"values": [1.0], "keys": {"p101": 101}}, "'p101' must be a percentile in"),
    ({"values": [1.0], "keys": {"mean": "mean"}}, "'mean' must be a percentile in"),
    ({"values": [1.0], "keys": {"bad": float("nan")}}, "'bad' must be a percentile in"),
    ({"values": [], "keys": {"p-1": -1}, "on_empty": OnEmpty.NONE}, "'p-1' must be"),
    ({"values": [1.0], "keys": {}}, "no statistics asked for"),
    ({"values": [], "on_empty": OnEmpty.COUNT_ONLY}, "COUNT_ONLY needs a count_key"),
])
def test_bad_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        percentiles(**kwargs)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=40))
def test_property_ordered_and_equal_to_numpy(xs):
    got = percentiles(xs, {"lo": MIN, "p1": 1, "med": MEDIAN, "p99": 99, "hi": MAX})
    assert got["lo"] <= got["p1"] <= got["p99"] <= got["hi"]
    assert got["lo"] <= got["med"] <= got["hi"]
    assert got["p99"] == float(np.percentile(np.asarray(xs), 99))


# --- the benches' own summaries, for a fixed input, against dicts written out with NumPy ------


def _same(got: dict, expected: dict) -> None:
    """Same keys in the same order and the same JSON text (so the same floats, bit for bit)."""
    assert list(got) == list(expected)
    assert json.dumps(got) == json.dumps(expected)


def test_link_pcts_unchanged():
    a = np.asarray(SAMPLES) * 1e-3
    _same(link._pcts(SAMPLES, 1e-3), {"p50": round(float(np.percentile(a, 50)), 4),
                                      "p99": round(float(np.percentile(a, 99)), 4), "n": 8})
    _same(link._pcts(SAMPLES), {"p50": 3.5, "p99": round(float(np.percentile(SAMPLES, 99)), 4),
                                "n": 8})
    _same(link._pcts([], 1e3), {"n": 0})


def test_mpc_stats_ms_unchanged():
    s = _random(57, seed=11)
    _same(mpc._stats_ms(s), {"p50": float(np.median(s) * 1e3),
                             "p99": float(np.percentile(s, 99) * 1e3),
                             "max": float(s.max() * 1e3), "n": 57})


def test_multi_stats_unchanged():
    _same(multi._stats(SAMPLES), {"median": float(np.median(SAMPLES)),
                                  "p99": float(np.percentile(SAMPLES, 99)), "n": 8})
    _same(multi._stats([]), {"median": None, "p99": None, "n": 0})


def test_global_planning_pct_unchanged():
    a = np.asarray(SAMPLES)
    _same(global_planning._pct(SAMPLES), {"median": float(np.median(a)),
                                          "p99": float(np.percentile(a, 99)),
                                          "min": 1.0, "max": 9.0})
    _same(global_planning._pct([]), {"median": None, "p99": None, "min": None, "max": None})


def test_sim_stats_us_keeps_numpy_rounding():
    s = _random(33, seed=5)
    med, p99 = np.median(s), np.percentile(s, 99)
    _same(sim._stats_us(s, 7), {"median_us": float(np.round(med * 1e6, 2)),
                                "p99_us": float(np.round(p99 * 1e6, 2)),
                                "per_vehicle_median_us": float(np.round(med * 1e6 / 7, 3)),
                                "samples": 33})
    # A half-way case where NumPy's rounding (which sim always had) and Python's differ.
    # 2.675e-6 s * 1e6 prints as 2.675: np.round gives 2.68, round() gives 2.67.
    got = sim._stats_us(np.array([2.675e-6]), 1)
    assert got["median_us"] == 2.68 == float(np.round(2.675e-6 * 1e6, 2))
    assert round(2.675e-6 * 1e6, 2) == 2.67
