"""Pure per-vehicle link bookkeeping: liveness and link quality (no I/O, injected time).

Liveness counts *any* message as a sign of life (heartbeats alone flap on lossy links). A
vehicle is LOST after ``lost_after_s`` of silence; the network checks every
``check_period_s`` (0.1 s), so a loss is reported at most that late. It is BACK the moment
it speaks again. Times here are wall-clock monotonic seconds, not the (sped-up) shared clock:
silence is a property of the radio, not of simulated time.

Link quality: message rate over a sliding window and drops from MAVLink sequence numbers
(8-bit, per sender): a forward jump of k > 1 means k − 1 frames lost; a backward step (a
duplicate or reordered frame) is not a drop.
"""

from __future__ import annotations

from collections import deque
from enum import Enum


class LiveState(Enum):
    ALIVE = "alive"
    LOST = "lost"


class Transition(Enum):
    NONE = "none"
    LOST = "lost"
    BACK = "back"


class Liveness:
    """Alive/lost state machine of one vehicle."""

    __slots__ = ("last_heard_s", "lost_after_s", "lost_since_s", "state")

    def __init__(self, now_s: float, lost_after_s: float = 3.0) -> None:
        if not lost_after_s > 0:
            raise ValueError(f"lost_after_s must be > 0, got {lost_after_s!r}")
        self.lost_after_s = lost_after_s
        self.last_heard_s = now_s
        self.state = LiveState.ALIVE
        self.lost_since_s = float("nan")

    def heard(self, now_s: float) -> Transition:
        """A message arrived at ``now_s``: BACK if the vehicle was lost."""
        self.last_heard_s = now_s
        if self.state is LiveState.LOST:
            self.state = LiveState.ALIVE
            return Transition.BACK
        return Transition.NONE

    def check(self, now_s: float) -> Transition:
        """Periodic check: LOST once, when the silence reaches ``lost_after_s``."""
        if self.state is LiveState.ALIVE and now_s - self.last_heard_s >= self.lost_after_s:
            self.state = LiveState.LOST
            self.lost_since_s = now_s
            return Transition.LOST
        return Transition.NONE

    def silence_s(self, now_s: float) -> float:
        return now_s - self.last_heard_s


class SequenceTracker:
    """Counts received and dropped frames from one sender's 8-bit sequence numbers."""

    __slots__ = ("dropped", "last_seq", "received", "reordered")

    def __init__(self) -> None:
        self.last_seq = -1
        self.received = 0
        self.dropped = 0
        self.reordered = 0

    def update(self, seq: int) -> int:
        """Record frame ``seq``; returns how many frames were lost just before it."""
        self.received += 1
        last = self.last_seq
        if last < 0:
            self.last_seq = seq
            return 0
        gap = (seq - last - 1) & 0xFF
        if gap >= 128:  # a step backwards: duplicate or reordered frame, not a loss
            self.reordered += 1
            return 0
        self.last_seq = seq
        self.dropped += gap
        return gap

    @property
    def drop_ratio(self) -> float:
        """Dropped / (received + dropped); 0 before any frame."""
        total = self.received + self.dropped
        return self.dropped / total if total else 0.0


class RateMeter:
    """Message rate (Hz) over a sliding window of periodic samples of a counter."""

    __slots__ = ("_samples", "rate_hz", "window_s")

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, int]] = deque()
        self.rate_hz = 0.0

    def sample(self, now_s: float, count: int) -> float:
        """Record the counter at ``now_s`` and return the rate over the last window."""
        samples = self._samples
        samples.append((now_s, count))
        while len(samples) > 2 and now_s - samples[1][0] >= self.window_s:
            samples.popleft()
        t0, c0 = samples[0]
        self.rate_hz = (count - c0) / (now_s - t0) if now_s > t0 else 0.0
        return self.rate_hz
