"""The reference interface: where the tracked point P should be, and how it moves, at time t.

A reference is a C² curve of P in the plane, `length` metres long, traversed once in `period`
seconds. The period is the path's own: it never depends on how long a run lasts. A run shorter than
a period drives part of the path; after one period a path that laps (a closed one driven at
constant speed: the circle, the leaf, a closed CSV) goes round again, and any other rests at its
goal with velocity and acceleration exactly zero. The control loop tabulates the reference once
per run on the control grid (`tabulate`), so its cost never enters the hot loop.

Timing says how long one traversal takes: `period` seconds, or a mean `speed` of P along the path
(then period = length / speed). The defaults are the paper's: its run lasts PAPER_PERIOD and drives
one lap of the circle or the leaf in it; its roundabout route is driven at PAPER_ROUTE_SPEED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from wmr_mj.errors import InputError
from wmr_mj.schema import REF

# The paper's simulation lasts 360 s (Sec. 4), one lap of each closed path.
PAPER_PERIOD = 360.0
# The paper run's mean speed on the roundabout: the planned route from the south arm to the north
# one (inner ring lane, right-hand traffic) is 52.2253 m, driven rest to rest in the run's 360 s.
# A speed, so that another route (another exit, another lane) is driven as fast, not in 360 s.
PAPER_ROUTE_LENGTH = 52.2253
PAPER_ROUTE_SPEED = PAPER_ROUTE_LENGTH / PAPER_PERIOD


@dataclass(frozen=True)
class Timing:
    """How long one traversal of a path takes: `period` seconds if > 0, else `length / speed`."""

    period: float = 0.0
    speed: float = 0.0

    def __post_init__(self) -> None:
        for name in ("period", "speed"):
            check_timing_value(name, getattr(self, name))
        if self.period > 0 and self.speed > 0:
            raise InputError("trajectory.speed", self.speed,
                             f"0 when trajectory.period is set ({self.period:g} s): give the time "
                             "of one traversal or the speed along the path, not both")
        if not (self.period > 0 or self.speed > 0):
            raise InputError("trajectory.period", self.period,
                             "a number > 0 (a Timing needs a period or a speed)")

    def period_for(self, length: float) -> float:
        """Seconds of one traversal of a path `length` metres long."""
        if self.period > 0:
            return float(self.period)
        period = float(length) / float(self.speed)
        if not (math.isfinite(period) and period > 0):
            raise InputError("trajectory.speed", self.speed,
                             f"a speed that drives the {length:g} m path in a finite time > 0")
        return period


def check_timing_value(key: str, value: Any) -> float:
    """`trajectory.period` (s) or `trajectory.speed` (m/s) as a float, or an InputError."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not (
            math.isfinite(value) and value >= 0):
        unit = "seconds of one traversal" if key == "period" else "m/s along the path"
        raise InputError(f"trajectory.{key}", value,
                         f"a finite number >= 0 ({unit}; 0: the path's default)")
    return float(value)


def period_seconds(timing: float | Timing, length: float) -> float:
    """The period of a path `length` metres long: `timing` itself (seconds) or from a Timing."""
    if isinstance(timing, Timing):
        return timing.period_for(length)
    if isinstance(timing, bool) or not isinstance(timing, (int, float, np.number)) or not (
            math.isfinite(timing) and timing > 0):
        raise InputError("trajectory.period", timing, "a finite number of seconds > 0")
    return float(timing)


# The paper's timings: one lap in its run (circle, leaf), and its route's mean speed (roundabout,
# waypoint files).
PAPER_LAP = Timing(period=PAPER_PERIOD)
PAPER_ROUTE = Timing(speed=PAPER_ROUTE_SPEED)

# Column order of `tabulate`: position, velocity, acceleration of P, then the tangent heading
# psi = atan2(vy, vx) (unwrapped, continuous) and its rate.
# (wmr_mj/schema.py: the loop's one layout of it.)
COLUMNS: tuple[str, ...] = REF
X, Y, VX, VY, AX, AY, PSI, PSI_DOT = range(len(REF))


@runtime_checkable
class Reference(Protocol):
    """What every trajectory provides (see the module doc for what happens after `period`)."""

    period: float
    length: float

    def tabulate(self, t: np.ndarray) -> np.ndarray:
        """Return an array of shape (len(t), 8) with the columns of COLUMNS at times t >= 0.

        A time before 0 is the start. After `period` a path that laps goes round again; any other
        rests at its goal (velocity and acceleration exactly 0).
        """
        ...


def heading_columns(vx: np.ndarray, vy: np.ndarray, ax: np.ndarray, ay: np.ndarray,
                    eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Tangent heading (unwrapped) and its rate from velocity and acceleration.

    Where P is at rest the heading is undefined: it holds the last defined value (or the next one,
    before the first), and its rate is zero.
    """
    speed2 = vx * vx + vy * vy
    moving = speed2 > eps
    psi = np.arctan2(vy, vx)
    if not moving.all() and moving.any():
        idx = np.where(moving, np.arange(len(psi)), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(moving))
        idx[:first] = first
        psi = psi[idx]
    psi = np.unwrap(psi)
    psi_dot = np.where(moving, (vx * ay - vy * ax) / np.where(moving, speed2, 1.0), 0.0)
    return psi, psi_dot


def sample(ref: Reference, t: float) -> dict[str, float]:
    """One reference sample as a dict (for tests and interactive use; the loop uses tabulate)."""
    row = ref.tabulate(np.array([t], dtype=float))[0]
    return dict(zip(COLUMNS, (float(v) for v in row), strict=True))
