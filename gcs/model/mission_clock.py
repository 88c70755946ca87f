"""The mission clock: how plan time τ maps to the shared clock once the fleet is airborne.

A planned mission is computed on plan time τ (seconds from the plan's start). It is flown on
the shared clock t (the ground station's clock, in seconds, that stamps every vehicle state):
``τ = t − offset_s``. The offset is only known once the fleet has taken off, so the ground
station publishes it; every publication carries an ``epoch``: a clock with a higher epoch
replaces the one held, one with an older or equal epoch is ignored (re-publications of the same
clock are harmless, a re-timed mission gets a new epoch).

Pure: no I/O, no clock reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_EPOCH = 2**64 - 1  # the wire carries the epoch as uint64


@dataclass(frozen=True)
class MissionClock:
    """Plan time τ = shared time − ``offset_s`` (seconds), valid from ``epoch`` on."""

    offset_s: float
    epoch: int = 1

    def __post_init__(self) -> None:
        offset = self.offset_s
        if isinstance(offset, bool) or not isinstance(offset, int | float):
            raise ValueError(f"mission clock: offset_s {offset!r} must be a number (seconds)")
        if not math.isfinite(offset):
            raise ValueError(f"mission clock: offset_s {offset!r} must be finite")
        object.__setattr__(self, "offset_s", float(offset))
        epoch = self.epoch
        if isinstance(epoch, bool) or not isinstance(epoch, int) or not 0 <= epoch <= MAX_EPOCH:
            raise ValueError(f"mission clock: epoch {epoch!r} must be an int in 0..{MAX_EPOCH}")

    def plan_time_s(self, t_shared_s: float) -> float:
        """Plan time τ [s] at shared-clock time ``t_shared_s`` [s]."""
        return t_shared_s - self.offset_s

    def shared_time_s(self, tau_s: float) -> float:
        """Shared-clock time [s] at plan time ``tau_s`` [s]."""
        return tau_s + self.offset_s

    def replaces(self, held: MissionClock | None) -> bool:
        """Whether this clock supersedes ``held`` (none held, or a strictly older epoch)."""
        return held is None or self.epoch > held.epoch
