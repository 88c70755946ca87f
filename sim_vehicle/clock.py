"""One clock for a whole simulated fleet: t_sim = S * (time.monotonic() - epoch).

Every process of a run (vehicles, obstacles, the ground station) is handed the same epoch (a
``time.monotonic()`` reading, in seconds; on Linux CLOCK_MONOTONIC is shared by all processes of
one machine) and the same speedup S, so their simulated times agree without any messages.
Physics, control and telemetry rates are all rates of *simulated* time; wall time only decides
when a process wakes up to catch up with the clock.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass


class ClockError(ValueError):
    """A bad epoch or speedup (the message names the option and the value)."""


@dataclass(frozen=True)
class SimClock:
    """Simulated time t_sim = speedup * (monotonic now - epoch_monotonic_s), in seconds."""

    epoch_monotonic_s: float
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.epoch_monotonic_s, int | float)
                and math.isfinite(self.epoch_monotonic_s)):
            raise ClockError(f"--epoch = {self.epoch_monotonic_s!r}: must be a finite number "
                             "of seconds on time.monotonic()")
        if not (isinstance(self.speedup, int | float) and math.isfinite(self.speedup)
                and self.speedup > 0.0):
            raise ClockError(f"--speedup = {self.speedup!r}: must be a finite number > 0")

    @classmethod
    def from_options(cls, epoch_monotonic_s: float | None, speedup: float) -> SimClock:
        """The clock of ``--epoch``/``--speedup`` (no epoch: simulated time 0 is now).

        An epoch more than an hour in the future is refused: it is almost certainly a
        ``time.time()`` reading, and the process would wait for it forever."""
        now = time.monotonic()
        if epoch_monotonic_s is None:
            return cls(now, speedup)
        clock = cls(epoch_monotonic_s, speedup)
        if epoch_monotonic_s > now + 3600.0:
            raise ClockError(f"--epoch = {epoch_monotonic_s!r}: {epoch_monotonic_s - now:.0f} s "
                             "in the future; pass a time.monotonic() reading, not time.time()")
        return clock

    @classmethod
    def starting_now(cls, speedup: float = 1.0) -> SimClock:
        """A clock whose simulated time is 0 at this instant."""
        return cls(time.monotonic(), speedup)

    def now_s(self) -> float:
        """Simulated time now [s] (negative before the epoch)."""
        return self.sim_at(time.monotonic())

    def sim_at(self, monotonic_s: float) -> float:
        """Simulated time [s] at a given time.monotonic() reading."""
        return self.speedup * (monotonic_s - self.epoch_monotonic_s)

    def wall_at(self, t_sim_s: float) -> float:
        """The time.monotonic() reading at which simulated time reaches ``t_sim_s``."""
        return self.epoch_monotonic_s + t_sim_s / self.speedup

    def wall_period_s(self, sim_period_s: float) -> float:
        """Wall seconds that pass while ``sim_period_s`` of simulated time pass."""
        return sim_period_s / self.speedup

    def sleep_until(self, t_sim_s: float) -> None:
        """Sleep (wall time) until simulated time reaches ``t_sim_s``; return at once if past."""
        delay = self.wall_at(t_sim_s) - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
