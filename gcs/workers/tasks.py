"""One asyncio task owned by an object that publishes periodically (obstacles, mission clock)."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any


class PeriodicTask:
    """Holds at most one running task; :meth:`stop` cancels it and waits for it to end."""

    _task: asyncio.Task | None = None

    def _start_task(self, coro: Coroutine[Any, Any, None]) -> None:
        """Run ``coro`` as this object's task (on the running loop)."""
        self._task = asyncio.get_running_loop().create_task(coro)

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()

    async def stop(self) -> None:
        """Cancel the task (if any) and wait for it to end (idempotent)."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
