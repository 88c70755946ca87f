"""Fixed-step classical Runge-Kutta 4 on a whole state array."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Derivative = Callable[[np.ndarray], np.ndarray]


def rk4_step(f: Derivative, x: np.ndarray, dt_s: float) -> np.ndarray:
    """One RK4 step of dx/dt = f(x) with inputs held constant over the step; returns new x."""
    k1 = f(x)
    k2 = f(x + (0.5 * dt_s) * k1)
    k3 = f(x + (0.5 * dt_s) * k2)
    k4 = f(x + dt_s * k3)
    return x + (dt_s / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
