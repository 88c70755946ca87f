"""Space-time reservation table on the common clock (see :mod:`.cells` for the conflict rule).

Time is counted in *half-ticks*: ``2k`` is the instant of tick ``k`` and ``2k + 1`` the open
interval between ticks ``k`` and ``k + 1``. A reserved path marks, per cell,

- at ``2k`` the cells a stationary vehicle may not occupy at that instant (the footprint of the
  separation cylinder around the path's cell), and
- at ``2k + 1`` the cells where a vehicle *waiting* through the tick would be hit by the reserved
  vehicle's move during it (the cylinder swept along the move, computed exactly).

From these marks come each cell's *safe intervals* (maximal tick ranges a vehicle can stay in
it). A vehicle that *moves* during a tick is checked exactly against every reserved vehicle near
it at that tick (:meth:`ReservationTable.move_check`), which excludes vertex, swap, crossing and
rim-clipping conflicts. A path's last cell is held for ever (the vehicle waits at its goal).

Moving obstacles with known scripted paths are reserved too (:class:`ObstacleLayer`): the cells
within reach of the obstacle during a tick (inflated by the vehicle radius, the margin, the
half-move and the obstacle's own travel between samples) are unusable for waits and moves.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gcs.global_planning.multi.cells import MOVE_OF, MOVES, SQRT3, CellSeparation, MultiGrid
from gcs.model.world import MovingObstacle

INF = 1 << 60  # "for ever", in ticks or half-ticks
TICK_BITS = 22  # move_block keys are (flat << TICK_BITS) | tick
MOVE_OK, MOVE_BLOCKED, MOVE_BLOCKED_FOREVER = 0, 1, 2

try:  # numba is a declared dependency (see pyproject); without it the check runs slowly.
    import numba

    _jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - exercised only where numba is missing
    def _jit(fn):
        return fn
_MOVE_T = [tuple(int(v) for v in m) for m in MOVES]
Cell = tuple[int, int, int]


def _runs(flat: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compress (flat, half-tick) marks into per-cell runs of consecutive half-ticks."""
    if len(flat) == 0:
        e = np.zeros(0, np.int64)
        return e, e, e
    order = np.lexsort((half, flat))
    f, h = flat[order], half[order]
    keep = np.ones(len(f), bool)
    keep[1:] = (f[1:] != f[:-1]) | (h[1:] != h[:-1])
    f, h = f[keep], h[keep]
    new = np.ones(len(f), bool)
    new[1:] = (f[1:] != f[:-1]) | (h[1:] != h[:-1] + 1)
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], len(f)) - 1
    return f[starts], h[starts], h[ends]


@_jit
def check_move(x, y, z, ax, ay, az, k, ent, cnt, n_ticks, holds, n_holds, tab, rh, rz, w, t):
    """The exact move check of :meth:`ReservationTable.move_check` over all reserved rows."""
    for i in range(n_holds):
        dx, dy, dz = holds[i, 0] - x, holds[i, 1] - y, holds[i, 2] - z
        if -rh <= dx <= rh and -rh <= dy <= rh and -rz <= dz <= rz and holds[i, 3] <= k:
            key = (((dx + rh) * w + dy + rh) * t + dz + rz) * 125 \
                + (2 - ax) * 25 + (2 - ay) * 5 + 2 - az
            if tab[key]:
                return MOVE_BLOCKED_FOREVER
    if k < n_ticks:
        for i in range(cnt[k]):
            dx, dy, dz = ent[k, i, 0] - x, ent[k, i, 1] - y, ent[k, i, 2] - z
            if -rh <= dx <= rh and -rh <= dy <= rh and -rz <= dz <= rz:
                key = (((dx + rh) * w + dy + rh) * t + dz + rz) * 125 \
                    + (ent[k, i, 3] - ax + 2) * 25 + (ent[k, i, 4] - ay + 2) * 5 \
                    + ent[k, i, 5] - az + 2
                if tab[key]:
                    return MOVE_BLOCKED
    return MOVE_OK


