"""Setpoint streaming, owned by the link: per vehicle the latest time-stamped reference,
sampled at send time.

Rules (each enforced here, each tested):

- One timer on the event loop streams at ``rate_hz`` (default 20 Hz; below 2 Hz is refused
  with :class:`StreamRateError`, since PX4 drops offboard below that). The period is split
  into ``sub_ticks`` phases (default :data:`SUB_TICKS` = 10): the k-th vehicle the stream
  learns of gets the fixed phase slot ``k mod sub_ticks`` and is sent at
  ``t0 + n·period + slot·period/sub_ticks`` — one small burst per sub-tick instead of one
  burst of N per period, so each vehicle's own send instants are evenly spaced. Every
  sub-tick is scheduled on that absolute grid (never relative to the previous wake); empty
  slots are not woken (slot 0 always is: it counts ``stats.ticks``, one per period). A late
  sub-tick is measured (``stats.lateness_s``) and still sent; a wake more than a period late
  serves its slot's latest passed deadline and the woken sub-ticks in between are skipped
  (``stats.skipped_ticks`` counts them), never bunched: the grid is walked in order, so no
  vehicle gets two setpoints for one period.
- Send deadlines come before inbound parsing: the stream hooks
  :meth:`Network.before_read`, and a deadline that has passed when a datagram is about to be
  parsed is served there and then (:meth:`SetpointStream.poll_due`), not after the rest of
  the loop iteration (``serve_on_read=False`` turns this off, for an A/B). With one socket
  per vehicle, the event loop reads one datagram per ready socket per iteration, so 100
  vehicles' telemetry arriving together makes one long iteration that would otherwise delay
  the timer by milliseconds. ``stats.served_early`` counts these.
- At its sub-tick each enabled vehicle's reference is sampled at the shared-clock time of
  the send: a :class:`~gcs.model.trajectory.Trajectory` (Hermite sample) or a single point. It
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
- An optional setpoint filter (:meth:`SetpointStream.set_filter`, e.g. the safety supervisor)
  sees every setpoint about to go out, sampled or hold, as ``(sysid, t_s, setpoint)`` and
  returns the one to send; what it returns passes the same checks (a refused filtered sample
  falls back to the hold; a refused filtered hold sends the hold unfiltered).
"""

from __future__ import annotations

import asyncio
import bisect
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
SUB_TICKS = 10  # phase slots per period (vehicle k sends in slot k mod SUB_TICKS)
_ZERO3 = np.zeros(3)
SetpointFilter = Callable[[int, float, Setpoint], Setpoint]  # (sysid, t_s shared, sample)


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
    __slots__ = ("holds", "lateness_s", "refused", "sent", "served_early", "skipped_ticks",
                 "ticks")

    def __init__(self) -> None:
        self.ticks = self.sent = self.refused = self.holds = self.skipped_ticks = 0
        self.served_early = 0  # sub-ticks served from the receive path (poll_due), not the timer
        self.lateness_s: deque[float] = deque(maxlen=20000)  # sub-tick wake − its deadline, s


class _Entry:
    __slots__ = ("enabled", "hold", "reference", "refusing", "slot")

    def __init__(self, slot: int) -> None:
        self.slot = slot  # fixed phase slot within the period
        self.reference: Reference | None = None
        self.hold: Setpoint | None = None
        self.enabled = False
        self.refusing = False  # inside a run of refusals (report only its first)


