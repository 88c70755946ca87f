"""The run's shared clock: ``t_s = S · (source() − epoch)``, ``source`` = ``time.monotonic``.

Every process of a run (ground station, vehicles, workers) is handed the same ``epoch``
(a ``time.monotonic()`` value of the machine) and speedup ``S``; sim_vehicle uses the same
formula, so a time stamp taken in one process means the same instant in the others.

Two time bases meet here. *Simulated* (shared-clock) seconds are what :meth:`now_s` returns
(``t_s``, ``period_sim_s``). *Wall* seconds are what the time source returns
(:meth:`wall_s`, ``timeout_wall_s``): the link's liveness, command timeouts and stream
period are measured in them, on the event loop's clock. The source is injectable: it is
``time.monotonic`` in production (the same clock asyncio's ``loop.time()`` reads) and a
virtual loop's ``loop.time`` in tests (:mod:`gcs.testing`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

TimeSource = Callable[[], float]  # monotonic wall seconds


@dataclass(frozen=True)
class SharedClock:
    """Shared simulated time in seconds. ``epoch_s`` is a value of ``time_source`` (default:
    its reading when the clock is made); ``time_source`` gives monotonic wall seconds."""

    epoch_s: float | None = None
    speedup: float = 1.0
    time_source: TimeSource = field(default=time.monotonic, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.speedup > 0:
            raise ValueError(f"clock speedup must be > 0, got {self.speedup!r}")
        if self.epoch_s is None:
            object.__setattr__(self, "epoch_s", self.time_source())

    def now_s(self) -> float:
        """Shared (simulated) time now: seconds since the epoch, scaled by the speedup."""
        return self.speedup * (self.time_source() - self.epoch_s)

    def wall_s(self) -> float:
        """Monotonic wall seconds now, from the time source (the base of wall timeouts)."""
        return self.time_source()

    def monotonic_at(self, t_s: float) -> float:
        """The time-source (``time.monotonic()``) value at which the shared clock reads ``t_s``."""
        return self.epoch_s + t_s / self.speedup

    def wall_seconds(self, dt_s: float) -> float:
        """Real seconds that elapse while the shared clock advances by ``dt_s``."""
        return dt_s / self.speedup
