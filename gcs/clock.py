"""The run's shared clock: ``t_s = S · (time.monotonic() − epoch)``.

Every process of a run (ground station, vehicles, workers) is handed the same ``epoch``
(a ``time.monotonic()`` value of the machine) and speedup ``S``; sim_vehicle uses the same
formula, so a time stamp taken in one process means the same instant in the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass(frozen=True)
class SharedClock:
    """Shared simulated time in seconds. ``epoch_s`` is a ``time.monotonic()`` value."""

    epoch_s: float = field(default_factory=time.monotonic)
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if not self.speedup > 0:
            raise ValueError(f"clock speedup must be > 0, got {self.speedup!r}")

    def now_s(self) -> float:
        """Shared time now (seconds since the epoch, scaled by the speedup)."""
        return self.speedup * (time.monotonic() - self.epoch_s)

    def monotonic_at(self, t_s: float) -> float:
        """The ``time.monotonic()`` value at which the shared clock reads ``t_s``."""
        return self.epoch_s + t_s / self.speedup

    def wall_seconds(self, dt_s: float) -> float:
        """Real seconds that elapse while the shared clock advances by ``dt_s``."""
        return dt_s / self.speedup
