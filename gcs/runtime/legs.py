"""Straight legs flown in step, as time-parametrised references (pure: no I/O).

Every vehicle of a leg starts and ends together and follows the same minimum-jerk progress
``σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` along its own straight segment, so the difference of any two
vehicles' positions moves along a straight segment too: sampling the leg finely is enough to
check its separation. The duration ``T`` is the smallest that keeps every vehicle within
``vmax_m_s`` (peak speed 1.875·d/T) and ``amax_m_s2`` (peak acceleration 5.7735·d/T²).

:class:`StraightLinePlanner` is the reference source of ``gcs fly`` for scenarios without
planners; a planner that plugs in later implements the same :class:`LegPlanner` protocol
(``plan(t0_s, starts, goals) -> {sysid: Trajectory}``) and the runner streams what it returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gcs.model.separation import SeparationSpec
from gcs.model.trajectory import Trajectory
from gcs.model.world import World

PEAK_VEL = 1.875  # max σ'(τ)
PEAK_ACC = 10.0 / math.sqrt(3.0)  # max |σ''(τ)| = 5.7735
TAIL_S = 3600.0  # a leg's reference holds its goal this long after arriving


class LegPlanner(Protocol):
    def plan(self, t0_s: float, starts: dict[int, np.ndarray],
             goals: dict[int, np.ndarray]) -> dict[int, Trajectory]:
        """References (fleet NED, shared-clock seconds) from ``starts`` to ``goals``."""


def min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """σ, dσ/dτ, d²σ/dτ² of the minimum-jerk progress at ``tau`` ∈ [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    s = t**3 * (10 - 15 * t + 6 * t**2)
    ds = 30 * t**2 * (1 - t) ** 2
    dds = 60 * t * (1 - t) * (1 - 2 * t)
    return s, ds, dds


def leg_duration_s(distances_m: np.ndarray, vmax_m_s: float, amax_m_s2: float) -> float:
    """Smallest common duration [s] within the speed and acceleration limits (≥ 0.5 s)."""
    d = float(np.max(distances_m)) if len(distances_m) else 0.0
    return max(0.5, PEAK_VEL * d / vmax_m_s, math.sqrt(PEAK_ACC * d / amax_m_s2))


@dataclass(frozen=True)
class StraightLinePlanner:
    """Straight lines in step at ≤ ``vmax_m_s`` / ``amax_m_s2``; knots every ``knot_s``."""

    vmax_m_s: float = 2.0
    amax_m_s2: float = 2.0
    knot_s: float = 0.1

    def duration_s(self, starts: dict[int, np.ndarray], goals: dict[int, np.ndarray]) -> float:
        d = np.array([np.linalg.norm(np.asarray(goals[s]) - np.asarray(starts[s]))
                      for s in goals])
        return leg_duration_s(d, self.vmax_m_s, self.amax_m_s2)

    def plan(self, t0_s: float, starts: dict[int, np.ndarray],
             goals: dict[int, np.ndarray]) -> dict[int, Trajectory]:
        duration = self.duration_s(starts, goals)
        n = max(2, math.ceil(duration / self.knot_s) + 1)
        tau = np.linspace(0.0, 1.0, n)
        s, ds, dds = min_jerk(tau)
        t = t0_s + duration * tau
        out = {}
        for sysid, goal in goals.items():
            a = np.asarray(starts[sysid], float)
            delta = np.asarray(goal, float) - a
            pos = a + s[:, None] * delta
            vel = (ds / duration)[:, None] * delta
            acc = (dds / duration**2)[:, None] * delta
            # Hold the goal after arriving (the stream never falls back to a stale hold).
            out[sysid] = Trajectory(np.append(t, t[-1] + TAIL_S), np.vstack([pos, pos[-1]]),
                                    np.vstack([vel, np.zeros(3)]), np.vstack([acc, np.zeros(3)]))
        return out


@dataclass(frozen=True)
class LegCheck:
    """Worst pairwise separation ratio and static clearance [m] along a leg."""

    min_ratio: float
    pair: tuple[int, int]
    min_clearance_m: float

    def problem(self, separation: SeparationSpec) -> str:
        """Why the leg cannot be flown, or ''."""
        if self.min_ratio < 1.0:
            return (f"vehicles {self.pair[0]} and {self.pair[1]} come to separation ratio "
                    f"{self.min_ratio:.2f} (< 1)")
        if self.min_clearance_m < separation.vehicle_radius_m:
            return (f"a vehicle comes within {self.min_clearance_m:.2f} m of an obstacle or "
                    f"bound (radius {separation.vehicle_radius_m} m)")
        return ""


def check_leg(starts: dict[int, np.ndarray], goals: dict[int, np.ndarray],
              separation: SeparationSpec, world: World | None = None,
              samples: int = 101) -> LegCheck:
    """Separation (every pair, every sample) and static clearance of straight legs in step."""
    ids = sorted(goals)
    a = np.array([starts[s] for s in ids], float)
    b = np.array([goals[s] for s in ids], float)
    sigma = np.linspace(0.0, 1.0, samples)
    pts = a[None] + sigma[:, None, None] * (b - a)[None]  # (samples, M, 3)
    worst, pair = math.inf, (-1, -1)
    for frame in pts:
        r, i, j = separation.pairwise_min_ratio(frame)
        if r < worst:
            worst, pair = r, (ids[i], ids[j]) if i >= 0 else (-1, -1)
    clearance = math.inf
    if world is not None:
        flat = pts.reshape(-1, 3)
        airborne = flat[flat[:, 2] < -separation.vehicle_radius_m]  # the ground is not a wall
        if len(airborne):
            clearance = float(np.min(world.clearance(airborne)))
    return LegCheck(worst, pair, clearance)
