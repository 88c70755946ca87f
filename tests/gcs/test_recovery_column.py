"""A vehicle heard again lands only through a clear column.

- ``SeparationSpec.under`` against a brute-force oracle: descend the vehicle in 1 mm steps and
  compute each pair's ratio with the spec's rule written again here (max(d_h/h, |dz|/v));
  "under" must hold exactly when the descent passes the other's level inside the spec
  (ratio < 1 where their vertical offset changes sign).
- ``wait_column_clear`` on the virtual loop: it holds while another vehicle is below, returns
  once it has moved away, and gives up with ColumnBlocked after its timeout.

Budget: < 5 s.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.mission.recovery import (
    RECOVER_CLEAR_TIMEOUT_S,
    ColumnBlocked,
    vehicles_under,
    wait_column_clear,
)
from gcs.model.separation import SeparationSpec
from gcs.testing import run

SPEC = SeparationSpec(0.25, 0.8, 1.5)


def descent_passes_inside_the_spec(own, other, h=0.8, v=1.5, step=0.001, depth=12.0) -> bool:
    """Descend ``own`` (NED: z grows) in ``step`` metres: does it pass the other's level
    (their vertical offset changes sign) at a ratio below 1 — through the other's column?"""
    z = np.arange(own[2], own[2] + depth, step)
    d_h = np.hypot(other[0] - own[0], other[1] - own[1])
    ratio = np.maximum(d_h / h, np.abs(other[2] - z) / v)
    crossing = np.nonzero(np.diff(np.sign(other[2] - z)) != 0)[0]
    return bool(crossing.size and ratio[crossing[0]] < 1.0)


coord = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(own=st.tuples(coord, coord, st.floats(-8.0, -1.0)),
       other=st.tuples(coord, coord, st.floats(-9.0, 0.0)))
def test_under_is_exactly_the_pairs_a_vertical_descent_passes_inside_the_spec(own, other):
    own, other = np.array(own), np.array(other)
    d_h = np.hypot(*(other[:2] - own[:2]))
    # Away from the two boundaries (within 2 mm), where a 1 mm descent grid decides nothing.
    if abs(d_h - SPEC.horizontal_m) < 2e-3 or abs(other[2] - own[2]) < 2e-3:
        return
    assert bool(SPEC.under(own, other[None])[0]) == descent_passes_inside_the_spec(own, other)


def test_under_ignores_unknown_positions():
    assert not SPEC.under(np.zeros(3), np.array([[np.nan, 0.0, 1.0]]))[0]


@dataclass
class Snap:
    pos_ned_m: np.ndarray
    has_position: bool = True


class Telemetry:
    def __init__(self, positions: dict[int, list[float]]) -> None:
        self.pos = {s: np.array(p, float) for s, p in positions.items()}

    def snapshot(self, sysid: int):
        return Snap(self.pos[sysid]) if sysid in self.pos else None


class Link:
    def __init__(self, positions) -> None:
        self.telemetry = Telemetry(positions)


def test_vehicles_under_lists_only_the_ones_below_within_the_extent():
    link = Link({1: [0, 0, -5], 2: [0.5, 0, -3], 3: [0.9, 0, -3], 4: [0, 0.3, -7], 5: [0, 0, 0]})
    # 2 below and 0.5 m across; 3 below but 0.9 m across; 4 above; 5 on the ground below.
    assert vehicles_under(link, 1, [1, 2, 3, 4, 5], SPEC) == [2, 5]


def test_the_vehicle_holds_until_the_one_below_moves_away():
    link = Link({1: [0, 0, -6], 2: [0.2, 0, -2]})

    async def scenario() -> float:
        loop = asyncio.get_running_loop()
        start = loop.time()

        async def move_away() -> None:
            await asyncio.sleep(7.0)
            link.telemetry.pos[2] = np.array([3.0, 0, -2])

        mover = asyncio.ensure_future(move_away())
        await wait_column_clear(link, 1, [1, 2], SPEC)
        await mover
        return loop.time() - start

    waited = run(scenario())
    assert 7.0 <= waited <= 7.0 + 0.25 + 1e-9  # released at the first look after it moved


def test_a_column_that_never_clears_gives_up_with_the_vehicles_named():
    link = Link({1: [0, 0, -6], 2: [0.2, 0, -2]})
    with pytest.raises(ColumnBlocked, match=r"vehicles \[2\] stayed below"):
        run(wait_column_clear(link, 1, [1, 2], SPEC), timeout_s=RECOVER_CLEAR_TIMEOUT_S + 10)
