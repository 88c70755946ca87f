"""Small hand-made grids and worlds for the multi-vehicle planning tests (no scenario files)."""

from __future__ import annotations

import numpy as np

from gcs.global_planning.multi.cells import CellSeparation, MultiGrid, grid_from_voxels
from gcs.global_planning.multi.timing import Parametrisation, path_knots, trajectories
from gcs.global_planning.voxel import VoxelGrid
from gcs.model.separation import SeparationSpec
from gcs.model.world import Bounds, World

RES = 0.5
SPEC = SeparationSpec(vehicle_radius_m=0.25, horizontal_m=0.8, vertical_m=1.5)
TICK_S = 0.5


def open_grid(nx: int, ny: int, nz: int, occupied: np.ndarray | None = None) -> MultiGrid:
    """A grid of ``RES`` cells with its origin at NED (0, 0, -nz·RES) (so it sits on the ground)."""
    occ = np.zeros((nx, ny, nz), bool) if occupied is None else occupied
    return grid_from_voxels(VoxelGrid(np.array([0.0, 0.0, -nz * RES]), RES, occ))


def world_of(grid: MultiGrid) -> World:
    """Bounds around the grid (no obstacle primitives: the grid's occupancy is the obstacle)."""
    lo = grid.voxels.origin_ned_m - 1.0
    hi = grid.voxels.origin_ned_m + np.array(grid.shape) * RES + 1.0
    hi[2] = max(hi[2], 0.0)
    return World(Bounds(lo, hi))


def sep(margin_m: float = 0.0) -> CellSeparation:
    return CellSeparation(SPEC, RES, margin_m)


def trajs_of(grid: MultiGrid, paths, mode: Parametrisation = Parametrisation.EXACT):
    return trajectories(0.0, TICK_S, path_knots(grid, paths), mode)
