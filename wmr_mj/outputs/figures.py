"""Matplotlib figures of runs: reference and actual paths, track and heading errors, torques and
the AFC estimate (the paper's Figs. 4-13, and the figure of every `wmr-mj run`).

Figures are drawn on `matplotlib.figure.Figure` with the Agg canvas, never through pyplot: no global
state, so figures can be made from worker threads or processes, and no display is needed. Scales,
resolution and formats are figure_style's.

Readability rules:
- path panels are framed on the reference (and obstacles), not on the data; a path that leaves the
  frame is clipped and its legend entry says so (with its peak error, for a run that finished);
- the time axes span the whole scenario, so a run that ended early is seen to end early;
- a run that diverged is drawn up to its divergence, ends with an X and a dotted line at that
  time, and the key under the panels says when and why (no peak figure: it has none);
- colours are the controllers' (several controllers on one plant) or the plants' (one scenario
  on both plants); right wheel solid, left wheel dashed.
Every line is decimated to at most `max_points` points (a strided slice plus the last sample).
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from wmr_mj.outputs.figure_style import (
    DPI,  # noqa: F401  (the resolution of every PNG, re-exported)
    FLOORS,
    apply_symlog,  # noqa: F401  (re-exported)
    save_figure,
    set_scale,
    symlog_band,  # noqa: F401  (re-exported)
)
from wmr_mj.outputs.figure_style import label as axis_label
from wmr_mj.outputs.recording import controller_color, extent, valid_length
from wmr_mj.registry import CONTROLLERS

Run = tuple[Mapping[str, Any], Mapping[str, np.ndarray]]

PLANT_ORDER = ("mujoco", "analytic")
PLANT_TITLES = {"mujoco": "MuJoCo plant (contact physics)",
                "analytic": "analytic plant (the paper's model)"}
PLANT_NAMES = {"mujoco": "MuJoCo", "analytic": "analytic"}
PLANT_COLORS = {"mujoco": "#1f4e9c", "analytic": "#d9730d"}
MAX_POINTS = 3000
# m: an error this small is round-off, not a scale to draw (metres, for a robot).
ROUND_OFF = FLOORS["m"]
# The error series a panel can draw: (name, unit).
SERIES = {"err_x": ("x error", "m"), "err_y": ("y error", "m"),
          "err_pos": ("position error", "m"), "err_heading": ("heading error", "rad")}
_WHEELS = ((0, "right", "-"), (1, "left", "--"))
_REASON_CHARS = 220


def _rgb(controller: str) -> tuple[float, float, float]:
    return tuple(c / 255 for c in controller_color(controller))  # type: ignore[return-value]


def _color(meta: Mapping[str, Any], by: str) -> Any:
    if by == "plant":
        return PLANT_COLORS.get(str(meta["plant"]), "0.3")
    return _rgb(str(meta["controller"]))


def _lw(meta: Mapping[str, Any], by: str, lw: float) -> float:
    # By plant, MuJoCo's line is drawn wider, under the analytic one: where the plants agree
    # both stay visible.
    return 2.0 * lw if by == "plant" and meta.get("plant") == "mujoco" else lw


def _name(meta: Mapping[str, Any], by: str) -> str:
    return PLANT_NAMES.get(str(meta["plant"]), str(meta["plant"])) if by == "plant" \
        else str(meta["controller"])


def _sorted_runs(runs: Sequence[Run]) -> list[Run]:
    order = CONTROLLERS.names()  # registration order: the built-ins first

    def key(run: Run) -> tuple[int, int, str]:
        c, p = str(run[0]["controller"]), str(run[0]["plant"])
        return (order.index(c) if c in order else len(order),
                PLANT_ORDER.index(p) if p in PLANT_ORDER else len(PLANT_ORDER), c)
    return sorted(runs, key=key)


def _plot_rows(end: int, max_points: int) -> np.ndarray:
    """Row indices for a decimated line: a strided slice, plus the last valid sample.

    The last sample matters: a diverging run blows up in its final rows, which a pure stride
    could skip.
    """
    if end <= 0:
        return np.zeros(0, dtype=int)
    stride = max(1, math.ceil(end / max_points))
    rows = np.arange(0, end, stride)
    if rows[-1] != end - 1:
        rows = np.append(rows, end - 1)
    return rows


def _diverged(meta: Mapping[str, Any]) -> bool:
    return meta.get("status") == "diverged"


def _end_time(meta: Mapping[str, Any], log: Mapping[str, np.ndarray], end: int) -> float | None:
    t_div = meta.get("diverged_at")
    if t_div is None and end > 0:
        t_div = float(np.asarray(log["t"])[end - 1])
    return None if t_div is None else float(t_div)


def _time_text(t: float) -> str:
    return f"{t:.3f}" if t < 1e3 else f"{t:.0f}"


def _label(meta: Mapping[str, Any], log: Mapping[str, np.ndarray], end: int,
           by: str = "controller") -> str:
    label = _name(meta, by)
    if _diverged(meta):
        t_div = _end_time(meta, log, end)
        label += f" — diverged at {_time_text(t_div)} s" if t_div is not None else " — diverged"
    return label


def _fmt(v: float) -> str:
    return f"{v:.2g}" if 1e-2 <= abs(v) < 1e3 else f"{v:.1e}"


def _duration(runs: Sequence[Run]) -> float:
    """The span of the time axes: the scenario's duration, else the last time logged."""
    best = 0.0
    for meta, log in runs:
        d = meta.get("duration")
        if d is None:
            t = np.asarray(log["t"], dtype=float)
            t = t[np.isfinite(t)]
            d = float(t[-1]) if len(t) else 0.0
        best = max(best, float(d))
    return best if best > 0 else 1.0


