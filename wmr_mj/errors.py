"""The error types a command turns into one line: bad input (exit status 2) and an output that
could not be written (exit status 1)."""

from __future__ import annotations

import errno
import math
import os
from typing import Any


class InputError(Exception):
    """Bad input from a user: a flag, a config key, a file.

    The message names the input, the value received and what is allowed, in one line.
    """

    def __init__(self, field: str, value: Any, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {value!r}; allowed: {allowed}")

    def __reduce__(self) -> tuple:
        # Crosses a process pool or a Dask worker's reply intact (its args are the message).
        return type(self), (self.field, self.value, self.allowed)


def require(condition: bool, field: str, value: Any, allowed: str) -> None:
    """Raise InputError(field, value, allowed) unless condition holds."""
    if not condition:
        raise InputError(field, value, allowed)


# --- Bounds on input ----------------------------------------------------------------------------
# Every input whose range or cost has no natural limit is bounded here, once, and refused beyond
# it with an InputError (README, "Bounds"). Each bound is far beyond any real use. The magnitude
# bounds keep every derived number finite (products of a few bounded SI values stay far from
# float overflow and underflow), so that no NaN or infinity enters a run from its input; the
# count bounds keep the cost of one input in proportion.

MAX_MAGNITUDE = 1e6
"""|x| of every number of a scenario not bounded otherwise below (SI units), and of waypoints (m),
CSV times (s) and torque profile values (N m)."""
MIN_POSITIVE = 1e-6
"""The smallest non-zero robot parameter (they divide: a half-track of 1e-300 m is 1/0)."""
MIN_DT = 1e-6
"""s: the smallest control step."""
MAX_STEPS = 50_000_000
"""Control steps of a run (duration / dt, a whole number) and of `validate`."""
MAX_SEED = 2**63 - 1
"""Seeds are integers 0 ... MAX_SEED (TOML's integer range)."""
MAX_DIVERGENCE_ERROR = 1e12
"""m: the largest `divergence.max_error` (its default 1e9 means "never")."""
MAX_WAYPOINTS = 100_000
"""Rows of a trajectory CSV, waypoints or timed samples (the fitted spline keeps about 1.4 kB a
waypoint)."""
MAX_PROFILE_ROWS = 1_000_000
"""Rows of a `validate` torque profile CSV."""
MAX_UNIVERSE_POINTS = 10_001
"""`controller.inertia.universe_points` (the fuzzy table costs universe_points x table_points)."""
MAX_TABLE_POINTS = 8_193
"""`controller.inertia.table_points`."""
MAX_JOBS = 256
"""Local worker processes of `paper` and `sweep` (`--jobs`): each is an interpreter with MuJoCo
and numba loaded; a pool never has more workers than runs to do."""
MAX_SCHEDULER_TIMEOUT = 60.0
"""s: the longest `sweep`/`paper --scheduler-timeout` (the wait for a Dask scheduler and a
worker)."""
MAX_RUNS = 10_000
"""Runs of a sweep (combinations x repeats) or of the paper matrix, counted before any is
expanded; `--max-runs N` raises it."""
MAX_GRID_CELLS = 4_000_000
"""Cells of a map's occupancy grid ((x_max - x_min) / resolution x (y_max - y_min) /
resolution): the planner keeps a few arrays of its size (about 40 MB at this bound)."""
MAX_MAP_OBSTACLES = 10_000
"""Boxes and cylinders of a map, mapped and unmapped together."""


def is_number(value: Any) -> bool:
    """An int or float, not a bool (`radius = true` in a TOML file is a mistake, not 1)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def within(value: Any, bound: float = MAX_MAGNITUDE) -> bool:
    """Whether value is a finite number within ±bound (an int of any size is compared exactly:
    converting 10**400 to float would raise)."""
    if not is_number(value):
        return False
    if isinstance(value, int):
        return -bound <= value <= bound
    return math.isfinite(value) and abs(value) <= bound


def check_magnitude(field: str, value: Any, bound: float = MAX_MAGNITUDE) -> None:
    """Raise InputError unless value is a finite number within ±bound."""
    if not within(value, bound):
        raise InputError(field, value, f"a finite number within ±{bound:g}")


class PlanningError(InputError):
    """A goal the planner cannot reach: one line, exit status 1 (the map and the request are
    sound; the search found no way there with the margin). `plan` holds how far it got.

    An InputError too, so that code written before the distinction still catches it.
    """

    def __init__(self, field: str, value: Any, reason: str, plan: Any = None) -> None:
        super().__init__(field, value, reason)
        self.reason = reason
        self.plan = plan

    def __str__(self) -> str:
        return f"{self.field} {self.value!r}: {self.reason}"


class OutputError(Exception):
    """A file or folder that could not be written: a full disk, a folder where a file must go, no
    permission. Every command turns it into one line naming the file and exit status 1.

    Raised in place of the OSError, naming the file the user asked for (never a temporary name).
    """

    def __init__(self, path: str | os.PathLike[str], reason: str, action: str = "write") -> None:
        # The arguments are the exception's args, so that it crosses a process pool intact.
        super().__init__(str(path), reason, action)
        self.path = str(path)
        self.reason = reason
        self.action = action

    def __str__(self) -> str:
        return f"cannot {self.action} {self.path}: {self.reason}"

    @classmethod
    def from_os(cls, path: str | os.PathLike[str], err: OSError, action: str = "write"
                ) -> OutputError:
        name = errno.errorcode.get(err.errno or 0)
        reason = err.strerror or str(err) or type(err).__name__
        return cls(path, f"{reason} ({name})" if name else reason, action)
