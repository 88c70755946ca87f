"""Runtime control limits (the PX4 MPC_* parameters map onto these)."""

from __future__ import annotations

import math
from dataclasses import dataclass


class LimitsError(ValueError):
    """A ControlLimits value is out of range (names the field and the value)."""


@dataclass
class ControlLimits:
    """Velocity and tilt limits of the position controller; SI units, radians.

    ``xy_vel_max_m_s``: MPC_XY_VEL_MAX; ``z_vel_max_up_m_s``: MPC_Z_VEL_MAX_UP;
    ``z_vel_max_dn_m_s``: MPC_Z_VEL_MAX_DN; ``tilt_max_rad``: MPC_TILTMAX_AIR (degrees in PX4,
    radians here).
    """

    xy_vel_max_m_s: float = 12.0
    z_vel_max_up_m_s: float = 3.0
    z_vel_max_dn_m_s: float = 1.5
    tilt_max_rad: float = math.radians(45.0)

    def validated(self) -> ControlLimits:
        """Return self after checking every field; raise LimitsError naming the bad field."""
        for name in ("xy_vel_max_m_s", "z_vel_max_up_m_s", "z_vel_max_dn_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise LimitsError(f"ControlLimits.{name} = {value!r}: must be a finite number > 0")
        tilt = self.tilt_max_rad
        if not (isinstance(tilt, int | float) and 0.0 < tilt < math.pi / 2):
            raise LimitsError(
                f"ControlLimits.tilt_max_rad = {tilt!r}: must be in (0, pi/2) radians"
            )
        return self