def _frame(runs: Sequence[Run], obstacles: Sequence[Mapping[str, Any]] = ()
           ) -> tuple[float, float, float, float]:
    """x0, x1, y0, y1 of the reference paths (and obstacles), with a margin, widened so that its
    sides are within 1:1.6 of each other (a short stretch of a path would draw as a sliver)."""
    box = extent([log for _, log in runs], obstacles)
    if box is None:
        return -1.0, 1.0, -1.0, 1.0
    x0, x1, y0, y1 = box
    m = 0.15 * max(x1 - x0, y1 - y0, 0.5)
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    w, h = x1 - x0, y1 - y0
    if w > 1.6 * h:
        c, h = (y0 + y1) / 2, w / 1.6
        y0, y1 = c - h / 2, c + h / 2
    elif h > 1.6 * w:
        c, w = (x0 + x1) / 2, h / 1.6
        x0, x1 = c - w / 2, c + w / 2
    return x0, x1, y0, y1


def _draw_obstacles(ax: Axes, obstacles: Sequence[Mapping[str, Any]]) -> None:
    from matplotlib.patches import Circle, Polygon

    for ob in obstacles:
        cx, cy = (float(v) for v in ob["center"])
        style = dict(facecolor="0.8", edgecolor="0.5", zorder=1)
        if ob.get("type") == "cylinder":
            ax.add_patch(Circle((cx, cy), float(ob["radius"]), **style))
        elif ob.get("type") == "box":
            hx, hy = (float(v) for v in ob["half_size"])
            c, s = math.cos(float(ob.get("yaw", 0.0))), math.sin(float(ob.get("yaw", 0.0)))
            corners = [(cx + c * u - s * v, cy + s * u + c * v)
                       for u, v in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
            ax.add_patch(Polygon(corners, closed=True, **style))


def plot_paths(ax: Axes, runs: Sequence[Run], *, obstacles: Sequence[Mapping[str, Any]] = (),
               reference: bool = True, show_a: bool = False, max_points: int = MAX_POINTS,
               legend: bool = True, by: str = "controller") -> None:
    """Draw the reference path of P and the actual P path of each run on `ax` (metres, equal axes).

    The view is framed on the reference: a path that leaves it is clipped, and its label says so
    (with its peak position error, for a run that finished). `show_a` adds the path of the axle
    midpoint A, thin. `by`: colour and name the lines by "controller" or by "plant". `legend`
    draws the labels in the panel; a figure draws them in its key instead.
    """
    x0, x1, y0, y1 = _frame(runs, obstacles)
    _draw_obstacles(ax, obstacles)
    if reference and runs:
        ref = np.asarray(runs[0][1]["ref"], dtype=float)
        ok = np.isfinite(ref[:, :2]).all(axis=1)
        ref_end = len(ref) if ok.all() else int(np.argmin(ok))
        rows = _plot_rows(ref_end, max_points)
        ax.plot(ref[rows, 0], ref[rows, 1], color="black", lw=1.2, ls="--", zorder=2,
                label="reference")
        if len(rows):
            ax.plot(ref[0, 0], ref[0, 1], marker="o", color="black", ms=5, ls="none", zorder=5,
                    label="_start")
    for meta, log in _sorted_runs(runs):
        end = valid_length(meta, log)
        rows = _plot_rows(end, max_points)
        if not len(rows):
            continue
        p = np.asarray(log["p"], dtype=float)[rows]
        color = _color(meta, by)
        label = _label(meta, log, end, by)
        ref = np.asarray(log["ref"], dtype=float)[rows, :2]
        peak = float(np.nanmax(np.hypot(*(ref - p).T)))
        outside = (p[:, 0].min() < x0 or p[:, 0].max() > x1 or p[:, 1].min() < y0
                   or p[:, 1].max() > y1)
        if outside:
            # A run that did not finish has no error figure (its end is marked instead).
            label += (" (leaves view)" if _diverged(meta)
                      else f" (leaves view; peak error {_fmt(peak)} m)")
        ax.plot(p[:, 0], p[:, 1], color=color, lw=_lw(meta, by, 1.4), zorder=3, label=label)
        if show_a:
            a = np.asarray(log["pose"], dtype=float)[rows]
            ax.plot(a[:, 0], a[:, 1], color=color, lw=0.6, alpha=0.6, zorder=3, label="_A")
        if _diverged(meta):
            # The last valid point, pulled onto the frame edge when it lies beyond it, so the X
            # shows where the path left.
            xe = float(np.clip(p[-1, 0], x0, x1))
            ye = float(np.clip(p[-1, 1], y0, y1))
            ax.plot(xe, ye, marker="X", ms=10, color=color, mec="black", ls="none", zorder=6,
                    label="_end")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(axis_label("x", "m"))
    ax.set_ylabel(axis_label("y", "m"))
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend:
        ax.legend(loc="best", fontsize=7, framealpha=0.85)


def _series(log: Mapping[str, np.ndarray], rows: np.ndarray, series: str,
            column: int | None) -> np.ndarray:
    if series == "err_heading":
        d = np.asarray(log["ref"], dtype=float)[rows, 6] - np.asarray(log["pose"],
                                                                      dtype=float)[rows, 2]
        w = (d + np.pi) % (2 * np.pi) - np.pi
        # A wrap from +pi to -pi is no change of error: a gap there, not a vertical stroke.
        jumps = np.abs(np.diff(w)) > np.pi
        if jumps.any():
            w[1:][jumps] = np.nan
        return w
    if series.startswith("err_"):
        e = np.asarray(log["ref"], dtype=float)[rows, :2] - np.asarray(log["p"], float)[rows]
        return {"err_x": e[:, 0], "err_y": e[:, 1], "err_pos": np.hypot(e[:, 0], e[:, 1])}[series]
    return np.asarray(log[series], dtype=float)[rows, column if column is not None else 0]


class _Extent:
    """The peaks and range of the lines drawn on one or more axes, for a shared scale."""

    def __init__(self) -> None:
        self.peaks: list[float] = []
        self.lo, self.hi = math.inf, -math.inf

    def add(self, y: np.ndarray) -> None:
        y = y[np.isfinite(y)]
        if not len(y):
            return
        self.peaks.append(float(np.abs(y).max()))
        self.lo, self.hi = min(self.lo, float(y.min())), max(self.hi, float(y.max()))

    def merge(self, other: _Extent) -> None:
        self.peaks += other.peaks
        self.lo, self.hi = min(self.lo, other.lo), max(self.hi, other.hi)

    def apply(self, axes: Sequence[Axes], floor: float) -> None:
        set_scale(axes, self.peaks, self.lo, self.hi, floor)


def _time_axes(ax: Axes, duration: float, ylabel: str) -> None:
    ax.set_xlim(0.0, duration)
    ax.set_xlabel(axis_label("t", "s"))
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.4, alpha=0.5)


