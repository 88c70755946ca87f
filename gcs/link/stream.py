"""Setpoint streaming, owned by the link: per vehicle the latest time-stamped reference,
sampled at send time.

Rules (each enforced here, each tested):

- One timer on the event loop ticks at ``rate_hz`` (default 20 Hz; below 2 Hz is refused
  with :class:`StreamRateError`, since PX4 drops offboard below that). Ticks are scheduled on
  absolute deadlines; a late tick is measured (``stats.lateness_s``) and a missed one skipped,
  never bunched.
- At each tick every enabled vehicle's reference is sampled at the shared-clock time of the
  tick: a :class:`~gcs.model.trajectory.Trajectory` (Hermite sample) or a single point. It
  goes out as SET_POSITION_TARGET_LOCAL_NED with position + velocity + acceleration
  feed-forward + yaw (``codec.MASK_POS_VEL_ACC_YAW``; without yaw when yaw is NaN),
  converted into the vehicle's own frame.
- A reference that has expired (or none at all) becomes a *hold at the vehicle's current
  position*, latched when the hold begins (zero velocity and acceleration, current yaw) —
  never the stale last target. A new reference ends the hold.
- A sample that is not finite or lies outside the geofence is not sent: it is refused and
  reported (:class:`SetpointRefused`), and the vehicle gets the hold instead; if even the hold
  is invalid (no position yet, unknown frame offset, outside the fence) nothing is sent.
- Streaming for a vehicle may start before the switch to offboard (PX4 requires a fresh
  setpoint to engage it).
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcs.clock import SharedClock
from gcs.link import codec
from gcs.link.frames import FrameOffsets
from gcs.link.network import Network
from gcs.link.telemetry import Telemetry
from gcs.model.trajectory import Setpoint, Trajectory
from gcs.model.world import Bounds

MIN_RATE_HZ = 2.0
_ZERO3 = np.zeros(3)


class StreamRateError(ValueError):
    """A stream rate below :data:`MIN_RATE_HZ` (or not finite)."""


class SetpointRejectedError(ValueError):
    """A reference refused when it was set (non-finite, or outside the geofence)."""


@dataclass(frozen=True)
class PointReference:
    """Hold one point (fleet NED) until ``t_end_s`` (shared clock; inf = no expiry)."""

    pos_ned_m: np.ndarray
    yaw_rad: float = math.nan
    t_end_s: float = math.inf

    def expired(self, t_s: float) -> bool:
        return t_s > self.t_end_s

    def sample(self, t_s: float) -> Setpoint:
        return Setpoint(t_s, self.pos_ned_m, _ZERO3, _ZERO3, self.yaw_rad)


Reference = Trajectory | PointReference


@dataclass(frozen=True)
class SetpointRefused:
    sysid: int
    t_s: float
    reason: str


class StreamStats:
    __slots__ = ("holds", "lateness_s", "refused", "sent", "skipped_ticks", "ticks")

    def __init__(self) -> None:
        self.ticks = self.sent = self.refused = self.holds = self.skipped_ticks = 0
        self.lateness_s: deque[float] = deque(maxlen=20000)  # tick time − its deadline


class _Entry:
    __slots__ = ("enabled", "hold", "reference", "refusing")

    def __init__(self) -> None:
        self.reference: Reference | None = None
        self.hold: Setpoint | None = None
        self.enabled = False
        self.refusing = False  # inside a run of refusals (report only its first)


class SetpointStream:
    """Streams setpoints to every enabled vehicle. ``start()`` on the loop, ``close()``."""

    def __init__(self, network: Network, telemetry: Telemetry, frames: FrameOffsets,
                 clock: SharedClock, rate_hz: float = 20.0, geofence: Bounds | None = None,
                 target_compid: int | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= MIN_RATE_HZ):
            raise StreamRateError(
                f"setpoint rate {rate_hz!r} Hz refused: must be ≥ {MIN_RATE_HZ} Hz")
        self.network, self.telemetry, self.frames, self.clock = network, telemetry, frames, clock
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz  # wall-clock seconds between ticks
        self.geofence = geofence
        self._fence_lo = None if geofence is None else geofence.min_ned_m.tolist()
        self._fence_hi = None if geofence is None else geofence.max_ned_m.tolist()
        self.target_compid = target_compid  # None: each vehicle's autopilot component
        self.stats = StreamStats()
        self._entries: dict[int, _Entry] = {}
        self._listeners: list[Callable[[SetpointRefused], None]] = []
        self._handle: asyncio.TimerHandle | None = None
        self._deadline = 0.0

    # ------------------------------------------------------------ API
    def set_reference(self, sysid: int, reference: Reference) -> None:
        """Replace ``sysid``'s reference (fleet frame). Points are checked now."""
        if isinstance(reference, PointReference):
            reason = self._invalid(reference.pos_ned_m, reference.yaw_rad)
            if reason:
                raise SetpointRejectedError(f"vehicle {sysid}: point refused: {reason}")
        entry = self._entry(sysid)
        entry.reference = reference
        entry.hold = None

    def set_point(self, sysid: int, pos_ned_m: np.ndarray, yaw_rad: float = math.nan,
                  valid_for_s: float = math.inf) -> None:
        """Shorthand: hold ``pos_ned_m`` for ``valid_for_s`` shared-clock seconds from now."""
        pos = np.asarray(pos_ned_m, float).reshape(3)
        self.set_reference(sysid, PointReference(pos, yaw_rad, self.clock.now_s() + valid_for_s))

    def enable(self, sysid: int) -> None:
        """Start streaming to ``sysid`` (a hold at its position until a reference arrives)."""
        self._entry(sysid).enabled = True

    def disable(self, sysid: int) -> None:
        self._entry(sysid).enabled = False

    def streaming(self, sysid: int) -> bool:
        entry = self._entries.get(sysid)
        return entry is not None and entry.enabled

    def is_holding(self, sysid: int) -> bool:
        entry = self._entries.get(sysid)
        return entry is not None and entry.hold is not None

    def on_refused(self, listener: Callable[[SetpointRefused], None]) -> None:
        self._listeners.append(listener)

    def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._deadline = loop.time() + self.period_s
        self._handle = loop.call_at(self._deadline, self._on_timer)

    def close(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    # ------------------------------------------------------------ the tick
    def _on_timer(self) -> None:
        loop = asyncio.get_running_loop()
        now = loop.time()
        self.stats.lateness_s.append(now - self._deadline)
        try:
            self.tick()
        finally:  # whatever happened in this tick, the stream keeps its schedule
            self._schedule_next(loop, now)

    def _schedule_next(self, loop: asyncio.AbstractEventLoop, now: float) -> None:
        self._deadline += self.period_s
        if self._deadline <= now:  # more than a period late: skip, do not bunch
            missed = int((now - self._deadline) / self.period_s) + 1
            self.stats.skipped_ticks += missed
            self._deadline += missed * self.period_s
        self._handle = loop.call_at(self._deadline, self._on_timer)

    def tick(self, t_s: float | None = None) -> None:
        """Send one setpoint to every enabled vehicle, sampled at ``t_s`` (default now)."""
        t = self.clock.now_s() if t_s is None else t_s
        self.stats.ticks += 1
        stamp_ms = int(t * 1000.0)
        for sysid, entry in self._entries.items():
            if entry.enabled:
                self._send_one(sysid, entry, t, stamp_ms)

    def _send_one(self, sysid: int, entry: _Entry, t: float, stamp_ms: int) -> None:
        offset = self.frames.offset(sysid)
        if offset is None:
            self._refuse(sysid, entry, t, "frame offset of the vehicle unknown")
            return
        sp = None
        ref = entry.reference
        if ref is not None and not ref.expired(t):
            sp = ref.sample(t)
            reason = self._invalid(sp.pos_ned_m, sp.yaw_rad, sp)
            if reason:
                self._refuse(sysid, entry, t, reason)
                sp = None
                entry.reference = None  # never resume a reference that went bad
        if sp is None:
            sp = entry.hold or self._latch_hold(sysid, entry, t)
            if sp is None:
                return
        own = Setpoint(t, sp.pos_ned_m - offset, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
        try:
            compid = self.target_compid
            if compid is None:
                route = self.network.route(sysid)
                compid = route.compid if route is not None else 1
            msg = codec.encode_setpoint(own, sysid, compid, stamp_ms)
        except codec.NonFiniteError as exc:  # e.g. a non-finite frame offset
            self._refuse(sysid, entry, t, str(exc))
            return
        if self.network.send(msg, sysid):
            self.stats.sent += 1
            entry.refusing = False

    def _latch_hold(self, sysid: int, entry: _Entry, t: float) -> Setpoint | None:
        snap = self.telemetry.snapshot(sysid)
        if snap is None or not snap.has_position:
            self._refuse(sysid, entry, t, "no position known for a hold")
            return None
        yaw = snap.yaw_rad if math.isfinite(snap.yaw_rad) else math.nan
        hold = Setpoint(t, snap.pos_ned_m.copy(), _ZERO3, _ZERO3, yaw)
        reason = self._invalid(hold.pos_ned_m, yaw)
        if reason:
            self._refuse(sysid, entry, t, f"hold refused: {reason}")
            return None
        entry.hold = hold
        entry.reference = None
        self.stats.holds += 1
        return hold

    def _invalid(self, pos: np.ndarray, yaw: float, sp: Setpoint | None = None) -> str:
        """Why a setpoint may not go out ("" when it may). Plain floats: this runs per send."""
        p = pos.tolist()
        # A sum of floats is finite exactly when every term is (or it overflowed: refused too).
        total = p[0] + p[1] + p[2]
        if sp is not None:
            total += sum(sp.vel_ned_m_s.tolist()) + sum(sp.acc_ned_m_s2.tolist())
        if not math.isfinite(total):
            return "non-finite value"
        if math.isinf(yaw):
            return "non-finite yaw"
        if self._fence_lo is not None and not (
                self._fence_lo[0] <= p[0] <= self._fence_hi[0]
                and self._fence_lo[1] <= p[1] <= self._fence_hi[1]
                and self._fence_lo[2] <= p[2] <= self._fence_hi[2]):
            return f"position {[round(v, 3) for v in p]} outside the geofence"
        return ""

    def _refuse(self, sysid: int, entry: _Entry, t: float, reason: str) -> None:
        self.stats.refused += 1
        if entry.refusing:
            return
        entry.refusing = True
        event = SetpointRefused(sysid, t, reason)
        for listener in self._listeners:
            listener(event)

    def _entry(self, sysid: int) -> _Entry:
        entry = self._entries.get(sysid)
        if entry is None:
            entry = self._entries[sysid] = _Entry()
        return entry
