"""Matplotlib figures of runs: reference and actual paths, track errors (the paper's Figs. 4-13).

Figures are drawn on `matplotlib.figure.Figure` with the Agg canvas, never through pyplot: no global
state, so figures can be made from worker threads or processes, and no display is needed.

Readability rules, because the runs span eleven decades (PD under the paper's 10 kN·m disturbance
leaves the path by 1e5 m while PD-AFC stays within millimetres):
- path panels are framed on the reference (and obstacles), not on the data; a path that leaves the
  frame is clipped and its legend entry gives its peak error;
- error panels switch to a symlog axis when the peaks of the lines differ by more than 1e3, with
  the linear band set to the smallest peak, so the small errors stay readable;
- a run that diverged is drawn up to its divergence, ends with an X, and says when in the legend.
Every line is decimated to at most `max_points` points (a strided slice plus the last sample).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from wmr_mj.outputs.files import atomic_path
from wmr_mj.outputs.recording import controller_color, extent, valid_length
from wmr_mj.registry import CONTROLLERS

Run = tuple[Mapping[str, Any], Mapping[str, np.ndarray]]

PLANT_ORDER = ("mujoco", "analytic")
PLANT_TITLES = {"mujoco": "MuJoCo plant (contact physics)",
                "analytic": "analytic plant (the paper's model)"}
MAX_POINTS = 3000
DPI = 100
# m: an error this small is round-off, not a scale to draw (metres, for a robot).
ROUND_OFF = 1e-9
# A symlog axis once the line peaks differ by more than this factor.
_DECADES_FOR_SYMLOG = 1e3


def _rgb(controller: str) -> tuple[float, float, float]:
    return tuple(c / 255 for c in controller_color(controller))  # type: ignore[return-value]


def _sorted_runs(runs: Sequence[Run]) -> list[Run]:
    order = CONTROLLERS.names()  # registration order: the built-ins first

    def key(run: Run) -> tuple[int, str]:
        c = str(run[0]["controller"])
        return (order.index(c) if c in order else len(order), c)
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


def _label(meta: Mapping[str, Any], log: Mapping[str, np.ndarray], end: int) -> str:
    label = str(meta["controller"])
    if _diverged(meta):
        t_div = meta.get("diverged_at")
        if t_div is None and end > 0:
            t_div = float(np.asarray(log["t"])[end - 1])
        label += f" — diverged at {t_div:.3f} s" if t_div is not None else " — diverged"
    return label


def _fmt(v: float) -> str:
    return f"{v:.2g}" if 1e-2 <= abs(v) < 1e3 else f"{v:.1e}"


def _frame(runs: Sequence[Run], obstacles: Sequence[Mapping[str, Any]] = ()
           ) -> tuple[float, float, float, float]:
    """x0, x1, y0, y1 of the reference paths (and obstacles), with a margin."""
    box = extent([log for _, log in runs], obstacles)
    if box is None:
        return -1.0, 1.0, -1.0, 1.0
    x0, x1, y0, y1 = box
    m = 0.15 * max(x1 - x0, y1 - y0, 0.5)
    return x0 - m, x1 + m, y0 - m, y1 + m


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
               legend: bool = True) -> None:
    """Draw the reference path of P and the actual P path of each run on `ax` (metres, equal axes).

    The view is framed on the reference: a path that leaves it is clipped, and its legend entry
    names its peak position error. `show_a` adds the path of the axle midpoint A, thin.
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
            ax.plot(ref[0, 0], ref[0, 1], marker="o", color="black", ms=5, ls="none", zorder=5)
    for meta, log in _sorted_runs(runs):
        end = valid_length(meta, log)
        rows = _plot_rows(end, max_points)
        if not len(rows):
            continue
        p = np.asarray(log["p"], dtype=float)[rows]
        color = _rgb(str(meta["controller"]))
        label = _label(meta, log, end)
        ref = np.asarray(log["ref"], dtype=float)[rows, :2]
        peak = float(np.nanmax(np.hypot(*(ref - p).T)))
        outside = (p[:, 0].min() < x0 or p[:, 0].max() > x1 or p[:, 1].min() < y0
                   or p[:, 1].max() > y1)
        if outside:
            # A run that did not finish has no error figure (its end is marked instead).
            label += (" (leaves view)" if _diverged(meta)
                      else f" (leaves view; peak error {_fmt(peak)} m)")
        ax.plot(p[:, 0], p[:, 1], color=color, lw=1.4, zorder=3, label=label)
        if show_a:
            a = np.asarray(log["pose"], dtype=float)[rows]
            ax.plot(a[:, 0], a[:, 1], color=color, lw=0.6, alpha=0.6, zorder=3)
        if _diverged(meta):
            # The last valid point, pulled onto the frame edge when it lies beyond it, so the X
            # shows where the path left.
            xe = float(np.clip(p[-1, 0], x0, x1))
            ye = float(np.clip(p[-1, 1], y0, y1))
            ax.plot(xe, ye, marker="X", ms=10, color=color, mec="black", ls="none", zorder=6)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend:
        # Below the axes: inside, it would hide part of the paths whatever corner it took.
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8,
                  frameon=False)


