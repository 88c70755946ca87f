"""A 3D occupancy grid of the world's static obstacles in local NED (metres).

Voxel ``(i, j, k)`` has its centre at ``origin_ned_m + (i + ½, j + ½, k + ½) · resolution_m``
(i north, j east, k down). The grid is centred inside the bounds, so every centre lies inside
them; a leftover slab thinner than one voxel at each side is not covered.

Occupancy is exact with respect to the primitives: a voxel is occupied iff the signed distance
from its *centre* to the nearest primitive is below ``inflation_m``. It is built one primitive
at a time, evaluating only the voxels inside that primitive's box grown by ``inflation_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.model.geometry import as_points
from gcs.model.world import World

MAX_RESOLUTION_M = 0.5  # formation slots are 1.6 m apart: coarser grids cannot separate them
MAX_VOXELS = 200_000_000  # refuse grids that would not fit in memory


@dataclass(frozen=True)
class VoxelGrid:
    """``occupied`` is a C-ordered (nx, ny, nz) bool array; see the module docstring."""

    origin_ned_m: np.ndarray
    resolution_m: float
    occupied: np.ndarray
    inflation_m: float = 0.0

    def __post_init__(self) -> None:
        o = np.asarray(self.origin_ned_m, float).reshape(3)
        occ = np.ascontiguousarray(self.occupied, dtype=bool)
        if occ.ndim != 3 or min(occ.shape) < 1:
            raise ValueError(f"occupied must be a non-empty 3D array, got shape {occ.shape}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be > 0, got {self.resolution_m!r}")
        object.__setattr__(self, "origin_ned_m", o)
        object.__setattr__(self, "occupied", occ)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.occupied.shape)  # type: ignore[return-value]

    @property
    def size(self) -> int:
        return int(self.occupied.size)

    def centres(self, idx: np.ndarray) -> np.ndarray:
        """(M, 3) NED centres (m) of (M, 3) integer voxel indices."""
        i = np.asarray(idx).reshape(-1, 3)
        return self.origin_ned_m + (i + 0.5) * self.resolution_m

    def index_of(self, points_ned_m: np.ndarray) -> np.ndarray:
        """(M, 3) int64 index of the voxel containing each point (may lie outside the grid)."""
        p = as_points(points_ned_m)
        return np.floor((p - self.origin_ned_m) / self.resolution_m).astype(np.int64)

    def in_grid(self, idx: np.ndarray) -> np.ndarray:
        """(M,) bool: the indices address a voxel of this grid."""
        i = np.asarray(idx).reshape(-1, 3)
        return np.all((i >= 0) & (i < np.array(self.shape)), axis=1)

    def is_free(self, idx: np.ndarray) -> np.ndarray:
        """(M,) bool: inside the grid and not occupied."""
        i = np.asarray(idx, dtype=np.int64).reshape(-1, 3)
        ok = self.in_grid(i)
        out = np.zeros(len(i), bool)
        out[ok] = ~self.occupied[i[ok, 0], i[ok, 1], i[ok, 2]]
        return out

    def flat(self, idx: np.ndarray) -> np.ndarray:
        """C-order flat indices of (M, 3) voxel indices."""
        i = np.asarray(idx, dtype=np.int64).reshape(-1, 3)
        return np.ravel_multi_index((i[:, 0], i[:, 1], i[:, 2]), self.shape)

    def unflat(self, flat: np.ndarray) -> np.ndarray:
        """(M, 3) voxel indices of C-order flat indices."""
        return np.stack(np.unravel_index(np.asarray(flat, dtype=np.int64), self.shape), axis=1)


def grid_layout(world: World, resolution_m: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Origin (m) and shape of the grid of ``resolution_m`` centred in ``world.bounds``."""
    if not (math.isfinite(resolution_m) and 0 < resolution_m <= MAX_RESOLUTION_M):
        raise ValueError(f"voxel resolution_m must be in (0, {MAX_RESOLUTION_M}] m, "
                         f"got {resolution_m!r}")
    extent = world.bounds.max_ned_m - world.bounds.min_ned_m
    n = np.floor(extent / resolution_m + 1e-9).astype(np.int64)
    if np.any(n < 1):
        raise ValueError(f"bounds extent {extent.tolist()} m is smaller than one voxel of "
                         f"{resolution_m} m")
    if int(np.prod(n)) > MAX_VOXELS:
        raise ValueError(f"a {resolution_m} m grid over {extent.tolist()} m has "
                         f"{int(np.prod(n))} voxels (limit {MAX_VOXELS})")
    origin = world.bounds.min_ned_m + 0.5 * (extent - n * resolution_m)
    return origin, (int(n[0]), int(n[1]), int(n[2]))


def build_voxel_grid(world: World, resolution_m: float, inflation_m: float) -> VoxelGrid:
    """Occupancy of ``world``'s static obstacles, inflated by ``inflation_m`` (m, ≥ 0)."""
    if not (math.isfinite(inflation_m) and inflation_m >= 0):
        raise ValueError(f"voxel inflation_m must be a finite number ≥ 0, got {inflation_m!r}")
    origin, shape = grid_layout(world, resolution_m)
    occ = np.zeros(shape, bool)
    dims = np.array(shape)
    for obstacle in world.obstacles:
        lo, hi = obstacle.aabb()
        # Voxels whose centre lies within the box grown by the inflation.
        i_lo = np.ceil((lo - inflation_m - origin) / resolution_m - 0.5).astype(np.int64)
        i_hi = np.floor((hi + inflation_m - origin) / resolution_m - 0.5).astype(np.int64)
        i_lo = np.maximum(i_lo, 0)
        i_hi = np.minimum(i_hi, dims - 1)
        if np.any(i_hi < i_lo):
            continue
        axes = [origin[a] + (np.arange(i_lo[a], i_hi[a] + 1) + 0.5) * resolution_m
                for a in range(3)]
        gn, ge, gd = np.meshgrid(*axes, indexing="ij")
        pts = np.column_stack([gn.ravel(), ge.ravel(), gd.ravel()])
        hit = (obstacle.signed_distance(pts) < inflation_m).reshape(gn.shape)
        window = occ[i_lo[0]:i_hi[0] + 1, i_lo[1]:i_hi[1] + 1, i_lo[2]:i_hi[2] + 1]
        window |= hit
    return VoxelGrid(origin, float(resolution_m), occ, float(inflation_m))