def _mark_end(ax: Axes, meta: Mapping[str, Any], log: Mapping[str, np.ndarray], end: int,
              t: np.ndarray, y: np.ndarray, color: Any) -> None:
    """The end of a diverged run: an X on its last valid value, a dotted line at its time."""
    if not _diverged(meta):
        return
    t_div = _end_time(meta, log, end)
    if t_div is not None:
        ax.axvline(t_div, color=color, lw=0.8, ls=":", zorder=1)
    if len(t) and np.isfinite(y[-1]):
        ax.plot(t[-1], y[-1], marker="X", ms=9, color=color, mec="black", ls="none", zorder=6)


def _early_end_note(ax: Axes, runs: Sequence[Run], duration: float) -> None:
    """Say so in the panel when every run drawn there diverged within its first 1 %: the panel
    is otherwise empty but for the X's at its left edge."""
    ends = [_end_time(m, log, valid_length(m, log)) for m, log in runs]
    if runs and all(_diverged(m) for m, _ in runs) and \
            all(e is not None and e < 0.01 * duration for e in ends):
        last = max(e for e in ends if e is not None)
        ax.text(0.5, 0.5, f"{'every run' if len(runs) > 1 else 'the run'} here diverged by "
                f"t = {_time_text(last)} s\n(see the key below)", transform=ax.transAxes,
                ha="center", va="center", fontsize=9, color="0.35")


