"""Formation slot assignment: Hungarian is the brute-force minimum of total squared distance;
fixed is the identity; bad input is a clear error (budget: < 1 s)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.global_planning.multi.assignment import AssignmentError, AssignmentRule, assign


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6))
def test_hungarian_is_the_brute_force_minimum(seed, n):
    rng = np.random.default_rng(seed)
    p, s = rng.uniform(-10, 10, (n, 3)), rng.uniform(-10, 10, (n, 3))
    a = assign(p, s)
    best = min(sum(float(np.sum((p[k] - s[perm[k]]) ** 2)) for k in range(n))
               for perm in itertools.permutations(range(n)))
    assert a.cost_m2 == pytest.approx(best)
    assert sorted(a.slot_of.tolist()) == list(range(n))
    assert np.allclose(a.targets(s), s[a.slot_of])


def test_squared_distances_uncross_a_swap():
    p = np.array([[0.0, 0, -2], [0.0, 4, -2]])
    s = np.array([[10.0, 4, -2], [10.0, 0, -2]])
    assert assign(p, s).slot_of.tolist() == [1, 0]
    fixed = assign(p, s, AssignmentRule.FIXED)
    assert fixed.slot_of.tolist() == [0, 1]
    assert fixed.cost_m2 > assign(p, s).cost_m2


def test_bad_input_names_the_problem():
    with pytest.raises(AssignmentError, match="3 vehicles but 2 slots"):
        assign(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(AssignmentError, match="non-finite"):
        assign(np.full((2, 3), np.nan), np.zeros((2, 3)))
    with pytest.raises(AssignmentError, match="shape"):
        assign(np.zeros((2, 2)), np.zeros((2, 3)))
