"""Telemetry log (.tlog): every frame in and out, each preceded by an 8-byte big-endian
Unix time stamp in microseconds — the format pymavlink's ``mavutil.mavlink_connection(path)``,
``mavlogdump.py`` and MAVExplorer read.

The event loop never touches the disk: :meth:`TlogWriter.write` stamps the frame and appends
it to a queue in memory (a few µs); a writer thread of its own drains the queue to the file and
flushes it at least every ``flush_period_wall_s`` (0.2 s: what a SIGKILL may lose) and
whenever :meth:`flush` is called. A slow or stalled disk (writeback throttling on a busy
machine) therefore delays the log, never the setpoints or the liveness checks. :meth:`close`
writes the rest, flushes and fsyncs, so the log survives a power cut after a clean stop.
"""

from __future__ import annotations

import logging
import os
import struct
import threading
import time
from collections import deque
from pathlib import Path

from gcs.errors import UserError

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
FLUSH_PERIOD_WALL_S = 0.2


class TlogWriter:
    """Append-only .tlog writer. ``write(frame)`` stamps with the wall clock."""

    def __init__(self, path: str | Path, buffer_bytes: int = 1 << 16,
                 flush_period_wall_s: float = FLUSH_PERIOD_WALL_S) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb", buffering=buffer_bytes)  # noqa: SIM115
        except OSError as exc:
            raise UserError(f"tlog {str(self.path)!r}: cannot open for writing: {exc}") from exc
        self.frames = 0
        self.write_errors = 0
        self._period_s = flush_period_wall_s
        self._pending: deque[bytes] = deque()  # append here, popleft there: thread-safe
        self._wake = threading.Event()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        """Record one raw MAVLink frame (time stamp: now, or ``t_unix_s`` seconds)."""
        t = time.time() if t_unix_s is None else t_unix_s
        self._pending.append(_STAMP.pack(int(t * 1e6)) + bytes(frame))
        self.frames += 1

    def flush(self) -> None:
        """Ask the writer thread to write and flush what is pending now (returns at once)."""
        self._wake.set()

    def _drain(self) -> None:
        pending = []
        while self._pending:
            pending.append(self._pending.popleft())
        if not pending or self._file.closed:
            return
        try:
            self._file.writelines(pending)
            self._file.flush()
        except OSError as exc:  # a full disk: count it, say it once, keep flying
            self.write_errors += 1
            if self.write_errors == 1:
                log.warning("tlog %s: %s (further write errors are only counted)", self.path,
                            exc)

    def _run(self) -> None:
        while not self._closing:
            self._wake.wait(self._period_s)
            self._wake.clear()
            self._drain()

    def close(self) -> None:
        """Write the rest, flush, fsync and close (idempotent)."""
        if self._file.closed:
            return
        self._closing = True
        self._wake.set()
        self._thread.join()
        self._drain()
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError:  # a full disk: the frames are lost either way; closing still runs
            pass
        finally:
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
