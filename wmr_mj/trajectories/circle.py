"""The paper's circular path (Sec. 4, Fig. 4), in closed form.

P(t) = c + R (cos θ, sin θ) with θ = θ0 + dir · 2π t / T: one lap in the period T (by default the
paper's 360 s) at the constant speed 2πR/T, lap after lap for as long as the run lasts. P starts
on the path, already at that speed, so no start-up transient belongs to the reference itself. With
the default θ0 = -π/2 and dir = +1, P starts at the bottom of the circle heading along +x, which is
where a robot at rest with heading 0 naturally joins it.

The option checks at the bottom are shared by every built-in reference of this package.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from wmr_mj.errors import MAX_MAGNITUDE, MIN_POSITIVE, InputError, within
from wmr_mj.trajectories.base import PAPER_PERIOD, Timing, heading_columns, period_seconds


class Circle:
    """A circle at constant speed, one lap every `period` seconds (or a Timing), lapping on."""

    closed = True
    laps = True

    def __init__(self, period: float | Timing = PAPER_PERIOD, radius: float = 5.0,
                 center: Sequence[float] = (0.0, 0.0), direction: int = 1,
                 start_angle: float = -math.pi / 2) -> None:
        self.radius = check_positive("trajectory.radius", radius)
        self.center = check_point("trajectory.center", center)
        self.direction = check_direction("trajectory.direction", direction)
        self.start_angle = check_finite("trajectory.start_angle", start_angle)
        self.period = period_seconds(period, self.length)

    @property
    def length(self) -> float:
        """Length of the path (one lap), metres."""
        return 2.0 * math.pi * self.radius

    def tabulate(self, t: np.ndarray) -> np.ndarray:
        """Columns of base.COLUMNS at times t (from 0 on; lap after lap)."""
        tc = np.maximum(np.atleast_1d(np.asarray(t, dtype=float)).ravel(), 0.0)
        omega = self.direction * 2.0 * math.pi / self.period
        theta = self.start_angle + omega * tc
        c, s = np.cos(theta), np.sin(theta)
        r = self.radius
        out = np.empty((tc.size, 8))
        out[:, 0] = self.center[0] + r * c
        out[:, 1] = self.center[1] + r * s
        out[:, 2] = -r * omega * s
        out[:, 3] = r * omega * c
        out[:, 4] = -r * omega**2 * c
        out[:, 5] = -r * omega**2 * s
        out[:, 6], out[:, 7] = heading_columns(out[:, 2], out[:, 3], out[:, 4], out[:, 5])
        return out


# --- option checks shared by the built-in references --------------------------------------------
# They live here, on the lowest module of the package's own references, so that leaf and spline
# need no import from the registry (which imports them).

def _is_number(value: Any) -> bool:
    # bool is an int subclass, but `radius = true` in a TOML file is a mistake, not 1 metre
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def check_finite(field: str, value: Any) -> float:
    """Return value as a float, or raise InputError unless it is a finite number within
    ±MAX_MAGNITUDE."""
    if not _is_number(value) or not within(float(value)):
        raise InputError(field, value, f"a finite number within ±{MAX_MAGNITUDE:g}")
    return float(value)


def check_positive(field: str, value: Any) -> float:
    """Return value as a float, or raise InputError unless it is a number in
    [MIN_POSITIVE, MAX_MAGNITUDE] (a length or a time: smaller ones divide into infinities)."""
    if not _is_number(value) or not within(float(value)) or float(value) < MIN_POSITIVE:
        raise InputError(field, value,
                         f"a number >= {MIN_POSITIVE:g} and <= {MAX_MAGNITUDE:g}")
    return float(value)


def check_point(field: str, value: Any) -> tuple[float, float]:
    """Return value as an (x, y) pair of floats, or raise InputError."""
    allowed = f"a pair of numbers [x, y] within ±{MAX_MAGNITUDE:g} (metres)"
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise InputError(field, value, allowed)
    if len(value) != 2 or not all(_is_number(v) and within(float(v)) for v in value):
        raise InputError(field, value, allowed)
    return float(value[0]), float(value[1])


def check_direction(field: str, value: Any) -> int:
    """+1 (counter-clockwise) or -1 (clockwise)."""
    if not _is_number(value) or float(value) not in (1.0, -1.0):
        raise InputError(field, value, "1 (counter-clockwise) or -1 (clockwise)")
    return int(value)
