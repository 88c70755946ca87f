"""OSQP driven with as little per-call Python as the installed osqp allows.

osqp 1.x's Python wrapper (``osqp.OSQP``) costs more per call than a warm solve's iterations
here: ``update`` clips l/u through an ``importlib`` constant lookup and keeps a derivative
cache, ``solve`` builds an info namespace. Its extension object (the private ``_solver``
attribute of osqp 1.0–1.1) has the same methods without that bookkeeping, so
:class:`OsqpCore` calls it directly **when it is there and has them** (checked once at setup),
and otherwise falls back to the public ``update`` / ``warm_start`` / ``solve`` API. Both paths
give the same iterates (tests/gcs/test_osqp_core.py runs both).
"""

from __future__ import annotations

from enum import Enum

import numpy as np
import osqp

# What the direct path needs from the extension object (osqp 1.0–1.1.x).
_EXT_METHODS = ("update_data_vec", "update_data_mat", "warm_start", "solve")


class OsqpPath(Enum):
    EXTENSION = "extension"  # osqp.OSQP()._solver, the ext OSQPSolver (osqp 1.0–1.1)
    PUBLIC = "public"  # osqp.OSQP().update / warm_start / solve


def _extension_of(wrapper: osqp.OSQP) -> object | None:
    """The wrapper's extension solver if it exposes everything the direct path uses."""
    core = getattr(wrapper, "_solver", None)
    if core is None or not all(callable(getattr(core, m, None)) for m in _EXT_METHODS):
        return None
    if not (hasattr(core, "info") and hasattr(core, "solution")):
        return None
    return core


class OsqpCore:
    """One OSQP problem: setup once, then ``update`` / ``warm_start`` / ``solve`` per step.

    Semantics are the public wrapper's (osqp 1.x); l/u are clipped to ±OSQP_INFTY.
    ``prefer_extension=False`` forces the public API (tests; a future osqp without ``_solver``
    takes that path by itself)."""

    def __init__(self, p_mat, q, a_mat, lo, hi, prefer_extension: bool = True,
                 **settings) -> None:
        self._wrapper = osqp.OSQP()
        self._wrapper.setup(p_mat, q, a_mat, lo, hi, **settings)
        self._core = _extension_of(self._wrapper) if prefer_extension else None
        self.path = OsqpPath.EXTENSION if self._core is not None else OsqpPath.PUBLIC
        self._inf = float(self._wrapper.constant("OSQP_INFTY"))
        self._lo = np.empty(len(lo))
        self._hi = np.empty(len(hi))

    def update(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               ax: np.ndarray | None) -> None:
        """New q, l, u; and new values of A's nonzeros when ``ax`` is given."""
        np.maximum(lo, -self._inf, out=self._lo)
        np.minimum(hi, self._inf, out=self._hi)
        if self._core is None:
            if ax is None:
                self._wrapper.update(q=q, l=self._lo, u=self._hi)
            else:
                self._wrapper.update(q=q, l=self._lo, u=self._hi, Ax=ax)
            return
        self._core.update_data_vec(q=q, l=self._lo, u=self._hi)
        if ax is not None:
            self._core.update_data_mat(P_x=None, P_i=None, A_x=ax, A_i=None)

    def warm_start(self, x: np.ndarray | None = None, y: np.ndarray | None = None) -> None:
        if self._core is None:
            self._wrapper.warm_start(x=x, y=y)
        else:
            self._core.warm_start(x, y)

    def solve(self) -> tuple[int, int, str, np.ndarray | None]:
        """(status value, iterations, status text, primal solution)."""
        if self._core is None:
            res = self._wrapper.solve(raise_error=False)
            info = res.info
            return int(info.status_val), int(info.iter), str(info.status), res.x
        self._core.solve()
        info = self._core.info
        return int(info.status_val), int(info.iter), str(info.status), self._core.solution.x