def _nice_ceil(v: float) -> float:
    """The smallest of 1, 2, 5 × 10^k that is ≥ v."""
    k = math.floor(math.log10(v))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**k >= v * (1 - 1e-12):
            return m * 10.0**k
    return 10.0 ** (k + 1)


def symlog_band(peaks: Sequence[float]) -> float | None:
    """The linear band of a symlog axis for lines with these peaks, or None for a linear axis.

    The band holds the group of small lines (peaks within 100× of the smallest) exactly, so they
    read as on a linear axis; only lines far above it (a diverging PD) go logarithmic.
    """
    peaks = sorted(p for p in peaks if math.isfinite(p) and p > 0)
    if len(peaks) < 2 or peaks[-1] / peaks[0] <= _DECADES_FOR_SYMLOG:
        return None
    small = [p for p in peaks if p <= 100.0 * peaks[0]]
    return _nice_ceil(max(small))


def _tick_label(v: float) -> str:
    if v == 0:
        return "0"
    if 1e-3 <= abs(v) < 1e3:
        return f"{v:g}"
    k = round(math.log10(abs(v)))
    return f"${'-' if v < 0 else ''}10^{{{k}}}$"


def _apply_symlog(ax: Axes, band: float, lo: float, hi: float, note: bool = True) -> None:
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    # Half the height for the band: linscale is in decades per half-band, and the log part spans
    # log10(peak / band) decades on the side(s) the data reach.
    top = max(abs(lo), abs(hi), band)
    decades = math.log10(top / band)
    ax.set_yscale("symlog", linthresh=band, linscale=max(0.5, decades / 2))
    y0, y1 = min(lo * 1.5, -band), max(hi * 1.5, band)
    ax.set_ylim(y0, y1)
    ax.axhspan(-band, band, color="0.94", zorder=0, lw=0)
    # matplotlib's symlog ticks put one tick in the linear band and crowd the decades: ticks at
    # 0, ±band/2, ±band inside, and at most four decades on each side outside.
    k0 = math.floor(math.log10(band)) + 1
    k1 = math.floor(math.log10(top))
    step = max(1, math.ceil((k1 - k0 + 1) / 4))
    ticks = [0.0, band / 2, -band / 2, band, -band]
    for k in range(k1, k0 - 1, -step):
        if 10.0**k > 3.0 * band:
            ticks += [10.0**k, -(10.0**k)]
    ticks = sorted(t for t in ticks if y0 <= t <= y1)
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: _tick_label(v)))
    if note:
        ax.set_ylabel(ax.get_ylabel() + "\nsymlog: linear in the shaded band")


def _set_scale(axes: Sequence[Axes], peaks: Sequence[float], lo: float, hi: float) -> None:
    """Linear, or symlog when the peaks span more than 3 decades (see `symlog_band`)."""
    band = symlog_band(peaks)
    if band is None:
        return
    for i, ax in enumerate(axes):
        _apply_symlog(ax, band, lo, hi, note=(i == 0))


