"""SIPP is optimal: on small random instances with other vehicles' paths reserved, it arrives
exactly when an independent space-time search does, and its path is conflict-free by that
search's own rule (budget: ~10 s).

The oracle shares nothing with the planner but the instance: its own 26-move set and corner
rule on the occupancy array, its own conflict check (the separation spec's open cylinder,
radius ``horizontal_m`` and half-height ``vertical_m``, written here from the spec's text, not
with SeparationSpec or CellSeparation methods, and evaluated by a different formulation: the
minimum over the tick of the normalised metric max(d_h / h, |d_z| / v), in closed form), and a
breadth-first search over (cell, tick) layers that knows every other vehicle's position at
every tick (each holds its last cell for ever).
"""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.global_planning.multi.heuristic import DistanceCache
from gcs.global_planning.multi.reservations import ReservationTable
from gcs.global_planning.multi.sipp import SearchStatus, sipp
from gcs.global_planning.multi.spacetime_astar import spacetime_astar
from tests.gcs.multi_helpers import RES, SPEC, open_grid, sep

HORIZON = 40
# The separation spec's exclusion cylinder in cells (sep() has no margin).
H_CELLS = SPEC.horizontal_m / RES
V_CELLS = SPEC.vertical_m / RES
OWN_MOVES = [m for m in itertools.product((-1, 0, 1), repeat=3) if m != (0, 0, 0)]


def _metric(d0: np.ndarray, dl: np.ndarray, s: np.ndarray) -> np.ndarray:
    """max(d_h / h, |d_z| / v) of the relative offset d0 + s·dl; (N, K) for s (N, K)."""
    p = d0[:, None, :] + s[:, :, None] * dl[:, None, :]
    return np.maximum(np.hypot(p[..., 0], p[..., 1]) / H_CELLS, np.abs(p[..., 2]) / V_CELLS)


