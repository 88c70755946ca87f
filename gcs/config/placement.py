"""Heights → NED, grids, formation patterns (CSV) and their placement in vertical planes.

This is the one place where scenario heights (metres above ground) become NED down
coordinates: down = −height.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

# Unit NED vector of each allowed formation x axis.
AXIS_NED: dict[str, np.ndarray] = {
    "+N": np.array([1.0, 0.0, 0.0]),
    "-N": np.array([-1.0, 0.0, 0.0]),
    "+E": np.array([0.0, 1.0, 0.0]),
    "-E": np.array([0.0, -1.0, 0.0]),
}


class PatternError(ValueError):
    """A formation pattern file that cannot be read (message names the file and line)."""


def height_to_down(height_m: float | np.ndarray) -> float | np.ndarray:
    """NED down (metres) of a height above ground (metres): the ground is z_ned = 0."""
    return 0.0 - height_m  # (0.0 - h keeps the ground at +0.0, not -0.0)


def neh_to_ned(points_neh_m: object) -> np.ndarray:
    """(…, 3) ``[north, east, height above ground]`` → (…, 3) NED metres."""
    p = np.array(points_neh_m, dtype=float)
    p[..., 2] = height_to_down(p[..., 2])
    return p


def grid_ne(rows: int, cols: int, spacing_n_m: float, spacing_e_m: float,
            origin_ne_m: np.ndarray, count: int) -> np.ndarray:
    """(count, 2) [north, east] of the first ``count`` grid cells, row-major (rows along north)."""
    k = np.arange(count)
    r, c = np.divmod(k, cols)
    return np.asarray(origin_ne_m, float) + np.column_stack([r * spacing_n_m, c * spacing_e_m])


def read_pattern(path: Path) -> np.ndarray:
    """(M, 2) points ``x_m, z_m`` of a pattern CSV (``#`` comments, a header row ``x_m,z_m``)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PatternError(f"cannot read pattern file {path}: {exc.strerror or exc}") from None
    rows: list[list[float]] = []
    header_seen = False
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in row]
        if not header_seen:
            if cells != ["x_m", "z_m"]:
                raise PatternError(f"{path} line {lineno}: expected the header x_m,z_m, "
                                   f"got {','.join(cells)!r}")
            header_seen = True
            continue
        if len(cells) != 2:
            raise PatternError(f"{path} line {lineno}: expected 2 values x_m,z_m, "
                               f"got {len(cells)}: {','.join(cells)!r}")
        try:
            x, z = float(cells[0]), float(cells[1])
        except ValueError:
            raise PatternError(f"{path} line {lineno}: not a number in "
                               f"{','.join(cells)!r}") from None
        if not (np.isfinite(x) and np.isfinite(z)):
            raise PatternError(f"{path} line {lineno}: non-finite value in {','.join(cells)!r}")
        rows.append([x, z])
    if not rows:
        raise PatternError(f"{path}: no points (expected a header x_m,z_m and rows)")
    return np.array(rows)


def place_pattern(pattern_xz_m: np.ndarray, x_axis: str, origin_ned_m: np.ndarray) -> np.ndarray:
    """(M, 3) NED slots of a pattern in the vertical plane through ``origin_ned_m``.

    Pattern x runs along ``AXIS_NED[x_axis]``; pattern z is height above the origin, so it is
    subtracted from NED down. A rigid placement: pairwise distances are preserved.
    """
    p = np.asarray(pattern_xz_m, float)
    up_ned = np.array([0.0, 0.0, -1.0])
    return np.asarray(origin_ned_m, float) + p[:, :1] * AXIS_NED[x_axis] + p[:, 1:2] * up_ned