def plot_series(ax: Axes, runs: Sequence[Run], series: str, *, column: int | None = None,
                ylabel: str = "", max_points: int = MAX_POINTS, legend: bool = True,
                scale: bool = True) -> tuple[list[float], float, float]:
    """Draw one series per run against time; return (peaks |value|, min, max) for shared scales.

    `series` is "err_x", "err_y", "err_pos" (reference − actual P) or a log key with `column`.
    """
    peaks = []
    drawn = 0
    lo, hi = math.inf, -math.inf
    for meta, log in _sorted_runs(runs):
        end = valid_length(meta, log)
        rows = _plot_rows(end, max_points)
        if not len(rows):
            continue
        t = np.asarray(log["t"], dtype=float)[rows]
        if series.startswith("err_"):
            e = np.asarray(log["ref"], dtype=float)[rows, :2] - np.asarray(log["p"], float)[rows]
            y = {"err_x": e[:, 0], "err_y": e[:, 1], "err_pos": np.hypot(e[:, 0], e[:, 1])}[series]
        else:
            y = np.asarray(log[series], dtype=float)[rows, column if column is not None else 0]
        if not np.isfinite(y).any():
            continue
        peak = float(np.nanmax(np.abs(y)))
        diverged = _diverged(meta)
        # A run that did not finish has no peak figure in its legend. Round-off sets no scale
        # (a run diverged in its first milliseconds would pull a symlog band down to 1e-17 m).
        if peak > ROUND_OFF:
            peaks.append(peak)
        drawn += 1
        lo, hi = min(lo, float(np.nanmin(y))), max(hi, float(np.nanmax(y)))
        color = _rgb(str(meta["controller"]))
        label = _label(meta, log, end) + ("" if diverged else f" (peak {_fmt(peak)})")
        ax.plot(t, y, color=color, lw=1.0, label=label)
        if diverged:
            ax.plot(t[-1], y[-1], marker="X", ms=9, color=color, mec="black", ls="none", zorder=6)
    if scale and peaks:
        _set_scale([ax], peaks, lo, hi)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend and drawn:
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    return peaks, lo, hi


def plot_errors(axes: Sequence[Axes], runs: Sequence[Run], *, max_points: int = MAX_POINTS,
                legend: bool = True) -> list[tuple[list[float], float, float]]:
    """Draw the x and y track errors (reference − actual P, m) over time on axes[0], axes[1]."""
    out = []
    for ax, series, name in zip(axes, ("err_x", "err_y"), ("x", "y"), strict=False):
        out.append(plot_series(ax, runs, series, ylabel=f"{name} error (m)",
                               max_points=max_points, legend=legend))
    return out


def _plants(runs: Sequence[Run]) -> list[str]:
    present = {str(m["plant"]) for m, _ in runs}
    return [p for p in PLANT_ORDER if p in present] + sorted(present - set(PLANT_ORDER))


def _save(fig: Figure, path_png: str | os.PathLike[str]) -> None:
    FigureCanvasAgg(fig)
    with atomic_path(path_png) as tmp:
        fig.savefig(tmp, dpi=DPI)


def figure_paths_and_errors(path_png: str | os.PathLike[str], runs: Sequence[Run], title: str,
                            *, obstacles: Sequence[Mapping[str, Any]] = (),
                            max_points: int = MAX_POINTS) -> None:
    """One figure per trajectory and disturbance: a column per plant (mujoco, analytic).

    Rows: reference and actual P paths of every controller; x error over time; y error over time.
    The error rows share their y scale across plants, so the columns compare at a glance.
    """
    plants = _plants(runs)
    ncol = max(1, len(plants))
    fig = Figure(figsize=(6.4 * ncol, 13.0), layout="constrained")
    gs = fig.add_gridspec(3, ncol, height_ratios=[1.6, 1.0, 1.0])
    fig.suptitle(title, fontsize=14)
    err_axes: list[list[Axes]] = [[], []]
    peaks: list[list[float]] = [[], []]
    ranges = [[math.inf, -math.inf], [math.inf, -math.inf]]
    for j, plant in enumerate(plants):
        mine = [r for r in runs if str(r[0]["plant"]) == plant]
        ax_p = fig.add_subplot(gs[0, j])
        plot_paths(ax_p, mine, obstacles=obstacles, max_points=max_points)
        ax_p.set_title(PLANT_TITLES.get(plant, plant))
        ax_x = fig.add_subplot(gs[1, j], sharey=err_axes[0][0] if j else None)
        ax_y = fig.add_subplot(gs[2, j], sharex=ax_x, sharey=err_axes[1][0] if j else None)
        for row, ax, series, name in ((0, ax_x, "err_x", "x"), (1, ax_y, "err_y", "y")):
            pk, lo, hi = plot_series(ax, mine, series, ylabel=f"{name} error (m)",
                                     max_points=max_points, scale=False)
            peaks[row] += pk
            ranges[row] = [min(ranges[row][0], lo), max(ranges[row][1], hi)]
            ax.set_title(f"{name} track error — {plant}", fontsize=10)
            err_axes[row].append(ax)
    for row in range(2):
        if peaks[row]:
            # One y scale per row, from the lines of every plant, so the columns compare directly.
            _set_scale(err_axes[row], peaks[row], *ranges[row])
    _save(fig, path_png)