def plot_series(ax: Axes, runs: Sequence[Run], series: str, *, column: int | None = None,
                ylabel: str = "", max_points: int = MAX_POINTS, legend: bool = True,
                scale: bool = True, by: str = "controller", duration: float | None = None,
                style: str = "-", floor: float | None = None) -> _Extent:
    """Draw one series per run against time; return its _Extent for a scale shared with other
    axes (`scale=False`), else set the scale of `ax` now.

    `series` is "err_x", "err_y", "err_pos", "err_heading" (reference − actual) or a log key
    with `column`. `floor`: the smallest half-span of the axis (figure_style.FLOORS by unit).
    """
    if duration is None:
        duration = _duration(runs)
    unit = SERIES.get(series, ("", "m"))[1]
    ext = _Extent()
    drawn = 0
    for meta, log in _sorted_runs(runs):
        end = valid_length(meta, log)
        rows = _plot_rows(end, max_points)
        if not len(rows):
            continue
        t = np.asarray(log["t"], dtype=float)[rows]
        y = _series(log, rows, series, column)
        if not np.isfinite(y).any():
            continue
        ext.add(y)
        color = _color(meta, by)
        ax.plot(t, y, color=color, lw=_lw(meta, by, 1.0), ls=style,
                label=_label(meta, log, end, by))
        _mark_end(ax, meta, log, end, t, y, color)
        drawn += 1
    _time_axes(ax, duration, ylabel)
    _early_end_note(ax, runs, duration)
    if scale:
        ext.apply([ax], FLOORS.get(unit, 0.0) if floor is None else floor)
    if legend and drawn:
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    return ext


def plot_errors(axes: Sequence[Axes], runs: Sequence[Run], *, max_points: int = MAX_POINTS,
                legend: bool = True) -> list[_Extent]:
    """Draw the x and y track errors (reference − actual P, m) over time on axes[0], axes[1]
    (and the heading error, rad, on axes[2] when given)."""
    out = []
    for ax, series in zip(axes, ("err_x", "err_y", "err_heading"), strict=False):
        out.append(plot_series(ax, runs, series, ylabel=axis_label(*SERIES[series]),
                               max_points=max_points, legend=legend))
    return out


def _wheel_panel(ax: Axes, runs: Sequence[Run], key: str, *, by: str, duration: float,
                 max_points: int, lw: float = 1.0) -> _Extent:
    ext = _Extent()
    for meta, log in _sorted_runs(runs):
        if key not in log:
            continue
        end = valid_length(meta, log)
        rows = _plot_rows(end, max_points)
        if not len(rows):
            continue
        t = np.asarray(log["t"], dtype=float)[rows]
        arr = np.asarray(log[key], dtype=float)
        color = _color(meta, by)
        for col, side, ls in _WHEELS:
            y = arr[rows, col]
            if not np.isfinite(y).any():
                continue
            ext.add(y)
            ax.plot(t, y, color=color, lw=_lw(meta, by, lw), ls=ls,
                    label=f"{_name(meta, by)} {key} {side}")
            _mark_end(ax, meta, log, end, t, y, color)
    return ext


def _injected(ax: Axes, runs: Sequence[Run], max_points: int) -> _Extent:
    """The injected disturbance, once: from the run that lasted longest (it is the same function
    of time on every plant)."""
    ext = _Extent()
    best = max(runs, key=lambda r: valid_length(*r), default=None)
    if best is None or "disturbance" not in best[1]:
        return ext
    meta, log = best
    rows = _plot_rows(valid_length(meta, log), max_points)
    t = np.asarray(log["t"], dtype=float)[rows]
    arr = np.asarray(log["disturbance"], dtype=float)
    for col, side, ls in _WHEELS:
        ext.add(arr[rows, col])
        ax.plot(t, arr[rows, col], color="black", lw=1.6, ls=ls, alpha=0.45, zorder=2,
                marker="o" if len(t) == 1 else None, label=f"injected {side}")
    return ext


