"""Time parametrisations of knots on the common clock: EXACT flies any grid step within vmax and
amax at ``tick_for`` and stays on the segments; monotone SMOOTH stays in each piece's box; the
verifier's motion maxima match finite differences (budget: < 3 s)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.global_planning.multi.cells import MOVES
from gcs.global_planning.multi.timing import (
    Parametrisation,
    step_bound_m,
    tick_for,
    trajectories,
)
from gcs.global_planning.multi.verify import motion_limits

RES = 0.5
VMAX, AMAX = 2.0, 2.0


def _knots(moves: list[int], n_vehicles: int = 1) -> np.ndarray:
    steps = MOVES[np.asarray(moves)] * RES
    path = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    return np.repeat(path[None], n_vehicles, axis=0)


moves_st = st.lists(st.integers(0, len(MOVES) - 1), min_size=1, max_size=12)


def test_tick_for_is_the_bang_bang_bound():
    step = step_bound_m(RES)
    assert tick_for(RES, VMAX, AMAX) == pytest.approx(2 * np.sqrt(step / AMAX))
    assert tick_for(RES, 0.5, 100.0) == pytest.approx(2 * step / 0.5)
    with pytest.raises(ValueError, match="amax_m_s2"):
        tick_for(RES, VMAX, 0.0)


@settings(max_examples=40, deadline=None)
@given(moves_st)
def test_exact_at_tick_for_respects_limits_and_stays_on_the_segments(moves):
    knots = _knots(moves)
    tick = tick_for(RES, VMAX, AMAX)
    (traj,) = trajectories(0.0, tick, knots, Parametrisation.EXACT)
    lim = motion_limits([traj], VMAX, AMAX)
    assert lim.violations == ()
    # Every sample of tick j lies on segment j (the planner's segment, flown in time).
    t = np.linspace(0.0, tick * len(moves), 40 * len(moves) + 1)
    p = traj.positions_at(t)
    j = np.minimum((t / tick).astype(int), len(moves) - 1)
    a, b = knots[0, j], knots[0, j + 1]
    ab = b - a
    s = np.where(np.sum(ab * ab, 1) > 0,
                 np.sum((p - a) * ab, 1) / np.maximum(np.sum(ab * ab, 1), 1e-12), 0.0)
    assert np.all((s >= -1e-9) & (s <= 1 + 1e-9))
    assert np.allclose(a + s[:, None] * ab, p, atol=1e-9)
    # The knots are reached at their ticks.
    assert np.allclose(traj.positions_at(tick * np.arange(len(moves) + 1)), knots[0])


def test_exact_reversal_peaks_exactly_at_amax():
    corner = int(np.flatnonzero(np.abs(MOVES).sum(1) == 3)[0])
    back = int(np.flatnonzero((-MOVES[corner] == MOVES).all(1))[0])
    knots = _knots([corner, back])
    tick = tick_for(RES, VMAX, AMAX)
    lim = motion_limits(trajectories(0.0, tick, knots, Parametrisation.EXACT), VMAX, AMAX)
    assert max(lim.max_acc_m_s2) == pytest.approx(AMAX)
    peak = 2 * step_bound_m(RES) / tick  # the bound is loose by ≤ amax·piece/128
    assert peak <= max(lim.max_speed_m_s) <= peak + AMAX * tick / 128
    # Half the tick fails: four times amax.
    fast = motion_limits(trajectories(0.0, tick / 2, knots, Parametrisation.EXACT), VMAX, AMAX)
    assert fast.violations == (0,)
    assert max(fast.max_acc_m_s2) == pytest.approx(4 * AMAX)


@settings(max_examples=40, deadline=None)
@given(moves_st)
def test_smooth_pieces_stay_inside_their_knots_box(moves):
    knots = _knots([*moves, 0, 0])
    tick = 0.65
    (traj,) = trajectories(0.0, tick, knots, Parametrisation.SMOOTH)
    for j in range(knots.shape[1] - 1):
        p = traj.positions_at(tick * (j + np.linspace(0, 1, 33)))
        lo = np.minimum(knots[0, j], knots[0, j + 1]) - 1e-9
        hi = np.maximum(knots[0, j], knots[0, j + 1]) + 1e-9
        assert np.all((p >= lo) & (p <= hi))


@settings(max_examples=25, deadline=None)
@given(moves_st, st.sampled_from(list(Parametrisation)))
def test_motion_limits_match_finite_differences(moves, mode):
    knots = _knots([*moves, 0])
    tick = 0.7
    (traj,) = trajectories(0.0, tick, knots, mode)
    lim = motion_limits([traj])
    dt = 1e-3
    p = traj.positions_at(np.arange(0.0, traj.t_end_s, dt))
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    # max_speed_m_s is an upper bound, loose by at most |acc|·piece/128 (pieces ≤ one tick).
    assert v.max() <= lim.max_speed_m_s[0] + 1e-9
    assert v.max() >= lim.max_speed_m_s[0] - lim.max_acc_m_s2[0] * (tick / 128 + dt) - 1e-9
    a = np.linalg.norm(np.diff(p, 2, axis=0), axis=1) / dt**2
    assert a.max() <= lim.max_acc_m_s2[0] * (1 + 1e-3) + 1e-6