def _free_intervals(marks: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Tick ranges [a, b] whose half-ticks 2a … 2b avoid every (h0, h1) run of ``marks``."""
    out: list[tuple[int, int]] = []
    free_from = 0
    for h0, h1 in sorted(marks):
        if h0 > free_from:
            a, b = (free_from + 1) // 2, (h0 - 1) // 2
            if a <= b:
                out.append((a, b))
        free_from = max(free_from, h1 + 1)
        if free_from >= INF:
            break
    if free_from < INF:
        out.append(((free_from + 1) // 2, INF))
    return out


def _in_grid(cells: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    return np.all((cells >= 0) & (cells < np.array(shape)), axis=1)


def _flat(cells: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    _, ny, nz = shape
    return (cells[:, 0] * ny + cells[:, 1]) * nz + cells[:, 2]


@dataclass(frozen=True)
class ObstacleLayer:
    """Moving obstacles reserved on the leg's clock: tick ``k`` is at ``t0_s + k·tick_s``.

    ``marks`` maps a flat cell to its blocked half-tick runs; ``move_block`` holds
    ``(flat << 22) | k`` for cells no move may start or end in during tick ``k``. Ticks at or
    beyond ``horizon_ticks`` are not reserved (the planner must stay within the horizon).
    """

    marks: dict[int, list[tuple[int, int]]]
    move_block: frozenset[int]
    horizon_ticks: int
    cache: dict[int, list[tuple[int, int]]] = field(default_factory=dict, repr=False,
                                                    compare=False)

    @classmethod
    def empty(cls) -> ObstacleLayer:
        return cls({}, frozenset(), 0)

    @classmethod
    def build(cls, grid: MultiGrid, moving: Sequence[MovingObstacle], clearance_m: float,
              t0_s: float, tick_s: float, horizon_ticks: int,
              samples_per_tick: int = 4) -> ObstacleLayer:
        """Reserve ``moving`` for ``horizon_ticks`` ticks of ``tick_s`` s from ``t0_s``, keeping
        vehicle centres ``clearance_m`` (``SeparationSpec.clearance_m(margin)``) from them."""
        if not moving or horizon_ticks <= 0:
            return cls.empty()
        if horizon_ticks >= 1 << TICK_BITS:
            raise ValueError(f"obstacle horizon {horizon_ticks} ticks is too long")
        res = grid.resolution_m
        origin = grid.voxels.origin_ned_m
        shape = np.array(grid.shape)
        flats, ticks, blocks = [], [], []
        for ob in moving:
            step_m = ob.speed_m_s * tick_s / samples_per_tick
            pad = clearance_m + 0.5 * SQRT3 * res + 0.5 * step_m
            n_s = samples_per_tick
            times = t0_s + tick_s * np.arange(horizon_ticks * n_s + 1) / n_s
            for k in range(horizon_ticks):
                shapes = [ob.shape_at(float(t)) for t in times[k * n_s:(k + 1) * n_s + 1]]
                boxes = [sh.aabb() for sh in shapes]
                lo = np.min([b[0] for b in boxes], axis=0)
                hi = np.max([b[1] for b in boxes], axis=0)
                i_lo = np.maximum(np.floor((lo - pad - origin) / res - 0.5), 0).astype(int)
                i_hi = np.minimum(np.ceil((hi + pad - origin) / res - 0.5), shape - 1).astype(int)
                if np.any(i_hi < i_lo):
                    continue
                ax = [np.arange(i_lo[a], i_hi[a] + 1) for a in range(3)]
                cells = np.array(np.meshgrid(*ax, indexing="ij")).reshape(3, -1).T
                centres = grid.centres(cells)
                near = np.zeros(len(cells), bool)
                for sh in shapes:
                    near |= sh.signed_distance(centres) < pad
                f = _flat(cells[near], grid.shape)
                blocks.append((f << TICK_BITS) | k)
                flats.append(f)
                ticks.append(np.full(len(f), k, np.int64))
        marks: dict[int, list[tuple[int, int]]] = {}
        if flats:
            # A run of ticks k0..k1 blocks the half-ticks 2·k0 … 2·k1 + 2.
            f, k0, k1 = _runs(np.concatenate(flats), np.concatenate(ticks))
            for a, b, c in zip(f.tolist(), (2 * k0).tolist(), (2 * k1 + 2).tolist(), strict=True):
                marks.setdefault(a, []).append((b, c))
        block = frozenset(np.concatenate(blocks).tolist()) if blocks else frozenset()
        return cls(marks, block, horizon_ticks)


class ReservationTable:
    """Reserved space-time paths of some vehicles on ``grid`` under the rule ``sep``."""

    def __init__(self, grid: MultiGrid, sep: CellSeparation,
                 obstacles: ObstacleLayer | None = None) -> None:
        self.grid = grid
        self.sep = sep
        self.obstacles = obstacles or ObstacleLayer.empty()
        self._marks: dict[int, list[tuple[int, int]]] = {}
        self._cache: dict[int, list[tuple[int, int]]] = {}
        # Exact move checks scan every reserved vehicle of a tick (numba kernel below):
        # _ent[k, i] = (x, y, z, mx, my, mz) of the i-th vehicle moving/waiting in tick k,
        # _holds[i] = (x, y, z, t_hold) of a vehicle holding its goal from tick t_hold on.
        self._ent = np.zeros((64, 16, 7), np.int32)  # column 6: the agent
        self._cnt = np.zeros(64, np.int32)
        self._n_ticks = 0
        self._holds = np.zeros((16, 4), np.int32)
        self._n_holds = 0
        self._tab = np.frombuffer(sep.table, np.uint8)
        self.paths: dict[int, tuple[int, list[Cell]]] = {}
        # Start cells of vehicles not planned yet, held for their first ticks (reserve_start).
        self._pending: dict[int, tuple[list[int], int]] = {}
        self._pending_marks: dict[int, dict[int, tuple[int, int]]] = {}

    @property
    def last_tick(self) -> int:
        """After this tick only holds (stationary vehicles) and no obstacles remain reserved."""
        return max(self._n_ticks, self.obstacles.horizon_ticks)

    # ---- reserving -------------------------------------------------------------------------
    def add_path(self, agent: int, cells: Sequence[Cell], t0: int = 0) -> None:
        """Reserve ``cells[k]`` at tick ``t0 + k`` (consecutive cells are equal or 26-adjacent),
        then the last cell for ever."""
        if agent in self.paths:
            raise ValueError(f"agent {agent} already has a reserved path")
        p = np.asarray(cells, np.int64).reshape(-1, 3)
        moves = np.diff(p, axis=0)
        if len(moves) and np.abs(moves).max() > 1:
            raise ValueError(f"agent {agent}: path has a jump of more than one cell")
        self.paths[agent] = (t0, [tuple(int(x) for x in c) for c in p])
        sep, shape = self.sep, self.grid.shape
        n_moves = len(moves)
        parts_c, parts_h = [], []
        if n_moves:
            fp = p[:n_moves, None, :] + sep.footprint[None, :, :]
            parts_c.append(fp.reshape(-1, 3))
            parts_h.append(np.repeat(2 * (t0 + np.arange(n_moves)), len(sep.footprint)))
            m_idx = np.array([MOVE_OF[tuple(int(x) for x in m)] for m in moves])
            for mi in np.unique(m_idx):
                ks = np.flatnonzero(m_idx == mi)
                sw = sep.sweep[mi]
                parts_c.append((p[ks, None, :] + sw[None, :, :]).reshape(-1, 3))
                parts_h.append(np.repeat(2 * (t0 + ks) + 1, len(sw)))
        touched: list[int] = []
        if parts_c:
            c = np.vstack(parts_c)
            h = np.concatenate(parts_h)
            ok = _in_grid(c, shape)
            f, h0, h1 = _runs(_flat(c[ok], shape), h[ok])
            for a, b, e in zip(f.tolist(), h0.tolist(), h1.tolist(), strict=True):
                self._marks.setdefault(a, []).append((b, e))
                touched.append(a)
        hold = p[-1][None, :] + sep.footprint
        hold = hold[_in_grid(hold, shape)]
        t_end = t0 + n_moves
        for a in _flat(hold, shape).tolist():
            self._marks.setdefault(a, []).append((2 * t_end, INF))
            touched.append(a)
        for a in touched:
            self._cache.pop(a, None)
        # Rows for the exact move checks.
        if n_moves:
            ticks = t0 + np.arange(n_moves)
            self._grow(t_end, 0)
            self._grow(t_end, int(self._cnt[ticks].max()) + 1)
            rows = self._cnt[ticks]
            self._ent[ticks, rows, :3] = p[:n_moves]
            self._ent[ticks, rows, 3:6] = moves
            self._ent[ticks, rows, 6] = agent
            self._cnt[ticks] += 1
            self._n_ticks = max(self._n_ticks, t_end)
        if self._n_holds == len(self._holds):
            self._holds = np.vstack([self._holds, np.zeros_like(self._holds)])
        self._holds[self._n_holds] = (*p[-1], t_end)
        self._n_holds += 1

    def reserve_start(self, agent: int, cell: Cell, ticks: int) -> None:
        """Hold ``cell`` for ``agent`` (not planned yet) during ticks 0 … ``ticks``, so that
        vehicles planned before it do not sweep past its start before it can leave."""
        if agent in self._pending or agent in self.paths:
            raise ValueError(f"agent {agent} already has a reservation")
        sep, shape = self.sep, self.grid.shape
        fp = np.asarray(cell, np.int64)[None, :] + sep.footprint
        flats = _flat(fp[_in_grid(fp, shape)], shape).tolist()
        for f in flats:
            self._pending_marks.setdefault(f, {})[agent] = (0, 2 * ticks)
            self._cache.pop(f, None)
        self._grow(ticks, 0)
        ks = np.arange(ticks)
        self._grow(ticks, int(self._cnt[ks].max()) + 1)
        rows = self._cnt[ks]
        self._ent[ks, rows] = (*cell, 0, 0, 0, agent)
        self._cnt[ks] += 1
        self._n_ticks = max(self._n_ticks, ticks)
        self._pending[agent] = (flats, ticks)

    def release_start(self, agent: int) -> None:
        """Drop ``agent``'s start hold (before planning it); no-op without one."""
        got = self._pending.pop(agent, None)
        if got is None:
            return
        flats, ticks = got
        for f in flats:
            self._pending_marks[f].pop(agent, None)
            self._cache.pop(f, None)
        for k in range(ticks):
            n = int(self._cnt[k])
            hit = np.flatnonzero(self._ent[k, :n, 6] == agent)
            for i in hit[::-1]:
                self._ent[k, i] = self._ent[k, n - 1]
                n -= 1
            self._cnt[k] = n

    def _grow(self, n_ticks: int, per_tick: int) -> None:
        t_cap, n_cap, _ = self._ent.shape
        if n_ticks <= t_cap and per_tick <= n_cap:
            return
        t_new, n_new = max(t_cap, 2 * n_ticks), max(n_cap, 2 * per_tick)
        ent = np.zeros((t_new, n_new, 7), np.int32)
        ent[:t_cap, :n_cap] = self._ent
        cnt = np.zeros(t_new, np.int32)
        cnt[:t_cap] = self._cnt
        self._ent, self._cnt = ent, cnt

    # ---- queries ---------------------------------------------------------------------------
    def safe_intervals(self, flat: int) -> list[tuple[int, int]]:
        """Sorted maximal tick ranges ``[a, b]`` (b may be INF) in which a vehicle may wait in
        cell ``flat`` (static obstacles are the grid's business, not the table's)."""
        got = self._cache.get(flat)
        if got is not None:
            return got
        own = self._marks.get(flat)
        pend = self._pending_marks.get(flat)
        if pend:
            own = (own or []) + list(pend.values())
        if own is None:  # only obstacles here: their intervals are shared by every table
            got = self.obstacles.cache.get(flat)
            if got is None:
                got = _free_intervals(self.obstacles.marks.get(flat, []))
                self.obstacles.cache[flat] = got
            self._cache[flat] = got
            return got
        got = _free_intervals(own + self.obstacles.marks.get(flat, []))
        self._cache[flat] = got
        return got

    def interval_at(self, flat: int, t: int) -> int:
        """Index of the safe interval of ``flat`` containing tick ``t``, or -1."""
        ivs = self.safe_intervals(flat)
        i = bisect.bisect_right(ivs, (t, INF)) - 1
        if i >= 0 and ivs[i][0] <= t <= ivs[i][1]:
            return i
        return -1

    def kernel_args(self) -> tuple:
        """The reserved rows and the rule's constants, in :func:`check_move`'s argument order
        after ``k`` (valid until the next :meth:`add_path`), for searches that call the kernel
        directly in their inner loop."""
        sep = self.sep
        return (self._ent, self._cnt, self._n_ticks, self._holds, self._n_holds, self._tab,
                sep.rh, sep.rz, sep.wide, sep.tall)

    def move_check(self, x: int, y: int, z: int, mi: int, k: int, flat: int,
                   n_flat: int) -> int:
        """May a vehicle at cell (x, y, z) (flat index ``flat``) make move ``mi`` to ``n_flat``
        during tick ``k``? Checks, exactly, every reserved vehicle and the moving obstacles (not
        the instants' safe intervals). Returns MOVE_OK, MOVE_BLOCKED, or MOVE_BLOCKED_FOREVER
        when a vehicle holding its goal blocks it (then no later tick can work either)."""
        blocks = self.obstacles.move_block
        if blocks and k < self.obstacles.horizon_ticks and (
                ((flat << TICK_BITS) | k) in blocks or ((n_flat << TICK_BITS) | k) in blocks):
            return MOVE_BLOCKED
        ax, ay, az = _MOVE_T[mi]
        sep = self.sep
        return int(check_move(x, y, z, ax, ay, az, k, self._ent, self._cnt, self._n_ticks,
                               self._holds, self._n_holds, self._tab, sep.rh, sep.rz, sep.wide,
                               sep.tall))
