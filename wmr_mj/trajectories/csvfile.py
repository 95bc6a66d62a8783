"""A reference from a CSV file of the contract: header `x,y` (waypoints of P, metres; a C² path is
fitted through them and traversed at its Timing, by default the paper route's mean speed
base.PAPER_ROUTE_SPEED, see spline.WaypointSpline) or `t,x,y` (timed samples of P; the reference
keeps their times, from the first to the last t, see spline.TimedSpline).

Every problem with the file is one InputError on the field `trajectory`, whose value names the
file (and the line and column, for a bad cell).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from wmr_mj.errors import MAX_MAGNITUDE, MAX_WAYPOINTS, InputError
from wmr_mj.trajectories.base import PAPER_ROUTE, Reference, Timing
from wmr_mj.trajectories.spline import TimedSpline, WaypointSpline

# The speed of a waypoint file when the scenario sets none: the paper's roundabout route speed,
# so that the `path.csv` written by `wmr-mj plan roundabout` is driven as the built-in route is.
CSV_TIMING = PAPER_ROUTE

HEADERS: tuple[tuple[str, ...], ...] = (("x", "y"), ("t", "x", "y"))
_ALLOWED_HEADERS = "a header line 'x,y' (waypoints) or 't,x,y' (timed samples)"


def load_csv_reference(path: str | os.PathLike[str], timing: float | Timing | None = None
                       ) -> Reference:
    """Read a trajectory CSV and return its reference.

    An `x,y` file becomes a WaypointSpline traversed at `timing` (seconds of one traversal or a
    Timing; None: CSV_TIMING); a `t,x,y` file a TimedSpline with its own times, which refuses a
    timing.
    """
    header, rows = _read(Path(path))
    columns = np.array(rows, dtype=float).reshape(len(rows), len(header))
    if header == ("t", "x", "y") and timing is not None:
        given = timing if isinstance(timing, Timing) else Timing(period=timing)
        key = "period" if given.period > 0 else "speed"
        raise InputError(f"trajectory.{key}", getattr(given, key),
                         f"0 for {path}: a t,x,y file keeps its own times")
    try:
        if header == ("x", "y"):
            return WaypointSpline(columns, CSV_TIMING if timing is None else timing)
        t = columns[:, 0]
        if len(t) >= 2:
            steps = np.diff(t)
            if np.any(steps <= 0.0):
                i = int(np.argmax(steps <= 0.0)) + 1
                # +2: the header is line 1 and rows count from 0 (blank lines were refused)
                raise InputError("trajectory", f"{path}: line {i + 2}, t = {float(t[i])!r} after "
                                 f"t = {float(t[i - 1])!r}", "strictly increasing t")
        return TimedSpline(t, columns[:, 1:])
    except InputError as err:
        if err.field in ("trajectory", "trajectory.period", "trajectory.speed"):
            raise
        raise InputError("trajectory", f"{path}: {err.value}", err.allowed) from None


def _read(path: Path) -> tuple[tuple[str, ...], list[list[float]]]:
    """The normalised header and the numeric rows of the file, or an InputError."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            # read as it parses: a file too long, or not text, is refused at its first bad line
            return _parse(path, csv.reader(f))
    except FileNotFoundError:
        raise InputError("trajectory", f"{path} (no such file)",
                         f"an existing CSV file with {_ALLOWED_HEADERS}") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError("trajectory", f"{path} ({type(err).__name__}: {err})",
                         f"a readable UTF-8 CSV file with {_ALLOWED_HEADERS}") from None


def _parse(path: Path, lines: Iterator[list[str]]) -> tuple[tuple[str, ...], list[list[float]]]:
    first = next(lines, None)
    if first is None:
        raise InputError("trajectory", f"{path}: empty file", _ALLOWED_HEADERS)
    header = tuple(cell.strip().lower() for cell in first)
    if header and header[0].startswith("\ufeff"):  # a byte-order mark from spreadsheet exports
        header = (header[0][1:],) + header[1:]
    if header not in HEADERS:
        raise InputError("trajectory", f"{path}: header {','.join(first)!r}", _ALLOWED_HEADERS)
    rows: list[list[float]] = []
    blank = 0  # the first blank line so far: harmless if only blank lines follow it
    for lineno, cells in enumerate(lines, start=2):
        if not cells or all(not c.strip() for c in cells):
            blank = blank or lineno
            continue
        if blank:
            raise InputError("trajectory", f"{path}: line {blank} is blank",
                             "one row of numbers per line")
        if len(rows) == MAX_WAYPOINTS:
            raise InputError("trajectory", f"{path}: more than {MAX_WAYPOINTS} rows",
                             f"at most {MAX_WAYPOINTS} rows (waypoints or timed samples)")
        if len(cells) != len(header):
            raise InputError("trajectory", f"{path}: line {lineno} has {len(cells)} cells",
                             f"{len(header)} cells per row ({','.join(header)})")
        row = []
        for name, cell in zip(header, cells, strict=True):
            where = f"{path}: line {lineno}, column {name}"
            try:
                value = float(cell)
            except ValueError:
                raise InputError("trajectory", f"{where}: {cell!r}", "a number") from None
            if not math.isfinite(value):
                raise InputError("trajectory", f"{where}: {cell.strip()!r}",
                                 "a finite number (no nan or inf)")
            if abs(value) > MAX_MAGNITUDE:
                raise InputError("trajectory", f"{where}: {cell.strip()!r}",
                                 f"a number within ±{MAX_MAGNITUDE:g} "
                                 f"({'s' if name == 't' else 'm'})")
            row.append(value)
        rows.append(row)
    return header, rows
