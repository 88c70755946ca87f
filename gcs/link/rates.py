"""Telemetry and setpoint rates that fit a link (pure; used by :mod:`gcs.link.preflight`).

:func:`budget_rates`: the rates that fit a serial link. Bytes on the wire are MAVLink 2 frames
(12 bytes of header + CRC around the payload), 10 bits per byte (8N1). A radio link is shared
by both directions (SiK radios are time-division duplex), so downlink telemetry, uplink
setpoints and both heartbeats share ``utilisation × baud / 10`` bytes/s. When the wanted rates
do not fit, every rate is scaled by one common factor (never below its floor); when even the
floors do not fit, :class:`BudgetError`. One vehicle with position, attitude and setpoints at
50 Hz needs 7250 B/s: more than the 5760 B/s a 57600-baud radio carries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.errors import UserError
from gcs.link.mavlink_env import mavlink

FRAME_OVERHEAD_B = 12  # MAVLink 2: 10 header bytes + 2 CRC (unsigned)
BITS_PER_BYTE = 10  # 8N1 serial framing
DEFAULT_UTILISATION = 0.8


def frame_bytes(msg_id: int) -> int:
    """Bytes of one MAVLink 2 frame of ``msg_id`` (full payload, unsigned)."""
    cls = mavlink.mavlink_map[msg_id]
    return cls.unpacker.size + FRAME_OVERHEAD_B


# ------------------------------------------------------------------ telemetry rates
@dataclass(frozen=True)
class StreamNeed:
    """A message the ground station wants at ``rate_hz``, and never below ``floor_hz``."""

    msg_id: int
    rate_hz: float
    floor_hz: float

    @property
    def name(self) -> str:
        return mavlink.mavlink_map[self.msg_id].msgname

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz >= self.floor_hz > 0):
            raise ValueError(f"{self.name}: need rate ≥ floor > 0 Hz, got {self}")


#: What the link uses: position for planning, attitude for yaw, state for landing/battery.
DEFAULT_NEEDS: tuple[StreamNeed, ...] = (
    StreamNeed(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0, 4.0),
    StreamNeed(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0, 1.0),
    StreamNeed(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0, 0.5),
    StreamNeed(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0, 0.2),
    StreamNeed(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2.0, 0.5),
)
SETPOINT_FLOOR_HZ = 2.0  # PX4 leaves offboard below 2 Hz


class BudgetError(UserError):
    """Even the floor rates do not fit the link."""


@dataclass(frozen=True)
class RateBudget:
    """Rates chosen for one link (Hz per message name) and the bytes/s they use."""

    rates_hz: dict[int, float]
    setpoint_hz: float
    bytes_per_s: float
    capacity_bytes_per_s: float  # inf for links without a baud rate
    scale: float  # 1.0 = everything as wanted
    vehicles: int

    def describe(self) -> str:
        names = ", ".join(f"{mavlink.mavlink_map[m].msgname} {r:.1f} Hz"
                          for m, r in self.rates_hz.items())
        if math.isinf(self.capacity_bytes_per_s):
            return f"{self.vehicles} vehicle(s): {names}; setpoints {self.setpoint_hz:.1f} Hz"
        verdict = "as wanted" if self.scale >= 1.0 else f"scaled ×{self.scale:.2f} to fit"
        return (f"{self.vehicles} vehicle(s) on {self.capacity_bytes_per_s:.0f} B/s: {names}; "
                f"setpoints {self.setpoint_hz:.1f} Hz; {self.bytes_per_s:.0f} B/s ({verdict})")


def link_bytes_per_s(rates_hz: dict[int, float], setpoint_hz: float, vehicles: int) -> float:
    """Bytes/s both ways for ``vehicles`` vehicles: telemetry, setpoints, two heartbeats."""
    per_vehicle = sum(r * frame_bytes(m) for m, r in rates_hz.items())
    per_vehicle += setpoint_hz * frame_bytes(mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)
    per_vehicle += 1.0 * frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT)  # vehicle's heartbeat
    gcs_heartbeat = 1.0 * frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
    return vehicles * per_vehicle + gcs_heartbeat


def budget_rates(needs: tuple[StreamNeed, ...], setpoint_hz: float, vehicles: int,
                 baud: int | None, utilisation: float = DEFAULT_UTILISATION) -> RateBudget:
    """Rates for ``vehicles`` vehicles sharing one link of ``baud`` (None = no limit)."""
    if vehicles < 1:
        raise ValueError(f"vehicles must be ≥ 1, got {vehicles}")
    if not (0 < utilisation <= 1):
        raise ValueError(f"utilisation must be in (0, 1], got {utilisation}")
    wanted = {n.msg_id: n.rate_hz for n in needs}
    sp_floor = min(SETPOINT_FLOOR_HZ, setpoint_hz)
    if baud is None:
        used = link_bytes_per_s(wanted, setpoint_hz, vehicles)
        return RateBudget(wanted, setpoint_hz, used, math.inf, 1.0, vehicles)
    capacity = utilisation * baud / BITS_PER_BYTE

    def at(scale: float) -> tuple[dict[int, float], float]:
        rates = {n.msg_id: max(n.floor_hz, scale * n.rate_hz) for n in needs}
        return rates, max(sp_floor, scale * setpoint_hz)

    rates, sp = at(1.0)
    used = link_bytes_per_s(rates, sp, vehicles)
    if used <= capacity:
        return RateBudget(rates, sp, used, capacity, 1.0, vehicles)
    floor_rates, floor_sp = at(0.0)
    floor_used = link_bytes_per_s(floor_rates, floor_sp, vehicles)
    if floor_used > capacity:
        raise BudgetError(
            f"{vehicles} vehicle(s) on {baud} baud: even the minimum rates need "
            f"{floor_used:.0f} B/s but the link carries {capacity:.0f} B/s "
            f"({utilisation:.0%} of {baud / BITS_PER_BYTE:.0f}); use fewer vehicles per radio "
            "or a faster link")
    lo, hi = 0.0, 1.0  # bytes/s grow monotonically with the scale: bisect for the largest fit
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if link_bytes_per_s(*at(mid), vehicles) <= capacity:
            lo = mid
        else:
            hi = mid
    rates, sp = at(lo)
    return RateBudget(rates, sp, link_bytes_per_s(rates, sp, vehicles), capacity, lo, vehicles)
