"""A vehicle's response delay: the acceleration it flies at time s is the one commanded at
s − τ (docs/safety.md, "Response delay").

A multicopter cannot change its acceleration at once: the attitude must turn first (and the
motors spin up). Seen from the ground, a first-order lag of time constant τ acts, once its
transient is over, like a pure delay of τ on velocity; a pure delay is what this module
models. On the simulated airframe, τ = 0.2 s is conservative with no error allowance (the
vehicle is never further along an old command than predicted; tests/sim_vehicle/
test_response_delay.py measures it on sim_vehicle's bank).

:class:`CommandHistory` keeps, per vehicle, the accelerations in effect from each command
time on; :func:`carry` integrates a measured state forward through them, exactly (the
accelerations are piecewise constant). Pure numpy, shared-clock seconds.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence

import numpy as np


class CommandHistory:
    """Accelerations (local NED, m/s²) commanded to one vehicle, each from its time ``t_s`` on
    (shared clock); entries older than ``keep_s`` before the newest are dropped (one older
    is kept: it is still in effect at the window's start)."""

    def __init__(self, keep_s: float) -> None:
        if not keep_s > 0:
            raise ValueError(f"CommandHistory keep_s {keep_s!r} must be > 0")
        self.keep_s = float(keep_s)
        self.t_s: list[float] = []
        self.u: list[np.ndarray] = []

    def add(self, t_s: float, u_ned_m_s2: np.ndarray) -> None:
        """The command in effect from ``t_s`` on (times must not go back)."""
        if self.t_s and t_s < self.t_s[-1]:
            raise ValueError(f"command at t={t_s} s before the last one ({self.t_s[-1]} s)")
        self.t_s.append(float(t_s))
        self.u.append(np.array(u_ned_m_s2, float))
        cut = bisect.bisect_right(self.t_s, t_s - self.keep_s) - 1
        if cut > 0:
            del self.t_s[:cut], self.u[:cut]

    def __len__(self) -> int:
        return len(self.t_s)


def carry(pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, t_from_s: float, t_to_s: float,
          history: CommandHistory, delay_s: float, u_before_ned_m_s2: np.ndarray,
          ) -> tuple[np.ndarray, np.ndarray]:
    """The state at ``t_to_s`` of a vehicle at (p, v) at ``t_from_s`` that flies, at each time
    s, the command of ``history`` in effect at s − ``delay_s`` (``u_before`` where the history
    has none yet). Exact for piecewise-constant accelerations; t_to ≤ t_from returns (p, v)."""
    p = np.array(pos_ned_m, float)
    v = np.array(vel_ned_m_s, float)
    if t_to_s <= t_from_s:
        return p, v
    # Breakpoints: the command times shifted by the delay, inside (t_from, t_to).
    shifted = [t + delay_s for t in history.t_s]
    cuts = [t_from_s] + [t for t in shifted if t_from_s < t < t_to_s] + [t_to_s]
    for a, b in itertools.pairwise(cuts):
        u = _in_effect(history, shifted, a, u_before_ned_m_s2)
        dt = b - a
        p = p + v * dt + 0.5 * u * dt * dt
        v = v + u * dt
    return p, v


def _in_effect(history: CommandHistory, shifted: Sequence[float], t_s: float,
               u_before: np.ndarray) -> np.ndarray:
    """The acceleration flown just after ``t_s``: the last command whose shifted time ≤ t."""
    k = bisect.bisect_right(shifted, t_s) - 1
    return history.u[k] if k >= 0 else np.asarray(u_before, float)
