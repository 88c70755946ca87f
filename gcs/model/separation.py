"""The one separation spec, and the one home of its geometry.

Two vehicles are separated when they are at least ``horizontal_m`` apart horizontally, or,
when horizontally closer than that, at least ``vertical_m`` apart vertically (downwash).
The exclusion zone around a vehicle is therefore a vertical cylinder of radius
``horizontal_m`` and half-height ``vertical_m``; its normalised metric is
``max(d_h / horizontal_m, |d_z| / vertical_m)`` and pairs are separated when it is ≥ 1.

Everything that measures or builds on this rule calls a method here, never its own copy:

* :meth:`SeparationSpec.ratio` / :meth:`~SeparationSpec.offset_ratio` — the metric (loader
  checks, plan verifier, flight report);
* :meth:`~SeparationSpec.stacked` and :meth:`~SeparationSpec.dominant_m` — which term of the
  max dominates (vertical: the pair is *stacked*; else *side by side*) and the separation
  distance along it (the MPC's neighbour planes);
* :meth:`~SeparationSpec.ratio_rate_bound` — how fast the metric can change (verifier's
  Lipschitz bound between samples);
* :meth:`~SeparationSpec.contact` — the physical no-contact variant (horizontal extent shrunk
  to touching rotors, 2 × ``vehicle_radius_m``);
* :meth:`~SeparationSpec.clearance_m` — the obstacle clearance ``vehicle_radius_m + margin``;
* :meth:`~SeparationSpec.inflated` — the spec grown by a planning margin (grid planner,
  landing spots) and :meth:`~SeparationSpec.cylinder_in` — its cylinder in other units (cells).

There is no default spec here: every planner and runtime component takes one explicitly. The
only default lives in the scenario loader (``[separation]`` in ``gcs/config/spec.py``, used
when the TOML omits a field; ``gcs.config.spec.default_separation()``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class SeparationSpec:
    """Vehicle radius and the pairwise separation rule (metres). All three are required."""

    vehicle_radius_m: float
    horizontal_m: float
    vertical_m: float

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

    # -- the metric ---------------------------------------------------------------------------

    def offset_ratio(self, d_ned_m: np.ndarray) -> np.ndarray:
        """``max(d_h/horizontal_m, |d_z|/vertical_m)`` of relative offsets ``d_ned_m``
        (..., 3), NED metres → (...). ≥ 1 means separated. One expression on purpose: NumPy
        divides the hypot/abs temporaries in place (12 % faster on verify's (27, 27, 200, 3)
        chunks than passing them through a helper)."""
        return np.maximum(np.hypot(d_ned_m[..., 0], d_ned_m[..., 1]) / self.horizontal_m,
                          np.abs(d_ned_m[..., 2]) / self.vertical_m)

    def ratio(self, a_ned_m: np.ndarray, b_ned_m: np.ndarray) -> np.ndarray:
        """Normalised separation ``max(d_h/horizontal_m, |d_z|/vertical_m)`` of point pairs.

        ``a_ned_m`` and ``b_ned_m`` broadcast against each other (..., 3). ≥ 1 means separated.
        """
        return self.offset_ratio(np.subtract(a_ned_m, b_ned_m, dtype=float))

    def pairwise_min_ratio(self, points_ned_m: np.ndarray) -> tuple[float, int, int]:
        """Smallest separation ratio among all pairs of (M, 3) points, with the pair's indices."""
        p = np.asarray(points_ned_m)  # ratio() computes in float64
        m = len(p)
        if m < 2:
            return math.inf, -1, -1
        r = self.ratio(p[:, None, :], p[None, :, :])
        r[np.arange(m), np.arange(m)] = np.inf
        flat = int(np.argmin(r))
        i, j = divmod(flat, m)
        return float(r[i, j]), min(i, j), max(i, j)

    def ratio_rate_bound(self, v_h_m_s: float, v_z_m_s: float) -> float:
        """Upper bound (1/s) of |d ratio / dt| for a pair whose vehicles each move at most
        ``v_h_m_s`` horizontally and ``v_z_m_s`` vertically: the offset's horizontal part changes
        at ≤ 2·v_h, its vertical part at ≤ 2·v_z, and a max of terms is as Lipschitz as the
        steeper term."""
        return max(2 * v_h_m_s / self.horizontal_m, 2 * v_z_m_s / self.vertical_m)

    # -- which term dominates -------------------------------------------------------------------

    def stacked(self, d_h_m: np.ndarray, d_z_m: np.ndarray) -> np.ndarray:
        """True where the vertical term strictly dominates (|d_z|/vertical_m > d_h/horizontal_m):
        the pair is *stacked* and the ratio is |d_z|/vertical_m; else it is *side by side* and
        the ratio is d_h/horizontal_m (ties count as side by side)."""
        return np.abs(d_z_m) / self.vertical_m > d_h_m / self.horizontal_m

    def dominant_m(self, stacked: np.ndarray) -> np.ndarray:
        """Separation distance (metres) along the dominant axis: ``vertical_m`` where
        ``stacked``, else ``horizontal_m``. Keeping that distance along it gives ratio ≥ 1."""
        return np.where(stacked, self.vertical_m, self.horizontal_m)

    # -- variants, clearance, inflation --------------------------------------------------------

    def contact(self) -> SeparationSpec:
        """The physical no-contact variant: horizontal extent shrunk to touching rotors
        (2 × ``vehicle_radius_m``), the downwash height kept. Its ratio ≥ 1 means no two
        vehicles touched and none flew in another's downwash column."""
        return SeparationSpec(self.vehicle_radius_m, 2 * self.vehicle_radius_m, self.vertical_m)

    def clearance_m(self, margin_m: float = 0.0) -> float:
        """Distance (metres) a vehicle centre keeps from obstacle surfaces:
        ``vehicle_radius_m + margin_m``."""
        return self.vehicle_radius_m + margin_m

    def inflated(self, margin_m: float) -> SeparationSpec:
        """This spec grown by ``margin_m`` (≥ 0, metres) in both extents, the vehicle radius
        kept. Cached: planners may call it on hot paths."""
        return _inflated(self, float(margin_m))

    def under(self, own_ned_m: np.ndarray, others_ned_m: np.ndarray) -> np.ndarray:
        """(M,) bool: which of ``others_ned_m`` (M, 3) a vehicle at ``own_ned_m`` would pass
        within the horizontal extent of if it descended vertically — those below it (larger
        down) and closer than ``horizontal_m`` horizontally. Passing one, the vertical
        distance falls through 0 with the horizontal one under the extent: ratio < 1.
        Non-finite positions block nothing."""
        own = np.asarray(own_ned_m, float)
        others = np.asarray(others_ned_m, float).reshape(-1, 3)
        d_h = np.hypot(others[:, 0] - own[0], others[:, 1] - own[1])
        return (d_h < self.horizontal_m) & (others[:, 2] > own[2])

    def keep_out(self, centre_ned_m: np.ndarray, drift_m: float = 0.0,
                 ground_down_m: float = 0.0) -> tuple[np.ndarray, float, float]:
        """The solid other vehicles must keep their usual clearance (``clearance_m()``) from, so
        that they are separated from a vehicle that may be anywhere within ``drift_m`` of
        ``centre_ned_m`` (a lost one): a vertical cylinder standing on the ground below it,
        returned as (base centre NED, radius m, height m). Beside it the horizontal extent
        holds, above it the vertical one; off its top edge clearance is Euclidean, so both
        are grown by R·(1 − 1/√2) (a point R/√2 out in both directions still has one of the
        two). It reaches the ground: a lost vehicle's failsafe may land it."""
        r = self.vehicle_radius_m
        corner = r * (1.0 - 1.0 / np.sqrt(2.0))
        c = np.asarray(centre_ned_m, float)
        radius = self.horizontal_m - r + drift_m + corner
        top_down = c[2] - (self.vertical_m - r) - drift_m - corner
        return np.array([c[0], c[1], ground_down_m]), float(radius), float(ground_down_m - top_down)

    def cylinder_in(self, unit_m: float) -> tuple[float, float]:
        """The exclusion cylinder's (radius, half-height) in units of ``unit_m`` metres (e.g. a
        grid cell's edge)."""
        return self.horizontal_m / unit_m, self.vertical_m / unit_m


@lru_cache(maxsize=256)
def _inflated(spec: SeparationSpec, margin_m: float) -> SeparationSpec:
    if not (np.isfinite(margin_m) and margin_m >= 0):
        raise ValueError(f"separation margin_m must be ≥ 0, got {margin_m!r}")
    return SeparationSpec(spec.vehicle_radius_m, spec.horizontal_m + margin_m,
                          spec.vertical_m + margin_m)
