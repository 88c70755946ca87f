"""The one separation spec used by the loader, the planners, the MPC and the verifier.

Two vehicles are separated when they are at least ``horizontal_m`` apart horizontally, or,
when horizontally closer than that, at least ``vertical_m`` apart vertically (downwash).
The exclusion zone around a vehicle is therefore a vertical cylinder of radius
``horizontal_m`` and half-height ``vertical_m``; its normalised metric is
``max(d_h / horizontal_m, |d_z| / vertical_m)`` and pairs are separated when it is ≥ 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SeparationSpec:
    """Vehicle radius and the pairwise separation rule (metres)."""

    vehicle_radius_m: float = 0.25
    horizontal_m: float = 0.8
    vertical_m: float = 1.5

    def __post_init__(self) -> None:
        for name in ("vehicle_radius_m", "horizontal_m", "vertical_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"separation {name} must be a positive number, got {value!r}")
        if self.horizontal_m < 2 * self.vehicle_radius_m:
            raise ValueError(
                f"separation horizontal_m {self.horizontal_m} is below two vehicle radii "
                f"({2 * self.vehicle_radius_m}): vehicles could touch"
            )

    def ratio(self, a_ned_m: np.ndarray, b_ned_m: np.ndarray) -> np.ndarray:
        """Normalised separation ``max(d_h/horizontal_m, |d_z|/vertical_m)`` of point pairs.

        ``a_ned_m`` and ``b_ned_m`` broadcast against each other (..., 3). ≥ 1 means separated.
        """
        d = np.asarray(a_ned_m, float) - np.asarray(b_ned_m, float)
        horiz = np.hypot(d[..., 0], d[..., 1])
        return np.maximum(horiz / self.horizontal_m, np.abs(d[..., 2]) / self.vertical_m)

    def pairwise_min_ratio(self, points_ned_m: np.ndarray) -> tuple[float, int, int]:
        """Smallest separation ratio among all pairs of (M, 3) points, with the pair's indices."""
        p = np.asarray(points_ned_m, float)
        m = len(p)
        if m < 2:
            return float("inf"), -1, -1
        r = self.ratio(p[:, None, :], p[None, :, :])
        r[np.arange(m), np.arange(m)] = np.inf
        flat = int(np.argmin(r))
        i, j = divmod(flat, m)
        return float(r[i, j]), min(i, j), max(i, j)