def short_reason(reason: str | None, chars: int = _REASON_CHARS) -> str:
    """The first sentence of a divergence's reason, cut at a word within `chars`."""
    if not reason:
        return "no reason recorded"
    text = " ".join(str(reason).split())
    first = text.split(". ")[0].rstrip(".")
    if len(first) > chars:
        first = first[:chars].rsplit(" ", 1)[0] + " …"
    return first


def _divergence_notes(runs: Sequence[Run], by: str, width: int) -> list[str]:
    """One line (wrapped) per distinct (time, reason) of the diverged runs, naming the runs."""
    groups: dict[tuple[str, str], list[str]] = {}
    for meta, log in _sorted_runs(runs):
        if not _diverged(meta):
            continue
        t = _end_time(meta, log, valid_length(meta, log))
        when = f"t = {_time_text(t)} s" if t is not None else "an unknown time"
        groups.setdefault((when, short_reason(meta.get("reason"))), []).append(_name(meta, by))
    return [textwrap.fill(f"{', '.join(names)}: diverged at {when} — {why}", width)
            for (when, why), names in groups.items()]


def _key(ax: Axes, handles: Sequence[Any], notes: Sequence[str], ncol: int) -> None:
    """The key of a figure on an empty axes under its panels: why each diverged run stopped,
    then what each line is."""
    ax.axis("off")
    if handles or notes:
        # The notes as the legend's title: one artist, which the layout makes room for.
        ax.legend(handles=list(handles), loc="upper center", ncol=ncol, fontsize=8,
                  frameon=False, handlelength=2.2, borderaxespad=0.0,
                  title="\n".join(notes) or None, title_fontsize=8, alignment="left")


def _line_handles(ax: Axes) -> list[Any]:
    return [h for h in ax.get_lines() if not str(h.get_label()).startswith("_")]


def _end_handle() -> Line2D:
    return Line2D([], [], marker="X", ms=8, color="0.6", mec="black", ls="none",
                  label="end of a diverged run (dotted line: its time)")


def _plants(runs: Sequence[Run]) -> list[str]:
    present = {str(m["plant"]) for m, _ in runs}
    return [p for p in PLANT_ORDER if p in present] + sorted(present - set(PLANT_ORDER))


def _save(fig: Figure, path: str | os.PathLike[str], formats: Sequence[str] = ("png",)
          ) -> list[Path]:
    return save_figure(fig, path, formats)


def figure_paths_and_errors(path_png: str | os.PathLike[str], runs: Sequence[Run], title: str,
                            *, obstacles: Sequence[Mapping[str, Any]] = (),
                            max_points: int = MAX_POINTS, formats: Sequence[str] = ("png",),
                            duration: float | None = None) -> list[Path]:
    """One figure per trajectory and disturbance (draw_paths_and_errors), written in each of
    `formats` beside `path_png` (its suffix replaced); returns the files."""
    return _save(draw_paths_and_errors(runs, title, obstacles=obstacles, max_points=max_points,
                                       duration=duration), path_png, formats)


