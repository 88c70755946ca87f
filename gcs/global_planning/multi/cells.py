"""The separation rule in grid cells, and the grid the vehicles move on.

Time is discrete: at tick ``k`` every vehicle sits at a voxel centre, and during the tick it
moves in a straight line to a 26-neighbour (or stays). Because all vehicles move on the same
clock, the *relative* position of two vehicles is linear inside a tick:
``d(s) = d0 + s·delta`` for ``s ∈ [0, 1]``, with ``d0`` the offset at the tick's start and
``delta`` the difference of their moves (each component in {-2, …, 2} cells).

Two vehicles conflict in a tick iff that segment enters the open exclusion cylinder of the
separation spec — horizontal radius ``horizontal_m`` and half-height ``vertical_m`` (both plus
the planning margin), measured in cells. This is exact in continuous time for piecewise-linear
motion on the common clock: it covers vertex conflicts (s = 0 or 1), swaps, crossings and
corner clipping of the cylinder's rim alike. All (d0, delta) pairs that can conflict lie in a
small box, so the rule is precomputed once into a lookup table.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from gcs.global_planning.astar import MOVES as _MOVES26
from gcs.global_planning.astar import swept_moves
from gcs.global_planning.voxel import VoxelGrid, build_voxel_grid
from gcs.model.separation import SeparationSpec
from gcs.model.world import World

# Move index 0 is the wait; 1..26 the 26-connected moves (as in astar.MOVES).
MOVES: np.ndarray = np.vstack([np.zeros((1, 3), np.int64), _MOVES26])
WAIT = 0
SQRT3 = math.sqrt(3.0)


def _build_move_lookup() -> dict[tuple[int, int, int], int]:
    return {tuple(int(x) for x in m): i for i, m in enumerate(MOVES)}


MOVE_OF: dict[tuple[int, int, int], int] = _build_move_lookup()


def segment_conflict(d0: np.ndarray, delta: np.ndarray, h: float, v: float) -> np.ndarray:
    """(M,) bool: the relative segment ``d0 + s·delta`` (s ∈ [0, 1]) enters the open cylinder
    ``hypot(x, y) < h and |z| < v``. Any consistent unit (cells or metres)."""
    d0 = np.asarray(d0, float).reshape(-1, 3)
    dl = np.asarray(delta, float).reshape(-1, 3)
    z0, dz = d0[:, 2], dl[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        sa = (-v - z0) / dz
        sb = (v - z0) / dz
    moving_z = dz != 0
    lo = np.where(moving_z, np.minimum(sa, sb), np.where(np.abs(z0) < v, 0.0, 2.0))
    hi = np.where(moving_z, np.maximum(sa, sb), np.where(np.abs(z0) < v, 1.0, -1.0))
    lo = np.maximum(lo, 0.0)
    hi = np.minimum(hi, 1.0)
    open_z = hi > lo
    a, b = d0[:, :2], dl[:, :2]
    bb = np.sum(b * b, axis=1)
    ab = np.sum(a * b, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_star = np.where(bb > 0, -ab / bb, lo)
    s_star = np.clip(s_star, lo, np.maximum(hi, lo))
    closest = a + s_star[:, None] * b
    return open_z & (np.sum(closest * closest, axis=1) < h * h)


@dataclass(frozen=True)
class CellSeparation:
    """The separation rule on a grid of ``resolution_m``, inflated by ``margin_m``.

    ``h_cells``/``v_cells`` are the cylinder's radius and half-height in cells. ``rh``/``rz`` bound
    |d0| (cells) of any conflicting pair; ``table[key(d0, delta)]`` is 1 iff they conflict.
    ``footprint`` (F, 3) are the offsets a stationary vehicle excludes; ``sweep[m]`` the offsets
    from a vehicle's tick-start cell at which a *stationary* vehicle conflicts with move ``m``.
    """

    spec: SeparationSpec
    resolution_m: float
    margin_m: float = 0.0
    h_cells: float = field(init=False)
    v_cells: float = field(init=False)
    rh: int = field(init=False)
    rz: int = field(init=False)
    table: bytes = field(init=False, repr=False)
    footprint: np.ndarray = field(init=False, repr=False)
    sweep: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be > 0, got {self.resolution_m!r}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ValueError(f"separation margin_m must be ≥ 0, got {self.margin_m!r}")
        h, v = self.spec.inflated(self.margin_m).cylinder_in(self.resolution_m)
        rh = math.ceil(h + 2 * math.sqrt(2))
        rz = math.ceil(v + 2)
        object.__setattr__(self, "h_cells", h)
        object.__setattr__(self, "v_cells", v)
        object.__setattr__(self, "rh", rh)
        object.__setattr__(self, "rz", rz)
        rng_h, rng_z = np.arange(-rh, rh + 1), np.arange(-rz, rz + 1)
        d0 = np.array(np.meshgrid(rng_h, rng_h, rng_z, indexing="ij")).reshape(3, -1).T
        deltas = np.array(list(itertools.product(range(-2, 3), repeat=3)))
        n0, nd = len(d0), len(deltas)
        hit = segment_conflict(np.repeat(d0, nd, axis=0), np.tile(deltas, (n0, 1)), h, v)
        # key = index(d0) * 125 + index(delta), matching the C-order of the arrays above.
        object.__setattr__(self, "table", bytes(hit.astype(np.uint8)))
        hit2 = hit.reshape(n0, nd)
        zero = 62  # index of delta (0, 0, 0) in the product order
        object.__setattr__(self, "footprint", d0[hit2[:, zero]])
        sweeps = []
        for m in MOVES:
            di = (m[0] + 2) * 25 + (m[1] + 2) * 5 + (m[2] + 2)
            # Stationary vehicle at u, moving one from w: d0 = w - u, so u = w - d0.
            sweeps.append(-d0[hit2[:, di]])
        object.__setattr__(self, "sweep", tuple(sweeps))

    @property
    def wide(self) -> int:
        return 2 * self.rh + 1

    @property
    def tall(self) -> int:
        return 2 * self.rz + 1

    def key(self, d0: tuple[int, int, int], delta: tuple[int, int, int]) -> int:
        """Table key of an offset (|d0| within rh, rz) and a move difference (|delta| ≤ 2)."""
        w, t = self.wide, self.tall
        i0 = ((d0[0] + self.rh) * w + d0[1] + self.rh) * t + d0[2] + self.rz
        return i0 * 125 + (delta[0] + 2) * 25 + (delta[1] + 2) * 5 + delta[2] + 2

    def conflict(self, d0: tuple[int, int, int], delta: tuple[int, int, int]) -> bool:
        """Exact conflict test of one relative segment in cells (see the module docstring)."""
        if abs(d0[0]) > self.rh or abs(d0[1]) > self.rh or abs(d0[2]) > self.rz:
            return False
        return bool(self.table[self.key(d0, delta)])


@dataclass(frozen=True)
class MultiGrid:
    """The grid vehicles move on: a :class:`VoxelGrid` plus the moves allowed from each cell.

    ``allowed`` is (27, nx·ny·nz) uint8 as bytes rows: move ``m`` from flat cell ``c`` is allowed
    iff the cell and every voxel of the box spanned by the move are free and in the grid (the
    corner rule of :mod:`gcs.global_planning.astar`). Waits are allowed in every free cell.
    """

    voxels: VoxelGrid
    allowed: tuple[bytes, ...] = field(repr=False)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.voxels.shape

    @property
    def resolution_m(self) -> float:
        return self.voxels.resolution_m

    def flat(self, c: tuple[int, int, int]) -> int:
        _, ny, nz = self.shape
        return (c[0] * ny + c[1]) * nz + c[2]

    def free(self, c: tuple[int, int, int]) -> bool:
        nx, ny, nz = self.shape
        if not (0 <= c[0] < nx and 0 <= c[1] < ny and 0 <= c[2] < nz):
            return False
        return bool(self.allowed[WAIT][self.flat(c)])

    def centre(self, c: tuple[int, int, int]) -> np.ndarray:
        """NED centre (m) of one cell."""
        return self.voxels.centres(np.array(c))[0]

    def centres(self, cells: np.ndarray) -> np.ndarray:
        return self.voxels.centres(cells)

    def cell_of(self, p_ned_m: np.ndarray) -> tuple[int, int, int]:
        """The cell whose centre is nearest ``p_ned_m`` (may lie outside the grid)."""
        idx = np.rint((np.asarray(p_ned_m, float) - self.voxels.origin_ned_m)
                      / self.resolution_m - 0.5).astype(np.int64)
        return (int(idx[0]), int(idx[1]), int(idx[2]))


def grid_from_voxels(voxels: VoxelGrid) -> MultiGrid:
    """Precompute the allowed moves of every cell of ``voxels`` (vectorised)."""
    free = ~voxels.occupied
    nx, ny, nz = free.shape
    padded = np.zeros((nx + 2, ny + 2, nz + 2), bool)
    padded[1:-1, 1:-1, 1:-1] = free
    rows = [bytes(free.astype(np.uint8).ravel())]
    for m in MOVES[1:]:
        ok = free.copy()
        for e in swept_moves(m):
            ok &= padded[1 + e[0]:1 + e[0] + nx, 1 + e[1]:1 + e[1] + ny, 1 + e[2]:1 + e[2] + nz]
        rows.append(bytes(ok.astype(np.uint8).ravel()))
    return MultiGrid(voxels, tuple(rows))


def move_inflation_m(spec: SeparationSpec, resolution_m: float, margin_m: float) -> float:
    """Obstacle inflation that makes every grid move clear by ``vehicle_radius_m``: a point of a
    move is within (√3/2)·resolution of one of its ends, and distance is 1-Lipschitz."""
    return spec.clearance_m(margin_m) + 0.5 * SQRT3 * resolution_m


def build_multi_grid(world: World, spec: SeparationSpec, resolution_m: float = 0.5,
                     margin_m: float = 0.0) -> MultiGrid:
    """The static obstacles of ``world`` on a grid of ``resolution_m``, inflated for moves."""
    vox = build_voxel_grid(world, resolution_m, move_inflation_m(spec, resolution_m, margin_m))
    return grid_from_voxels(vox)