class SetpointStream:
    """Streams setpoints to every enabled vehicle. ``start()`` on the loop, ``close()``."""

    def __init__(self, network: Network, telemetry: Telemetry, frames: FrameOffsets,
                 clock: SharedClock, rate_hz: float = 20.0, geofence: Bounds | None = None,
                 target_compid: int | None = None, sub_ticks: int = SUB_TICKS,
                 serve_on_read: bool = True) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= MIN_RATE_HZ):
            raise StreamRateError(
                f"setpoint rate {rate_hz!r} Hz refused: must be ≥ {MIN_RATE_HZ} Hz")
        if isinstance(sub_ticks, bool) or not isinstance(sub_ticks, int) or sub_ticks < 1:
            raise ValueError(f"sub_ticks {sub_ticks!r} refused: must be an integer ≥ 1")
        self.network, self.telemetry, self.frames, self.clock = network, telemetry, frames, clock
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz  # wall-clock seconds between ticks
        self.sub_ticks = sub_ticks  # phase slots per period
        self.geofence = geofence
        self._fence_lo = None if geofence is None else geofence.min_ned_m.tolist()
        self._fence_hi = None if geofence is None else geofence.max_ned_m.tolist()
        self.target_compid = target_compid  # None: each vehicle's autopilot component
        self.stats = StreamStats()
        self._entries: dict[int, _Entry] = {}
        self._listeners: list[Callable[[SetpointRefused], None]] = []
        self._slots: list[list[tuple[int, _Entry]]] = [[] for _ in range(sub_ticks)]
        self._active = [0]  # slots the timer wakes (sorted): 0 and every non-empty one
        self._loop: asyncio.AbstractEventLoop | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._t0 = 0.0  # loop time (s) of sub-tick 0 of period 0
        self._index = 0  # the scheduled sub-tick: period · sub_ticks + slot
        self._deadline = 0.0
        self._hooked = not serve_on_read  # poll_due registered with the network (or not wanted)
        self._filter: SetpointFilter | None = None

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

    def slot_of(self, sysid: int) -> int | None:
        """``sysid``'s phase slot: it is sent ``slot · period_s / sub_ticks`` s into each period."""
        entry = self._entries.get(sysid)
        return None if entry is None else entry.slot

    def set_filter(self, setpoint_filter: SetpointFilter | None) -> None:
        """Pass every setpoint about to be sent through ``setpoint_filter`` (None: none)."""
        self._filter = setpoint_filter

    def on_refused(self, listener: Callable[[SetpointRefused], None]) -> None:
        self._listeners.append(listener)

    def start(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        """Start the timer on ``loop`` (default: the running loop; tests pass a fake one)."""
        self._loop = loop = loop or asyncio.get_running_loop()
        self._t0 = loop.time() + self.period_s
        self._index = 0
        self._deadline = self._t0
        self._handle = loop.call_at(self._deadline, self._on_timer)
        if not self._hooked:
            self.network.before_read(self.poll_due)
            self._hooked = True

    def poll_due(self) -> None:
        """Serve the scheduled sub-tick now if its deadline has passed (called before each
        inbound datagram is parsed; a float compare when nothing is due)."""
        handle = self._handle
        if handle is not None and self._loop.time() >= self._deadline:
            handle.cancel()
            self.stats.served_early += 1
            self._on_timer()

    def close(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    # ------------------------------------------------------------ the tick
    def _on_timer(self) -> None:
        loop = self._loop
        now = loop.time()
        late = now - self._deadline
        self.stats.lateness_s.append(late)
        if late >= self.period_s:  # this slot's later deadlines passed too: serve the latest
            index = self._index + int(late / self.period_s) * self.sub_ticks
            self.stats.skipped_ticks += self._active_before(index) - self._active_before(
                self._index)  # every woken sub-tick in between is skipped, never bunched
            self._index = index
        slot = self._index % self.sub_ticks
        try:
            if slot == 0:
                self.stats.ticks += 1
            self.tick_slot(slot)
        finally:  # whatever happened in this sub-tick, the stream keeps its schedule
            self._schedule_next(loop)

    def _grid_s(self, index: int) -> float:
        """Loop time (s) of sub-tick ``index`` (period · sub_ticks + slot) on the absolute grid."""
        return self._t0 + index * self.period_s / self.sub_ticks

    def _next_active(self, index: int) -> int:
        """The first sub-tick ≥ ``index`` whose slot is woken."""
        period, slot = divmod(index, self.sub_ticks)
        k = bisect.bisect_left(self._active, slot)
        if k < len(self._active):
            return period * self.sub_ticks + self._active[k]
        return (period + 1) * self.sub_ticks  # slot 0 is always woken

    def _active_before(self, index: int) -> int:
        """How many woken sub-ticks precede sub-tick ``index``."""
        period, slot = divmod(index, self.sub_ticks)
        return period * len(self._active) + bisect.bisect_left(self._active, slot)

    def _schedule_next(self, loop: asyncio.AbstractEventLoop) -> None:
        # The served sub-tick was less than a period late (see _on_timer), so the next one's
        # deadline lies less than a period in the past at most: it runs, late, and is measured.
        self._index = index = self._next_active(self._index + 1)
        self._deadline = self._grid_s(index)
        self._handle = loop.call_at(self._deadline, self._on_timer)

    def tick(self, t_s: float | None = None) -> None:
        """Send one setpoint to every enabled vehicle, sampled at ``t_s`` (default now)."""
        t = self.clock.now_s() if t_s is None else t_s
        self.stats.ticks += 1
        stamp_ms = int(t * 1000.0)
        for sysid, entry in self._entries.items():
            if entry.enabled:
                self._send_one(sysid, entry, t, stamp_ms)

    def tick_slot(self, slot: int, t_s: float | None = None) -> None:
        """Send one setpoint to every enabled vehicle of phase ``slot``, sampled at ``t_s``
        (shared-clock s; default now: the sub-tick's own send time)."""
        t = self.clock.now_s() if t_s is None else t_s
        stamp_ms = int(t * 1000.0)
        for sysid, entry in self._slots[slot]:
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
            if self._filter is not None:
                sp = self._filter(sysid, t, sp)
            reason = self._invalid(sp.pos_ned_m, sp.yaw_rad, sp)
            if reason:
                self._refuse(sysid, entry, t, reason)
                sp = None
                entry.reference = None  # never resume a reference that went bad
        if sp is None:
            sp = entry.hold or self._latch_hold(sysid, entry, t)
            if sp is None:
                return
            if self._filter is not None:
                filtered = self._filter(sysid, t, sp)
                if not self._invalid(filtered.pos_ned_m, filtered.yaw_rad, filtered):
                    sp = filtered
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
            slot = len(self._entries) % self.sub_ticks
            entry = self._entries[sysid] = _Entry(slot)
            self._slots[slot].append((sysid, entry))
            if slot not in self._active:
                bisect.insort(self._active, slot)
        return entry
