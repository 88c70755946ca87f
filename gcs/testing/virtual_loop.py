"""A virtual-time asyncio event loop: ``loop.time()`` is virtual and jumps to the next timer
when the loop is idle (trio's ``autojump_clock``).

The loop is CPython's :class:`asyncio.SelectorEventLoop` with two changes:

- ``time()`` returns a virtual clock (seconds, starting at ``start_s``). It stands still while
  callbacks run: code on the loop takes no virtual time unless it calls :meth:`advance`
  (which simulates a callback that stalls the loop for that long).
- The selector never blocks on a timer. When an iteration has no ready callback and no
  ready file descriptor, the clock jumps *exactly* to the earliest scheduled timer's
  ``when`` and that timer runs. ``await asyncio.sleep(1000)`` returns at once, and the
  loop then reads exactly 1000 s later.

Timers due at the same instant run in the order they were scheduled (asyncio leaves that
undefined; here it is FIFO), so a run is a pure function of its inputs: two runs of the same
scenario give the same sequence of callbacks at the same virtual instants.

Not for real I/O: a datagram still in the kernel, or a thread still working, does not stop
the jump. Use it with the in-memory network (:mod:`gcs.testing.memnet`). When there is
neither a timer nor a ready callback (nothing can ever happen in virtual time), the loop waits
``idle_wall_s`` real seconds for a thread to wake it (``call_soon_threadsafe``) and then
raises :class:`VirtualDeadlockError`.

The loop relies on two internals of CPython's ``BaseEventLoop`` (3.11–3.13): the timer heap
``_scheduled`` and ``TimerHandle._when``; the constructor checks they exist.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

from gcs.clock import SharedClock

T = TypeVar("T")


class VirtualDeadlockError(RuntimeError):
    """The virtual loop had nothing scheduled and nothing ready: no task can ever wake."""


class _SeqTimerHandle(asyncio.TimerHandle):
    """A timer ordered by (when, scheduling order): FIFO among timers due at one instant."""

    __slots__ = ("_seq",)

    def __init__(self, seq: int, when: float, callback, args, loop, context=None) -> None:
        super().__init__(when, callback, args, loop, context)
        self._seq = seq

    def __lt__(self, other: object) -> bool:
        if isinstance(other, _SeqTimerHandle):
            return (self._when, self._seq) < (other._when, other._seq)
        return super().__lt__(other)

    def __le__(self, other: object) -> bool:
        if isinstance(other, _SeqTimerHandle):
            return (self._when, self._seq) <= (other._when, other._seq)
        return super().__le__(other)

    def __gt__(self, other: object) -> bool:
        if isinstance(other, _SeqTimerHandle):
            return (self._when, self._seq) > (other._when, other._seq)
        return super().__gt__(other)

    def __ge__(self, other: object) -> bool:
        if isinstance(other, _SeqTimerHandle):
            return (self._when, self._seq) >= (other._when, other._seq)
        return super().__ge__(other)

    __hash__ = asyncio.TimerHandle.__hash__


class _AutojumpSelector(selectors.DefaultSelector):
    """Polls without blocking; when nothing is ready, jumps the loop's clock to its next timer."""

    def __init__(self, idle_wall_s: float) -> None:
        super().__init__()
        self.idle_wall_s = idle_wall_s
        self.loop: VirtualTimeLoop | None = None

    def select(self, timeout: float | None = None):
        events = super().select(0)
        if events or timeout == 0:
            return events
        loop = self.loop
        assert loop is not None, "selector not attached to a VirtualTimeLoop"
        if timeout is None:  # no timer, nothing ready: only another thread can wake us
            events = super().select(self.idle_wall_s)
            if not events:
                raise VirtualDeadlockError(
                    f"virtual loop at t = {loop.time()!r} s: no timer, no ready callback and "
                    f"no wake-up for {self.idle_wall_s} s of wall time: every task waits on "
                    "something that can never happen")
            return events
        loop._jump_to_next_timer()
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on virtual time that autojumps to the next timer (see the module doc)."""

    def __init__(self, start_s: float = 0.0, idle_wall_s: float = 5.0) -> None:
        selector = _AutojumpSelector(idle_wall_s)
        super().__init__(selector)
        selector.loop = self
        if not isinstance(getattr(self, "_scheduled", None), list):
            raise RuntimeError("VirtualTimeLoop needs CPython's BaseEventLoop._scheduled heap")
        self._now_s = float(start_s)
        self._seq = itertools.count()
        self.jumps = 0  # how many times the clock jumped to a timer
        self.jumped_s = 0.0  # total virtual seconds skipped by jumps

    def time(self) -> float:
        """Virtual seconds: stands still while callbacks run, jumps when the loop is idle."""
        return self._now_s

    def advance(self, dt_s: float) -> None:
        """Move the clock ``dt_s`` ≥ 0 virtual seconds forward *now*, as if the running
        callback had kept the loop busy that long (an event-loop stall). Timers that fall due
        meanwhile run late, after the current callback, and see the later time."""
        if not dt_s >= 0:
            raise ValueError(f"advance({dt_s!r}): virtual time only moves forward")
        self._now_s += dt_s

    def call_at(self, when, callback, *args, context=None):
        """As :meth:`asyncio.AbstractEventLoop.call_at`, with FIFO order among equal ``when``."""
        if when is None:
            raise TypeError("when cannot be None")
        self._check_closed()
        if self._debug:
            self._check_thread()
            self._check_callback(callback, "call_at")
        timer = _SeqTimerHandle(next(self._seq), when, callback, args, self, context)
        if timer._source_traceback:
            del timer._source_traceback[-1]
        heapq.heappush(self._scheduled, timer)
        timer._scheduled = True
        return timer

    def _jump_to_next_timer(self) -> None:
        """Set the clock to the earliest live timer's ``when`` (never backwards)."""
        scheduled = self._scheduled
        while scheduled and scheduled[0]._cancelled:  # the loop's own head clean-up
            self._timer_cancelled_count -= 1
            heapq.heappop(scheduled)._scheduled = False
        if scheduled:
            when = scheduled[0]._when
            if when > self._now_s:
                self.jumps += 1
                self.jumped_s += when - self._now_s
                self._now_s = when


def new_virtual_loop(start_s: float = 0.0, idle_wall_s: float = 5.0) -> VirtualTimeLoop:
    """A fresh :class:`VirtualTimeLoop` (the ``loop_factory`` for :class:`asyncio.Runner`)."""
    return VirtualTimeLoop(start_s, idle_wall_s)


def run(coro: Coroutine[Any, Any, T], timeout_s: float = 3600.0, start_s: float = 0.0) -> T:
    """Run ``coro`` on a fresh virtual loop (like :func:`asyncio.run`), failing with
    :class:`TimeoutError` after ``timeout_s`` *virtual* seconds. A deadlocked test therefore
    fails at once (the clock jumps to the timeout), not after a wall-clock wait."""

    async def bounded() -> T:
        return await asyncio.wait_for(coro, timeout_s)

    with asyncio.Runner(loop_factory=lambda: new_virtual_loop(start_s)) as runner:
        return runner.run(bounded())


def virtual_clock(speedup: float = 1.0) -> SharedClock:
    """A :class:`SharedClock` on the running virtual loop: epoch now, time source
    ``loop.time`` (so the shared clock, the link's liveness and its timers agree)."""
    loop = asyncio.get_running_loop()
    if not isinstance(loop, VirtualTimeLoop):
        raise RuntimeError("virtual_clock() needs a running VirtualTimeLoop (gcs.testing.run)")
    return SharedClock(loop.time(), speedup, loop.time)
