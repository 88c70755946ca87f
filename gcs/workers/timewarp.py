"""A common time warp of the fleet's plan: stop every vehicle *along its plan*, and restart it.

Pausing by holding each vehicle where it is told to be would make every vehicle brake on its
own, each overshooting by its own speed; the verified plan says nothing about those points.
Instead the governor slows *plan time* for the whole fleet at once: the reference time τ of
every global reference follows one ramp, so at every instant all vehicles are at the plan's
positions for one plan time — the geometry the plan verified — only slower.

* **stop** at ``t_stop``: the rate dτ/dt falls linearly from 1 to 0 over ``ramp_s``; τ comes
  to rest at ``t_stop + ramp_s/2`` (a vehicle at plan speed v decelerates at ≤ v/ramp_s);
* **restart** at ``t_restart``: the rate rises from 0 to 1 over ``ramp_s``. The references are
  first shifted by ``shift_s = t_restart + ramp_s/2 − τ_rest`` (the mission clock's offset
  grows by the same amount), so after the ramp τ = t again on the shifted references.

A sample at τ with rate r and dr/dt = ṙ has velocity v(τ)·r and acceleration a(τ)·r² + v(τ)·ṙ
(the chain rule): the setpoints stay consistent with the path. Times are shared seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class TimeWarp:
    """τ(t) for the fleet's global references (shared-clock seconds)."""

    ramp_s: float = 1.5
    stop_at_s: float | None = None  # shared time the stop began
    restart_at_s: float | None = None  # shared time the restart began (after shift)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ramp_s) and self.ramp_s > 0):
            raise ValueError(f"time warp ramp_s must be > 0, got {self.ramp_s!r}")

    @property
    def active(self) -> bool:
        """Stopping, stopped or restarting: the plan is not on its own clock."""
        return self.stop_at_s is not None or self.restart_at_s is not None

    @property
    def stopped(self) -> bool:
        return self.stop_at_s is not None

    def stop(self, t_s: float) -> None:
        if self.stop_at_s is None:
            self.restart_at_s = None
            self.stop_at_s = t_s

    def rest_time_s(self) -> float:
        """The reference time the fleet comes to rest at (stop begun)."""
        return self.stop_at_s + 0.5 * self.ramp_s

    def restart(self, t_s: float) -> float:
        """Begin the restart at ``t_s``; returns the shift the references must take. (Before
        the stop ramp is over the fleet restarts from where τ is then, at rate 0.)"""
        tau_now = self.at(t_s)[0]
        shift = t_s + 0.5 * self.ramp_s - tau_now
        self.stop_at_s, self.restart_at_s = None, t_s
        return shift

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(τ, rate, d rate/dt) at shared time ``t_s``; on the shifted references after a
        restart, and clears itself once a restart ramp is over."""
        T = self.ramp_s
        if self.stop_at_s is not None:
            dt = max(0.0, t_s - self.stop_at_s)
            if dt < T:
                return self.stop_at_s + dt - dt * dt / (2 * T), 1.0 - dt / T, -1.0 / T
            return self.rest_time_s(), 0.0, 0.0
        if self.restart_at_s is not None:
            dt = max(0.0, t_s - self.restart_at_s)
            if dt < T:
                rest = self.restart_at_s + 0.5 * T  # where the fleet stands, shifted axis
                return rest + dt * dt / (2 * T), dt / T, 1.0 / T
            self.restart_at_s = None
        return t_s, 1.0, 0.0
