"""Suite-wide test configuration: the hypothesis profiles and this run's block of sim instances.

* ``ci`` — loaded when the environment variable ``CI`` is set (``.ci/run`` exports ``CI=1``):
  derandomized (each property test draws the same examples on every fresh clone, so a CI run
  is reproducible and a red run can be re-run to the same failure), no example database (a
  fresh clone has none; nothing carries over between runs), the failing example printed as a
  reproduction blob (``@reproduce_failure``), and an explicit deadline for any test that does
  not set its own.
* ``dev`` — the default elsewhere: random examples (exploration finds new cases), the same
  deadline and blobs.

``HYPOTHESIS_PROFILE=ci|dev`` overrides the choice (e.g. to reproduce a CI run locally).

The deadline (per example, data generation excluded): property tests of pure logic take at most
~20 ms an example on the 2 busy cores of the development machine (``--hypothesis-show-
statistics``); 1 s leaves room for scheduling stalls of a shared machine and still fails a
pathological slow-down (a hang, an accidental quadratic loop). Tests that call a JIT-compiled
or heavy solver on their first example state their own deadline (or ``deadline=None`` with the
reason).

Sim instances (``instances`` fixture): integration tests that start vehicles on their default
ports (docs/sim_vehicle.md: instance i ≥ 10 binds 127.0.0.1:30000+i and sends to 20000+i, where
``gcs fly`` listens) take their instance numbers from a block this pytest run owns, so two runs
on one machine never share a port. A run claims a block with an exclusive ``flock`` on a file
in the temporary directory (released when the run ends or dies) and only if every port of the
block can be bound at the start.
"""

from __future__ import annotations

import fcntl
import os
import socket
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import settings

DEADLINE_MS = 1000

settings.register_profile("ci", derandomize=True, database=None, print_blob=True,
                          deadline=DEADLINE_MS)
settings.register_profile("dev", print_blob=True, deadline=DEADLINE_MS)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI")
                                                               else "dev"))


# The swarm port scheme of docs/sim_vehicle.md (instances ≥ 10), sysid = instance + 1 ≤ 254.
# From 27: the shipped scenarios fly instances 0..26 (tud27), so a demo beside a test run
# keeps its ports.
SWARM_BIND_BASE, SWARM_PEER_BASE = 30000, 20000
FIRST_INSTANCE, LAST_INSTANCE = 27, 253
BLOCK_SIZE = 53  # a run binds 52 instances' default ports (see the ``instances`` users)
# Four blocks fit below LAST_INSTANCE; tried first: above the fixed instances (≤ 105) older
# checkouts of the suite use.
BLOCK_ORDER = (2, 3, 0, 1)


class InstanceBlock:
    """Instance numbers ``first .. first + size - 1`` owned by this pytest run; ``take(n)``
    hands out ``n`` consecutive ones never handed out before in this run."""

    def __init__(self, first: int, size: int) -> None:
        self.first, self.size = first, size
        self._next = first

    def take(self, n: int = 1) -> int:
        """The first of ``n`` fresh consecutive instances."""
        if self._next + n > self.first + self.size:
            raise RuntimeError(f"instance block {self.first}..{self.first + self.size - 1} is "
                               f"used up: raise BLOCK_SIZE in tests/conftest.py")
        first, self._next = self._next, self._next + n
        return first


def _ports_free(first: int, size: int) -> bool:
    """Whether every default port of instances first..first+size-1 binds on loopback now."""
    for i in range(first, first + size):
        for port in (SWARM_BIND_BASE + i, SWARM_PEER_BASE + i):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    return False
    return True


@pytest.fixture(scope="session")
def instances() -> Iterator[InstanceBlock]:
    """This run's :class:`InstanceBlock` (a locked block whose ports were free at the start)."""
    lock_dir = Path(tempfile.gettempdir()) / "swarm-gcs-test-instances"
    lock_dir.mkdir(exist_ok=True)
    for k in BLOCK_ORDER:
        first = FIRST_INSTANCE + k * BLOCK_SIZE
        assert first + BLOCK_SIZE - 1 <= LAST_INSTANCE
        fd = os.open(lock_dir / f"block-{first}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another run holds it
            os.close(fd)
            continue
        if not _ports_free(first, BLOCK_SIZE):
            os.close(fd)  # someone outside the suite uses these ports
            continue
        try:
            yield InstanceBlock(first, BLOCK_SIZE)
        finally:
            os.close(fd)  # closing releases the lock
        return
    pytest.fail(f"no free block of {BLOCK_SIZE} sim instances in {FIRST_INSTANCE}.."
                f"{LAST_INSTANCE}: {len(BLOCK_ORDER)} other test runs at once, or ports taken")


@pytest.fixture(scope="session")
def free_udp_port() -> Callable[[], int]:
    """Factory: a loopback UDP port that was free a moment ago (bound to 0 and released)."""
    def pick() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]
    return pick