def figure_single_run(path_png: str | os.PathLike[str], meta: Mapping[str, Any],
                      log: Mapping[str, np.ndarray], *,
                      obstacles: Sequence[Mapping[str, Any]] = (),
                      max_points: int = MAX_POINTS) -> None:
    """The figure of `wmr-mj run`: paths, errors, torques and disturbance, wheel speeds, IN."""
    run = [(meta, log)]
    fig = Figure(figsize=(13.0, 12.0), layout="constrained")
    axs = fig.subplots(3, 2)
    status = str(meta.get("status", "ok"))
    if _diverged(meta):
        status += f" at {meta.get('diverged_at')} s"
    fig.suptitle(f"{meta['trajectory']} · {meta['controller']} · disturbance {meta['disturbance']}"
                 f" · {meta['plant']} plant — {status}", fontsize=13)

    plot_paths(axs[0, 0], run, obstacles=obstacles, show_a=True, max_points=max_points)
    axs[0, 0].set_title("paths: reference (dashed), P (thick), A (thin)", fontsize=10)

    ax = axs[0, 1]
    end = valid_length(meta, log)
    rows = _plot_rows(end, max_points)
    t = np.asarray(log["t"], dtype=float)[rows]
    e = np.asarray(log["ref"], dtype=float)[rows, :2] - np.asarray(log["p"], dtype=float)[rows]
    lines = {"x": e[:, 0], "y": e[:, 1], "|e|": np.hypot(e[:, 0], e[:, 1])}
    for (name, y), color in zip(lines.items(), ("tab:blue", "tab:orange", "black"), strict=True):
        ax.plot(t, y, lw=1.0, color=color, label=f"{name} (peak {_fmt(float(np.nanmax(abs(y))))})")
    ax.set_title("track error of P (reference − actual)", fontsize=10)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    # One run has no small line to protect, but a diverging one spans decades on its own: then
    # symlog, linear up to the error it keeps 90 % of the time.
    mag = np.hypot(e[:, 0], e[:, 1])
    if len(mag) and np.isfinite(mag).any():
        typical = max(float(np.nanpercentile(mag, 90)), 1e-9)
        if float(np.nanmax(mag)) > _DECADES_FOR_SYMLOG * typical:
            _apply_symlog(ax, _nice_ceil(typical), float(np.nanmin(e)), float(np.nanmax(mag)))
    ax.legend(fontsize=8, loc="upper left")

    def two(ax: Axes, key: str, title: str, ylabel: str, extra: Sequence[tuple[str, str]] = ()
            ) -> None:
        if key not in log:
            ax.set_visible(False)
            return
        arr = np.asarray(log[key], dtype=float)
        for col, side, color in ((0, "right", "tab:red"), (1, "left", "tab:blue")):
            ax.plot(t, arr[rows, col], lw=1.0, color=color, label=f"{key} {side}")
        for other, style in extra:
            if other in log and np.isfinite(np.asarray(log[other], dtype=float)[rows]).any():
                o = np.asarray(log[other], dtype=float)
                for col, side, color in ((0, "right", "darkred"), (1, "left", "navy")):
                    ax.plot(t, o[rows, col], lw=0.9, ls=style, color=color,
                            label=f"{other} {side}")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(fontsize=8, loc="upper left")

    two(axs[1, 0], "torque", "applied wheel torque", "torque (N·m)")
    two(axs[1, 1], "disturbance", "injected disturbance and AFC estimate", "torque (N·m)",
        extra=(("estimate", "--"),))
    two(axs[2, 0], "wheel_speed", "wheel speeds", "speed (rad/s)")
    two(axs[2, 1], "inertia", "estimated inertia IN", "IN (kg·m²)")
    _save(fig, path_png)
