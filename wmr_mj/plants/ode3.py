"""Simulink's ode3: Bogacki-Shampine, third order, fixed step, no error estimate."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

C2, C3 = 0.5, 0.75
A21, A32 = 0.5, 0.75
B1, B2, B3 = 2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0


def ode3_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray,
              h: float) -> np.ndarray:
    """One step of y' = f(t, y) (generic array form; the analytic plant inlines it in scalars)."""
    k1 = f(t, y)
    k2 = f(t + C2 * h, y + h * A21 * k1)
    k3 = f(t + C3 * h, y + h * A32 * k2)
    return y + h * (B1 * k1 + B2 * k2 + B3 * k3)
