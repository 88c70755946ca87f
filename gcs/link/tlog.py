"""Telemetry log (.tlog): every frame in and out, each preceded by an 8-byte big-endian
Unix time stamp in microseconds — the format pymavlink's ``mavutil.mavlink_connection(path)``,
``mavlogdump.py`` and MAVExplorer read.

Writes go to a buffered file on the event loop thread (a few µs per frame); the buffer is
flushed on :meth:`TlogWriter.flush` (the network calls it every 0.2 s, so a SIGKILL loses at
most that much) and flushed and fsynced on close (the log survives a power cut after a clean
stop).
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

from gcs.errors import UserError

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append-only .tlog writer. ``write(frame)`` stamps with the wall clock."""

    def __init__(self, path: str | Path, buffer_bytes: int = 1 << 16) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb", buffering=buffer_bytes)  # noqa: SIM115
        except OSError as exc:
            raise UserError(f"tlog {str(self.path)!r}: cannot open for writing: {exc}") from exc
        self.frames = 0

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        """Record one raw MAVLink frame (time stamp: now, or ``t_unix_s`` seconds)."""
        t = time.time() if t_unix_s is None else t_unix_s
        self._file.write(_STAMP.pack(int(t * 1e6)))
        self._file.write(frame)
        self.frames += 1

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        """Flush, fsync and close (idempotent)."""
        if self._file.closed:
            return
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
