"""When a vehicle process ends by itself: its ground station is gone and nothing flies.

Simulated vehicles outlive the ground station that started them (so their failsafes run, as
real vehicles' would), but must not run forever once it is gone. With
``--exit-without-gcs SIM_S`` a process ends (exit code 0) once

- no vehicle of it heard a GCS HEARTBEAT for ``SIM_S`` simulated seconds (counted from the
  process start, so a ground station that died before the first heartbeat counts too), and
  every vehicle has been disarmed (landed and auto-disarmed, or killed by a fault) for
  ``DONE_LINGER_SIM_S``, so that at least one 1 Hz HEARTBEAT told any listener; or
- no GCS was heard for ``--exit-without-gcs-max`` simulated seconds (default
  ``ORPHAN_MAX_SIM_S``), armed or not: the bound for failsafes that never land (PX4
  NAV_DLL_ACT 0 or 1 hover until the battery is empty).

``sim-fleet`` forwards both options to each vehicle process and exits 0 when every one of them
has exited 0 by itself.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

ORPHAN_MAX_SIM_S = 300.0  # COM_DL_LOSS_T's own maximum (PX4: 300 s)
DONE_LINGER_SIM_S = 2.0  # two HEARTBEAT periods
CHECK_PERIOD_WALL_S = 0.1  # the rule reads every vehicle: not at every wake-up of the loop


class OrphanError(ValueError):
    """Bad --exit-without-gcs / --exit-without-gcs-max values (names the option)."""


class Host(Protocol):
    """What the rule reads of a running process (sim_vehicle.autopilot.runner.VehicleHost)."""

    def sim_time_s(self) -> float: ...
    def vehicles_done(self) -> bool: ...
    def last_gcs_heartbeat_s(self) -> float: ...


@dataclass
class OrphanRule:
    """The exit rule above; ``after_s`` None = never exit by itself."""

    after_s: float | None
    max_s: float = ORPHAN_MAX_SIM_S
    reason: str = ""  # set when done() first answers True
    _next_check_wall_s: float = -math.inf
    _done_since_s: float | None = None

    @classmethod
    def from_options(cls, after_s: float | None, max_s: float) -> OrphanRule:
        if after_s is not None and not (math.isfinite(after_s) and after_s > 0):
            raise OrphanError(f"--exit-without-gcs {after_s!r}: must be > 0 simulated seconds")
        if not (math.isfinite(max_s) and max_s > 0):
            raise OrphanError(f"--exit-without-gcs-max {max_s!r}: must be > 0 simulated "
                              "seconds")
        if after_s is not None and max_s < after_s:
            raise OrphanError(f"--exit-without-gcs-max {max_s!r}: must be >= "
                              f"--exit-without-gcs {after_s!r}")
        return cls(after_s, max_s)

    def done(self, host: Host) -> bool:
        """Whether the process should end now."""
        if self.after_s is None:
            return False
        now = time.monotonic()
        if now < self._next_check_wall_s:
            return False
        self._next_check_wall_s = now + CHECK_PERIOD_WALL_S
        t_s = host.sim_time_s()
        if not host.vehicles_done():
            self._done_since_s = None
        elif self._done_since_s is None:
            self._done_since_s = t_s
        silent_s = t_s - host.last_gcs_heartbeat_s()
        if silent_s > self.max_s:
            self.reason = (f"no GCS heartbeat for {silent_s:.1f} s (simulated), more than "
                           f"--exit-without-gcs-max {self.max_s:g}")
            return True
        if (silent_s > self.after_s and self._done_since_s is not None
                and t_s - self._done_since_s >= DONE_LINGER_SIM_S):
            self.reason = (f"no GCS heartbeat for {silent_s:.1f} s (simulated) and every "
                           "vehicle disarmed")
            return True
        return False
