"""The files of a sweep: `sweep.csv` (one row per run, in grid order) and `sweep.png`."""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr_mj.divergence import reported
from wmr_mj.metrics import METRIC_KEYS
from wmr_mj.sweep.grid import Axis, format_value
from wmr_mj.sweep.plan import Task

DEFAULT_METRIC = "rms_pos"
# Columns after the swept keys (the swept keys come first, in --param order).
FIXED_COLUMNS = ("repeat", "seed", "status", "diverged_at", *METRIC_KEYS, "run")
# Log axes in sweep.png when the values span at least this ratio (two decades).
_LOG_SPAN = 100.0


def row_of(task: Task, doc: dict[str, Any]) -> dict[str, Any]:
    """The sweep.csv row of one run."""
    row: dict[str, Any] = dict(task.values)
    row.update({"repeat": task.repeat, "seed": task.seed, "status": doc["status"],
                "diverged_at": doc.get("diverged_at")})
    # Through `reported`: no figure of a run that did not finish, even from an older file.
    m = reported(doc["status"], doc.get("metrics") or {})
    row.update({k: m.get(k) for k in METRIC_KEYS})
    row["run"] = task.name
    return row


def columns(axes: Sequence[Axis]) -> list[str]:
    return [*(a.key for a in axes), *FIXED_COLUMNS]


def write_csv(path: str | Path, axes: Sequence[Axis], rows: Sequence[dict[str, Any]]) -> None:
    """sweep.csv, atomically: the swept keys, repeat, seed, status, diverged_at, the metrics."""
    from wmr_mj.outputs.files import atomic_write_text

    cols = columns(axes)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: "" if row.get(k) is None else
                    (format_value(row[k]) if k in row and k not in FIXED_COLUMNS else row[k])
                    for k in cols})
    atomic_write_text(path, buf.getvalue())


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _spans_decades(values: Sequence[float]) -> bool:
    pos = [v for v in values if _is_number(v)]
    return bool(pos) and min(pos) > 0 and max(pos) / min(pos) >= _LOG_SPAN


def plot_axes(axes: Sequence[Axis]) -> tuple[Axis, list[Axis]]:
    """(x axis, line axes): x is the first key with more than one value, lines the other such."""
    varying = [a for a in axes if len(a.values) > 1]
    x = varying[0] if varying else axes[0]
    return x, [a for a in varying if a is not x]


@dataclass
class _Line:
    label: str
    x: list[Any] = field(default_factory=list)
    mean: list[float] = field(default_factory=list)
    lo: list[float] = field(default_factory=list)
    hi: list[float] = field(default_factory=list)
    diverged: list[Any] = field(default_factory=list)


def _lines(axes: Sequence[Axis], rows: Sequence[dict[str, Any]], metric: str) -> list[_Line]:
    """One line per combination of the other varying keys; mean and range over repeats."""
    xa, others = plot_axes(axes)
    lines = []
    for combo in itertools.product(*(a.values for a in others)):
        fixed = dict(zip((a.key for a in others), combo, strict=True))
        mine = [r for r in rows if all(r.get(k) == v for k, v in fixed.items())]
        label = ", ".join(f"{k}={format_value(v)}" for k, v in fixed.items()) or metric
        line = _Line(label)
        for xv in xa.values:
            at = [r for r in mine if r.get(xa.key) == xv]
            ys = [float(r[metric]) for r in at if r["status"] == "ok" and _is_number(r.get(metric))]
            if any(r["status"] == "diverged" for r in at):
                line.diverged.append(xv)
            if ys:
                line.x.append(xv)
                line.mean.append(sum(ys) / len(ys))
                line.lo.append(min(ys))
                line.hi.append(max(ys))
        lines.append(line)
    return lines


def plot_sweep(path: str | Path, axes: Sequence[Axis], rows: Sequence[dict[str, Any]],
               metric: str = DEFAULT_METRIC, formats: Sequence[str] = ("png",)) -> None:
    """sweep.png: `metric` against the first swept key, one line per combination of the others.

    Diverged runs are drawn as crosses along the top edge, one row per line: the metric of a run
    cut short by its divergence covers only its first steps and would read as a small error.
    """
    from matplotlib.figure import Figure

    from wmr_mj.outputs.figure_style import save_figure
    from wmr_mj.units import axis_label

    xa, _ = plot_axes(axes)
    numeric_x = all(_is_number(v) for v in xa.values)
    # keyed by the written value: a swept table or array is no dict key
    pos = {format_value(v): (float(v) if numeric_x else float(i))
           for i, v in enumerate(xa.values)}
    fig = Figure(figsize=(9, 5.5))
    ax = fig.add_subplot(1, 1, 1)
    lines = _lines(axes, rows, metric)
    all_y: list[float] = []
    for i, ln in enumerate(lines):
        color = f"C{i % 10}"
        xs = [pos[format_value(v)] for v in ln.x]
        ax.plot(xs, ln.mean, marker="o", ms=4, color=color, label=ln.label)
        if any(lo != hi for lo, hi in zip(ln.lo, ln.hi, strict=True)):
            ax.fill_between(xs, ln.lo, ln.hi, color=color, alpha=0.2, lw=0)
        if ln.diverged:
            # x in data units, y in axes units: the crosses sit on the top edge whatever the scale
            # (staggered per line, so that crosses at one x stay visible)
            y = 0.97 - 0.025 * (i % 12)
            ax.plot([pos[format_value(v)] for v in ln.diverged], [y] * len(ln.diverged),
                    ls="none",
                    marker="x", ms=8, mew=2, color=color, transform=ax.get_xaxis_transform())
        all_y += ln.lo + ln.hi
    if numeric_x and _spans_decades(list(pos.values())):
        ax.set_xscale("log")
    if not numeric_x:
        ax.set_xticks(list(pos.values()), [format_value(v) for v in xa.values])
        ax.set_xlim(-0.5, len(xa.values) - 0.5)
    if all_y and _spans_decades(all_y) and min(all_y) > 0:
        ax.set_yscale("log")
    ax.set_xlabel(axis_label(xa.key))
    ax.set_ylabel(axis_label(metric))
    constants = [f"{a.key}={format_value(a.values[0])}" for a in axes if len(a.values) == 1]
    title = f"{metric} vs {xa.key}"
    if constants:
        import textwrap

        title += "\n" + "\n".join(textwrap.wrap(", ".join(constants), 120))
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if any(ln.diverged for ln in lines):
        ax.plot([], [], ls="none", marker="x", color="0.3",
                label="diverged (crosses along the top)")
    if len(lines) > 1 or any(ln.diverged for ln in lines):
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    save_figure(fig, path, formats)