def draw_paths_and_errors(runs: Sequence[Run], title: str, *,
                          obstacles: Sequence[Mapping[str, Any]] = (),
                          max_points: int = MAX_POINTS, duration: float | None = None) -> Figure:
    """One figure per trajectory and disturbance: a column per plant (mujoco, analytic).

    Rows: reference and actual P paths of every controller; x, y and heading errors over time;
    the key (controllers, and why each diverged run stopped). The error rows share their scale
    across plants, so the columns compare at a glance.
    """
    plants = _plants(runs)
    ncol = max(1, len(plants))
    duration = _duration(runs) if duration is None else duration
    notes = {p: _divergence_notes([r for r in runs if str(r[0]["plant"]) == p], "controller", 90)
             for p in plants}
    key_lines = max(math.ceil((len(runs) // ncol + 2) / 2)
                    + sum(n.count("\n") + 1 for n in notes[p]) for p in plants)
    # Laid out by hand (inches), as the figure of a run is: constrained layout cost as much as
    # the drawing itself, and `paper` draws one figure per path and disturbance.
    title = textwrap.fill(title, 70 * ncol if ncol > 1 else 58)  # 13 pt in 6.4 in: 58 wide
    top = 0.4 + 0.25 * (title.count("\n") + 1)
    key_h = 0.155 * key_lines + 0.2
    width, height = 6.4 * ncol, top + 13.2 + 0.55 + key_h
    fig = Figure(figsize=(width, height))
    box = {"left": 1.1 / width, "right": 1 - 0.45 / width,
           "wspace": 0.18 + 0.1 * (ncol > 1)}
    gs = fig.add_gridspec(4, ncol, height_ratios=[1.7, 1.0, 1.0, 1.0], top=1 - top / height,
                          bottom=(key_h + 0.55) / height, hspace=0.36, **box)
    key_gs = fig.add_gridspec(1, ncol, top=key_h / height, bottom=0.05 / height, **box)
    fig.suptitle(title, fontsize=13, y=1 - 0.1 / height, va="top")
    series = ("err_x", "err_y", "err_heading")
    axes: list[list[Axes]] = [[] for _ in series]
    ext = [_Extent() for _ in series]
    for j, plant in enumerate(plants):
        mine = [r for r in runs if str(r[0]["plant"]) == plant]
        ax_p = fig.add_subplot(gs[0, j])
        plot_paths(ax_p, mine, obstacles=obstacles, max_points=max_points, legend=False)
        ax_p.set_title(PLANT_TITLES.get(plant, plant), fontsize=11)
        handles = _line_handles(ax_p)
        for row, s in enumerate(series):
            ax = fig.add_subplot(gs[row + 1, j], sharex=axes[0][j] if row else None,
                                 sharey=axes[row][0] if j else None)
            ext[row].merge(plot_series(ax, mine, s, ylabel=axis_label(*SERIES[s]),
                                       max_points=max_points, scale=False, legend=False,
                                       duration=duration))
            ax.set_title(f"{SERIES[s][0]} — {PLANT_NAMES.get(plant, plant)} plant", fontsize=10)
            axes[row].append(ax)
        if any(_diverged(m) for m, _ in mine):
            handles.append(_end_handle())
        _key(fig.add_subplot(key_gs[0, j]), handles, notes[plant], ncol=2)
    for row, s in enumerate(series):
        # One scale per row, from the lines of every plant, so the columns compare directly.
        ext[row].apply(axes[row], FLOORS[SERIES[s][1]])
    return fig


def _key_lines(handles: Sequence[Any], notes: Sequence[str], ncol: int) -> int:
    return math.ceil(len(handles) / ncol) + sum(n.count("\n") + 1 for n in notes)


def _fig_key(fig: Figure, handles: Sequence[Any], notes: Sequence[str], ncol: int) -> None:
    """The key of a figure laid out by hand, at its bottom: why each diverged run stopped (the
    legend's title), then what each line is."""
    fig.legend(handles=list(handles), loc="lower center", bbox_to_anchor=(0.5, 0.004),
               ncol=ncol, fontsize=8, frameon=False, handlelength=2.2,
               title="\n".join(notes) or None, title_fontsize=8, alignment="left")


# Inches: the figure of a run is laid out by hand, not by matplotlib's constrained layout,
# which costs as much again as drawing it (and every `wmr-mj run` draws one).
_RUN_W, _RUN_PANELS_H, _KEY_LINE_H = 13.0, 12.0, 0.19


def figure_run(path_png: str | os.PathLike[str], runs: Sequence[Run], *,
               obstacles: Sequence[Mapping[str, Any]] = (), max_points: int = MAX_POINTS,
               formats: Sequence[str] = ("png",), title: str | None = None) -> list[Path]:
    """The figure of one scenario on one plant or both (draw_run), written in each of
    `formats` beside `path_png` (its suffix replaced); returns the files."""
    return _save(draw_run(runs, obstacles=obstacles, max_points=max_points, title=title),
                 path_png, formats)


def draw_run(runs: Sequence[Run], *, obstacles: Sequence[Mapping[str, Any]] = (),
             max_points: int = MAX_POINTS, title: str | None = None) -> Figure:
    """The figure of one scenario on one plant (`figure.png`) or on both (`compare.png`).

    Panels: paths of P (and A, thin) over the reference; x and y track errors; heading error;
    wheel torques; the injected disturbance and the AFC estimate of it; under them the key
    (the lines, and why each diverged run stopped). Lines are coloured by plant; right wheel
    solid, left dashed.
    """
    by = "plant"
    duration = _duration(runs)
    meta0 = runs[0][0]
    if title is None:
        plants = " vs ".join(PLANT_NAMES.get(p, p) for p in _plants(runs))
        title = (f"{meta0['trajectory']} · {meta0['controller']} · disturbance "
                 f"{meta0['disturbance']} — {plants} plant{'s' if len(runs) > 1 else ''}")
        if len(runs) == 1:
            status = str(meta0.get("status", "ok"))
            t_div = _end_time(meta0, runs[0][1], valid_length(*runs[0]))
            title += (f": diverged at t = {_time_text(t_div)} s"
                      if _diverged(meta0) and t_div is not None else f": {status}")
    notes = _divergence_notes(runs, by, 150)
    handles_extra = [Line2D([], [], color="0.3", ls="-", label="right wheel"),
                     Line2D([], [], color="0.3", ls="--", label="left wheel"),
                     Line2D([], [], color="black", alpha=0.45, lw=1.6,
                            label="injected disturbance")]
    if any(_diverged(m) for m, _ in runs):
        handles_extra.append(_end_handle())
    n_handles = 1 + len(runs) + len(handles_extra)
    key_h = (_key_lines([None] * n_handles, notes, 4) + 0.6) * _KEY_LINE_H
    height = _RUN_PANELS_H + key_h
    fig = Figure(figsize=(_RUN_W, height))
    fig.suptitle(title, fontsize=13, y=1 - 0.12 / height, va="top")
    gs = fig.add_gridspec(3, 2, left=1.05 / _RUN_W, right=1 - 0.2 / _RUN_W,
                          top=1 - 0.75 / height, bottom=(key_h + 0.55) / height,
                          hspace=0.42, wspace=0.24)

    ax_p = fig.add_subplot(gs[0, 0])
    plot_paths(ax_p, runs, obstacles=obstacles, show_a=True, max_points=max_points,
               legend=False, by=by)
    ax_p.set_title("paths: reference (dashed), P (thick), axle midpoint A (thin)", fontsize=10)
    handles = _line_handles(ax_p) + handles_extra

    err_axes = [fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])]
    for ax, s in zip(err_axes, ("err_x", "err_y", "err_heading"), strict=True):
        plot_series(ax, runs, s, ylabel=axis_label(*SERIES[s]), max_points=max_points,
                    legend=False, by=by, duration=duration)
        ax.set_title(f"{SERIES[s][0]} (reference − actual)", fontsize=10)

    ax_t = fig.add_subplot(gs[2, 0], sharex=err_axes[0])
    _wheel_panel(ax_t, runs, "torque", by=by, duration=duration,
                 max_points=max_points).apply([ax_t], FLOORS["N·m"])
    _time_axes(ax_t, duration, axis_label("wheel torque", "N·m"))
    ax_t.set_title("applied wheel torques", fontsize=10)
    _early_end_note(ax_t, runs, duration)

    ax_d = fig.add_subplot(gs[2, 1], sharex=err_axes[0])
    ext = _injected(ax_d, runs, max_points)
    has_estimate = any("estimate" in log and np.isfinite(np.asarray(log["estimate"],
                                                                    dtype=float)).any()
                       for _, log in runs)
    ext.merge(_wheel_panel(ax_d, runs, "estimate", by=by, duration=duration,
                           max_points=max_points, lw=0.9))
    ext.apply([ax_d], FLOORS["N·m"])
    _time_axes(ax_d, duration, axis_label("torque", "N·m"))
    ax_d.set_title("injected disturbance (grey) and the AFC estimate of it"
                   if has_estimate else "injected disturbance (grey); no AFC estimate",
                   fontsize=10)
    _early_end_note(ax_d, runs, duration)
    _fig_key(fig, handles, notes, ncol=4)
    return fig


def figure_single_run(path_png: str | os.PathLike[str], meta: Mapping[str, Any],
                      log: Mapping[str, np.ndarray], *,
                      obstacles: Sequence[Mapping[str, Any]] = (),
                      max_points: int = MAX_POINTS, formats: Sequence[str] = ("png",)
                      ) -> list[Path]:
    """The figure of `wmr-mj run` (figure_run of the one run)."""
    return figure_run(path_png, [(meta, log)], obstacles=obstacles, max_points=max_points,
                      formats=formats)
