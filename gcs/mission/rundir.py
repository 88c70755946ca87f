"""The run directory: everything one flight leaves behind, written so that nothing is lost.

``runs/<UTC time>-<scenario>/`` by default (``gcs fly --run-dir DIR`` to choose) holds

* ``flight.tlog`` — every MAVLink frame in and out (flushed every 0.2 s, fsynced on close);
* ``summary.json`` — the run's summary, rewritten atomically (temporary file, fsync, rename)
  whenever a phase ends or the status changes, so a SIGKILL leaves the last complete one;
* ``gcs.log`` — the ground station's log at INFO level, whatever ``-v`` says for stderr.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import time
from pathlib import Path

from gcs.errors import UserError

DEFAULT_ROOT = Path("runs")


def default_run_dir(scenario_name: str, root: Path = DEFAULT_ROOT,
                    now_unix_s: float | None = None) -> Path:
    """``root/<UTC time>-<scenario>``; a suffix keeps two runs in the same second apart."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(now_unix_s))
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario_name) or "scenario"
    base = root / f"{stamp}-{name}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def json_safe(value):
    """NaN/inf → None, recursively (the summary is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


class RunDirectory:
    """Creates the directory; writes the summary; owns the log file handler."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"--run-dir {str(self.path)!r}: cannot create it: {exc}") from exc
        self.tlog_path = self.path / "flight.tlog"
        self.summary_path = self.path / "summary.json"
        self.log_path = self.path / "gcs.log"
        self._handler: logging.Handler | None = None

    def write_summary(self, summary: dict) -> None:
        """Atomically replace summary.json (a reader never sees half a file)."""
        tmp = self.summary_path.with_suffix(".json.tmp")
        data = json.dumps(json_safe(summary), indent=1)
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(data + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.summary_path)

    def start_log(self, logger: logging.Logger | None = None) -> None:
        """Log INFO and above of ``logger`` (default: the root) into gcs.log."""
        handler = logging.FileHandler(self.log_path, encoding="utf-8")
        handler.setLevel(logging.INFO)
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
        target = logger or logging.getLogger()
        target.addHandler(handler)
        if target.level > logging.INFO or target.level == logging.NOTSET:
            target.setLevel(logging.INFO)
        self._handler = handler

    def stop_log(self, logger: logging.Logger | None = None) -> None:
        if self._handler is not None:
            (logger or logging.getLogger()).removeHandler(self._handler)
            self._handler.close()
            self._handler = None