def cylinder_conflict(d0: np.ndarray, dl: np.ndarray) -> np.ndarray:
    """(N,) bool: the relative segment d0 + s·dl, s in [0, 1], enters the open cylinder.

    The metric is the max of two convex functions of s, so its minimum over [0, 1] is at an
    end, at one function's own minimiser, or where the two are equal; all are candidates.
    """
    d0 = np.asarray(d0, float).reshape(-1, 3)
    dl = np.asarray(dl, float).reshape(-1, 3)
    a, b = d0[:, :2], dl[:, :2]
    bb = np.sum(b * b, axis=1)
    ab = np.sum(a * b, axis=1)
    aa = np.sum(a * a, axis=1)
    z0, dz = d0[:, 2], dl[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_h = np.where(bb > 0, -ab / bb, 0.0)  # nearest horizontally
        s_z = np.where(dz != 0, -z0 / dz, 0.0)  # level
        # Equal: v^2 |a + s b|^2 = h^2 (z0 + s dz)^2, a quadratic q2 s^2 + q1 s + q0 = 0.
        q2 = V_CELLS**2 * bb - H_CELLS**2 * dz * dz
        q1 = 2 * (V_CELLS**2 * ab - H_CELLS**2 * z0 * dz)
        q0 = V_CELLS**2 * aa - H_CELLS**2 * z0 * z0
        disc = np.sqrt(np.maximum(q1 * q1 - 4 * q2 * q0, 0.0))
        lin = np.where(q1 != 0, -q0 / q1, 0.0)
        r1 = np.where(q2 != 0, (-q1 + disc) / (2 * q2), lin)
        r2 = np.where(q2 != 0, (-q1 - disc) / (2 * q2), lin)
    cand = np.stack([np.zeros_like(z0), np.ones_like(z0), s_h, s_z, r1, r2], axis=1)
    cand = np.clip(np.nan_to_num(cand), 0.0, 1.0)
    return _metric(d0, dl, cand).min(axis=1) < 1.0


def static_moves(occ: np.ndarray) -> dict[tuple[int, int, int], np.ndarray]:
    """For each move, (nx, ny, nz) bool: from this cell the move's whole box of cells is free."""
    free = np.pad(~occ, 1, constant_values=False)
    nx, ny, nz = occ.shape
    out = {}
    for m in OWN_MOVES:
        ok = ~occ.copy()
        for e in itertools.product(*[(0, v) if v else (0,) for v in m]):
            ok &= free[1 + e[0]:1 + e[0] + nx, 1 + e[1]:1 + e[1] + ny, 1 + e[2]:1 + e[2] + nz]
        out[m] = ok
    return out


def _at(path: list, t: int) -> np.ndarray:
    return np.array(path[min(t, len(path) - 1)])


def _hits(cells: np.ndarray, moves: np.ndarray, others: list, t: int) -> np.ndarray:
    """(N,) bool: moving cells -> cells + moves during tick t conflicts with another vehicle."""
    bad = np.zeros(len(cells), bool)
    for path in others:
        p0, p1 = _at(path, t), _at(path, t + 1)
        bad |= cylinder_conflict(cells - p0, moves - (p1 - p0))
    return bad


def earliest_arrival(occ: np.ndarray, others: list, start: tuple, goal: tuple,
                     horizon: int) -> int | None:
    """First tick <= horizon at which the vehicle can be at ``goal`` and stay there for ever;
    None if there is none (also when ``start`` is taken at tick 0)."""
    ok = static_moves(occ)
    quiet = max(len(p) for p in others)  # from here on every other vehicle holds still
    goal_a = np.array([goal])

    def can_stay(t: int) -> bool:
        return not any(_hits(goal_a, np.zeros((1, 3)), others, k)[0]
                       for k in range(t, max(t, quiet) + 1))

    at_0 = np.array([o[0] for o in others])
    if cylinder_conflict(np.array(start) - at_0, np.zeros_like(at_0)).any():
        return None  # the start is inside someone's cylinder at tick 0
    layer = np.array([start])
    for t in range(horizon + 1):
        if (layer == goal_a).all(axis=1).any() and can_stay(t):
            return t
        if t == horizon:
            return None
        cand_c, cand_m = [layer], [np.zeros_like(layer)]  # waits
        for m in OWN_MOVES:
            keep = ok[m][layer[:, 0], layer[:, 1], layer[:, 2]]
            cand_c.append(layer[keep])
            cand_m.append(np.tile(np.array(m), (int(keep.sum()), 1)))
        c, m = np.vstack(cand_c), np.vstack(cand_m)
        good = ~_hits(c, m, others, t)
        layer = np.unique(c[good] + m[good], axis=0)
        if len(layer) == 0:
            return None
    return None


def conflict_free(occ: np.ndarray, others: list, cells: list) -> bool:
    """Every step is a wait or a statically allowed 26-move, no tick conflicts, and the last
    cell can be held for ever."""
    ok = static_moves(occ)
    quiet = max(len(p) for p in others)
    full = list(cells) + [cells[-1]] * max(0, quiet - len(cells) + 2)
    for t, (a, b) in enumerate(itertools.pairwise(full)):
        m = tuple(int(v) for v in np.subtract(b, a))
        if m != (0, 0, 0) and (m not in ok or not ok[m][a]):
            return False
        if _hits(np.array([a]), np.array([m]), others, t)[0]:
            return False
    return True


def _random_walk(rng, occ, start, steps):
    ok = static_moves(occ)
    moves = OWN_MOVES + [(0, 0, 0)] * 4
    path = [start]
    for _ in range(steps):
        for _ in range(20):
            m = moves[rng.integers(len(moves))]
            if m == (0, 0, 0) or ok[m][path[-1]]:
                path.append(tuple(int(a + b) for a, b in zip(path[-1], m, strict=True)))
                break
        else:
            path.append(path[-1])
    return path


def _instance(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((9, 9, 5)) < 0.15
    grid = open_grid(9, 9, 5, occ)
    free = [tuple(int(v) for v in c) for c in np.argwhere(~occ)]
    pick = rng.choice(len(free), 2 + 3, replace=False)
    start, goal = free[pick[0]], free[pick[1]]
    table = ReservationTable(grid, sep())
    others = [_random_walk(rng, occ, free[pick[2 + a]], int(rng.integers(3, 15)))
              for a in range(3)]
    for a, path in enumerate(others):
        table.add_path(a, path)
    return occ, grid, table, others, start, goal


def test_the_cylinder_check_on_hand_cases():
    """Vertex, swap, crossing, rim and stacked cases (cells; h = 1.6, v = 3)."""
    cases = [
        ((0, 0, 0), (0, 0, 0), True),  # same cell
        ((2, 0, 0), (0, 0, 0), False),  # 2 cells apart > 1.6
        ((1, 1, 0), (0, 0, 0), True),  # sqrt 2 < 1.6
        ((0, 0, 3), (0, 0, 0), False),  # 3 cells above: |dz| = v, not inside the open cylinder
        ((0, 0, 2), (0, 0, 0), True),
        ((1, 0, 0), (-2, 0, 0), True),  # swap: passes through 0
        ((1, 1, 0), (-2, -2, 0), True),  # diagonal crossing
        ((2, 1, 0), (0, -2, 0), False),  # passes at x = 2 > 1.6
        ((2, 0, 0), (-1, 0, 0), True),  # ends 1 apart
        ((0, 0, 4), (0, 0, -1), False),  # ends at |dz| = 3
        ((0, 0, 4), (0, 0, -2), True),
        ((2, 2, 4), (-2, -2, -2), True),  # both windows overlap at s ~ 0.6
        ((2, 2, 5), (-2, -2, -2), False),  # |dz| < 3 needs s > 1
    ]
    for d0, dl, want in cases:
        assert cylinder_conflict(np.array(d0), np.array(dl))[0] == want, (d0, dl)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 100_000), exact_h=st.booleans())
