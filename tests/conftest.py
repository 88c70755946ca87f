"""Suite-wide test configuration: the hypothesis profiles.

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
"""

from __future__ import annotations

import os

from hypothesis import settings

DEADLINE_MS = 1000

settings.register_profile("ci", derandomize=True, database=None, print_blob=True,
                          deadline=DEADLINE_MS)
settings.register_profile("dev", print_blob=True, deadline=DEADLINE_MS)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI")
                                                               else "dev"))
