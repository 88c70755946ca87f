"""``gcs fly`` in a session of its own, so that a terminal's other jobs cannot starve it.

Linux schedules by *autogroup* (``kernel.sched_autogroup_enabled``, on by default on most
distributions): every session's processes share one CPU share, whatever their number. Run
from a shell beside two busy loops of that same shell, the ground station got a third of one
session's share — 0.08–0.27 of a core while tud27 needs about 0.4 — while its simulator and
workers, each started in a session of its own, were served. A flight-critical process should
not share its scheduling group with whatever else the operator runs (a service manager would
give it a cgroup of its own for the same reason).

So the ``gcs fly`` the shell starts (the *launcher*) starts the real ground station as a child
in a new session (``setsid``) and only waits for it:

* SIGINT, SIGTERM, SIGHUP and SIGQUIT to the launcher are passed on to the child (Ctrl-C
  reaches the launcher, the terminal's foreground process); the child's three-press Ctrl-C
  ladder is unchanged;
* the child dies with the launcher (``PR_SET_PDEATHSIG`` = SIGKILL): ``kill -9`` of the PID the
  operator sees is still the loss of the ground station, and the vehicles run their failsafe;
* stdin, stdout and stderr are the launcher's; its exit code is the child's (128 + N for a
  child killed by signal N).

With autogroup off, or where setsid is not possible, nothing changes but one extra process.
``GCS_SAME_SESSION=1`` in the environment keeps the old single process (debuggers, profilers).
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys

CHILD_ENV = "GCS_FLY_SESSION_CHILD"  # set in the child: the parent's pid
OPT_OUT_ENV = "GCS_SAME_SESSION"
FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
PR_SET_PDEATHSIG = 1


def run_in_own_session(argv: list[str]) -> int | None:
    """In the launcher: run ``gcs <argv>`` as a child in a new session and return its exit
    code. In that child (or when opted out, or not on Linux) return None: the caller runs the
    command itself."""
    parent = os.environ.pop(CHILD_ENV, None)  # not inherited by our own children
    if parent is not None:
        _die_with(int(parent))
        return None
    if os.environ.get(OPT_OUT_ENV) == "1" or not sys.platform.startswith("linux"):
        return None
    env = dict(os.environ, **{CHILD_ENV: str(os.getpid())})
    child = subprocess.Popen([sys.executable, "-m", "gcs.cli", *argv], env=env,
                             start_new_session=True)
    previous = {sig: signal.signal(sig, lambda s, _f: _forward(child, s)) for sig in FORWARDED}
    try:
        code = child.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code if code >= 0 else 128 - code


def _forward(child: subprocess.Popen, sig: int) -> None:
    if child.poll() is None:
        child.send_signal(sig)


def _die_with(parent_pid: int) -> None:
    """Ask the kernel for SIGKILL when the launcher dies; if it is gone already, go too."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # not glibc/Linux: the launcher's signals still reach us
        return
    if os.getppid() != parent_pid:  # it died before the request took effect
        os.kill(os.getpid(), signal.SIGKILL)