def test_sipp_arrives_when_the_independent_search_does(seed, exact_h):
    occ, grid, table, others, start, goal = _instance(seed)
    h = DistanceCache(grid).field(grid.flat(goal)) if exact_h else None
    a = sipp(grid, table, start, goal, horizon=HORIZON, heuristic=h, max_expansions=10**6)
    want = earliest_arrival(occ, others, start, goal, HORIZON)
    assert a.found == (want is not None), (a.status, want)
    if a.found:
        assert a.arrival == want
        assert a.cells[0] == start
        assert a.cells[-1] == goal
        assert conflict_free(occ, others, a.cells)
    else:
        assert a.status in (SearchStatus.NO_PATH, SearchStatus.START_BLOCKED)
    # The planner's own peer (explicit waits) must agree with the oracle too.
    b = spacetime_astar(grid, table, start, goal, horizon=HORIZON, heuristic=h,
                        max_expansions=10**6)
    assert b.found == a.found
    if b.found:
        assert b.arrival == want
        assert conflict_free(occ, others, b.cells)


def test_the_oracle_sees_waits_and_detours_on_a_corridor():
    """One corridor: vehicle 0 parks on it for 30 ticks, then leaves; the earliest plan waits
    and then follows it. The oracle, SIPP and the hand count agree; SIPP's path is conflict-free."""
    occ = np.ones((12, 3, 1), bool)
    occ[:, 1, 0] = False
    grid = open_grid(12, 3, 1, occ)
    park = [(3, 1, 0)] * 30 + [(x, 1, 0) for x in range(4, 12)]
    table = ReservationTable(grid, sep())
    table.add_path(0, park)
    want = earliest_arrival(occ, [park], (0, 1, 0), (8, 1, 0), 200)
    # Vehicle 0 reaches x = 11 at tick 37; ours must stay 2 cells behind it, so it can be at
    # x = 8 no earlier than when vehicle 0 is at x >= 10 (tick 36) and must not be passed.
    assert want == 36
    a = sipp(grid, table, (0, 1, 0), (8, 1, 0), horizon=200)
    assert a.arrival == want
    assert conflict_free(occ, [park], a.cells)


def test_sipp_expands_far_fewer_states_when_it_must_wait():
    # A long wait at the start: vehicle 0 parks on the only exit for 30 ticks, then leaves.
    occ = np.ones((12, 3, 1), bool)
    occ[:, 1, 0] = False
    grid = open_grid(12, 3, 1, occ)
    table = ReservationTable(grid, sep())
    table.add_path(0, [(3, 1, 0)] * 30 + [(4, 1, 0), (5, 1, 0), (6, 1, 0), (7, 1, 0),
                                          (8, 1, 0), (9, 1, 0), (10, 1, 0), (11, 1, 0)])
    a = sipp(grid, table, (0, 1, 0), (8, 1, 0), horizon=200)
    b = spacetime_astar(grid, table, (0, 1, 0), (8, 1, 0), horizon=200)
    assert a.found
    assert b.found
    assert a.arrival == b.arrival > 30
    assert a.expansions * 3 < b.expansions
