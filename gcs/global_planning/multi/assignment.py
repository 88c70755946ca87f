"""Which vehicle takes which slot: minimum total squared distance (Hungarian), or fixed.

Minimising the *squared* distances (not the distances) makes straight-line paths from the
assignment pairwise non-crossing in the plane, which removes most conflicts in open space.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from scipy.optimize import linear_sum_assignment

from gcs.errors import UserError


class AssignmentRule(Enum):
    HUNGARIAN = "hungarian"
    FIXED = "fixed"  # vehicle k takes slot k


class AssignmentError(UserError, ValueError):
    """Positions and slots that cannot be assigned (counts, shapes or non-finite values)."""


@dataclass(frozen=True)
class Assignment:
    """``slot_of[k]`` is the slot index of vehicle k; ``cost_m2`` the total squared distance."""

    rule: AssignmentRule
    slot_of: np.ndarray
    cost_m2: float

    def targets(self, slots_ned_m: np.ndarray) -> np.ndarray:
        """(N, 3) the slot position of every vehicle."""
        return np.asarray(slots_ned_m, float)[self.slot_of]


def _check(name: str, a: np.ndarray) -> np.ndarray:
    arr = np.asarray(a, float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise AssignmentError(f"{name} must be (N, 3) NED metres, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AssignmentError(f"{name} has non-finite values")
    return arr


def assign(positions_ned_m: np.ndarray, slots_ned_m: np.ndarray,
           rule: AssignmentRule = AssignmentRule.HUNGARIAN) -> Assignment:
    """Assign N vehicles to N slots (metres, NED) by ``rule``."""
    p = _check("positions_ned_m", positions_ned_m)
    s = _check("slots_ned_m", slots_ned_m)
    if len(p) != len(s):
        raise AssignmentError(f"{len(p)} vehicles but {len(s)} slots: need exactly one each")
    cost = np.sum((p[:, None, :] - s[None, :, :]) ** 2, axis=2)
    if rule is AssignmentRule.FIXED:
        slot_of = np.arange(len(p))
    else:
        rows, cols = linear_sum_assignment(cost)
        slot_of = np.empty(len(p), np.int64)
        slot_of[rows] = cols
    return Assignment(rule, slot_of, float(cost[np.arange(len(p)), slot_of].sum()))
