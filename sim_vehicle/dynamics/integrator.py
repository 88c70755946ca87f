"""Fixed-step classical Runge-Kutta 4 on a whole state array.

:func:`rk4_step` is the plain formula; :class:`Rk4` computes the same numbers (bit for bit:
the same operations in the same order) into preallocated stage buffers, for the bank's inner
loop, where K is small and numpy's per-call and allocation overhead is the cost.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Derivative = Callable[[np.ndarray], np.ndarray]
DerivativeInto = Callable[[np.ndarray, np.ndarray], np.ndarray]  # f(x, out) -> out


def rk4_step(f: Derivative, x: np.ndarray, dt_s: float) -> np.ndarray:
    """One RK4 step of dx/dt = f(x) with inputs held constant over the step; returns new x."""
    k1 = f(x)
    k2 = f(x + (0.5 * dt_s) * k1)
    k3 = f(x + (0.5 * dt_s) * k2)
    k4 = f(x + dt_s * k3)
    return x + (dt_s / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


class Rk4:
    """RK4 for states of one shape with reused stage buffers; equals :func:`rk4_step` exactly."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = shape
        self._k1, self._k2, self._k3, self._k4, self._tmp = (np.empty(shape) for _ in range(5))

    def step(self, f_into: DerivativeInto, x: np.ndarray, dt_s: float) -> np.ndarray:
        """One step of dx/dt = f(x) (``f_into(x, out)`` writes f(x) into out); returns a new
        array (x is not changed; the stage buffers are overwritten by the next call)."""
        k1, k2, k3, k4, tmp = self._k1, self._k2, self._k3, self._k4, self._tmp
        f_into(x, k1)
        np.multiply(k1, 0.5 * dt_s, out=tmp)
        tmp += x
        f_into(tmp, k2)
        np.multiply(k2, 0.5 * dt_s, out=tmp)
        tmp += x
        f_into(tmp, k3)
        np.multiply(k3, dt_s, out=tmp)
        tmp += x
        f_into(tmp, k4)
        np.add(k2, k3, out=tmp)  # k1 + 2 (k2 + k3) + k4, added in rk4_step's order
        tmp *= 2.0
        np.add(k1, tmp, out=tmp)
        tmp += k4
        tmp *= dt_s / 6.0
        return x + tmp
