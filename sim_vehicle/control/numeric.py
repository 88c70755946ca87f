"""Small, fast array helpers for the batched controller (numpy's wrappers cost ~10 us each)."""

from __future__ import annotations

import numpy as np


def nan_to_zero(a: np.ndarray) -> np.ndarray:
    """A copy of ``a`` with NaN replaced by 0 (infinities are rejected at the boundary)."""
    return np.where(np.isnan(a), 0.0, a)


def clamp(a: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
    """Element-wise min(max(a, lo), hi); NaN stays NaN."""
    return np.minimum(np.maximum(a, lo), hi)
