"""Tests that kill mutmut's surviving mutants of gcs/model/separation.py (docs/mutation.md):
the spec's validation and its messages, and float arithmetic on integer input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.model.separation import SeparationSpec

GOOD = {"vehicle_radius_m": 0.25, "horizontal_m": 0.8, "vertical_m": 1.5}


@pytest.mark.parametrize("field", sorted(GOOD))
@pytest.mark.parametrize("bad", [0.0, -0.5, math.inf, -math.inf, math.nan])
def test_each_field_must_be_a_positive_finite_number(field, bad):
    with pytest.raises(ValueError, match=rf"^separation {field} must be a positive number, got "):
        SeparationSpec(**{**GOOD, field: bad})


def test_horizontal_below_two_radii_is_refused_with_both_numbers():
    with pytest.raises(ValueError, match=r"^separation horizontal_m 0\.5 is below two vehicle "
                                         r"radii \(0\.6\): vehicles could touch$"):
        SeparationSpec(0.3, 0.5, 1.0)
    assert SeparationSpec(0.3, 0.6, 1.0).horizontal_m == 0.6  # exactly two radii: allowed


def test_ratio_is_computed_in_float_for_unsigned_integer_input():
    """uint8 offsets would wrap (0 − 1 = 255) if the difference were not taken in float."""
    spec = SeparationSpec(0.25, 0.8, 1.5)
    a = np.array([0, 0, 0], np.uint8)
    b = np.array([1, 0, 0], np.uint8)
    assert float(spec.ratio(a, b)) == 1 / 0.8
    assert float(spec.ratio(b, a)) == 1 / 0.8
    r, i, j = spec.pairwise_min_ratio(np.array([[0, 0, 3], [1, 0, 0], [5, 0, 0]], np.uint8))
    assert (r, i, j) == (3 / 1.5, 0, 1)  # stacked 3 m apart, 1 m aside
