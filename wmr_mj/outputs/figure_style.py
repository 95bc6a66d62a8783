"""What every figure of the project shares: resolution and file formats, axis labels, and the
y scales that read across decades without drawing round-off.

Scales, because the runs span eleven decades (PD under the paper's 10 kN·m disturbance leaves the
path by 1e5 m while PD-AFC stays within millimetres, and a run that diverges in its first
milliseconds has errors of 1e-17 m before it does):
- no axis spans less than the floor of its unit (`FLOORS`): what lies below it is drawn as zero,
  not magnified into a scale of round-off;
- an axis whose lines peak more than 100-fold apart (peaks below the floor not counted) goes symlog,
  linear in a band that holds the small lines exactly, logarithmic beyond it, with at most four
  decades labelled on each side so that the tick labels never overlap.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from wmr_mj.errors import InputError
from wmr_mj.outputs.files import atomic_path

DPI = 150
FORMATS = ("png", "svg", "pdf")
# The smallest half-span of an axis in each unit. 1 µm and 1 µrad are far below anything a
# wheeled robot's tracking can mean, and far above double round-off on metre-sized paths.
FLOORS = {"m": 1e-6, "rad": 1e-6, "N·m": 1e-3, "rad/s": 1e-6, "kg·m²": 1e-6}
# A symlog axis once the line peaks differ by more than this factor: beyond it the small lines
# are a flat line at zero on a linear axis.
DECADES_FOR_SYMLOG = 1e2


def parse_formats(text: str, field: str = "--figure-format") -> tuple[str, ...]:
    """'png,svg' -> ('png', 'svg'): a comma-separated subset of FORMATS, each once, in order."""
    items = list(dict.fromkeys(s.strip().lower() for s in str(text).split(",") if s.strip()))
    if not items or any(s not in FORMATS for s in items):
        raise InputError(field, text, f"a comma-separated subset of {','.join(FORMATS)}")
    return tuple(items)


def figure_paths(path: str | os.PathLike[str], formats: Sequence[str] = ("png",)) -> list[Path]:
    """The files a figure saved at `path` (any suffix) in `formats` is written to."""
    return [Path(path).with_suffix(f".{fmt}") for fmt in formats]


def save_figure(fig: Figure, path: str | os.PathLike[str], formats: Sequence[str] = ("png",)
                ) -> list[Path]:
    """Write `fig` once per format beside `path` (its suffix replaced), each atomically; PNG at
    DPI. The same figure gives the same bytes: no dates in the SVG or PDF, fixed SVG ids."""
    import matplotlib

    FigureCanvasAgg(fig)
    written = []
    for out in figure_paths(path, formats):
        fmt = out.suffix[1:]
        meta = {"svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None},
                "png": {}}[fmt]
        # zlib level 1: a sixth of the encoding time of the default level for a few % more bytes
        extra = {"pil_kwargs": {"compress_level": 1}} if fmt == "png" else {}
        with matplotlib.rc_context({"svg.hashsalt": "wmr-mj", "svg.fonttype": "path",
                                    "pdf.fonttype": 42}), atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=DPI, format=fmt, metadata=meta, **extra)
        written.append(out)
    return written


def label(name: str, unit: str | None) -> str:
    """An axis label in the one style of every figure: 'x error (m)'; a count has no unit."""
    return f"{name} ({unit})" if unit else name


def nice_ceil(v: float) -> float:
    """The smallest of 1, 2, 5 × 10^k that is ≥ v."""
    k = math.floor(math.log10(v))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**k >= v * (1 - 1e-12):
            return m * 10.0**k
    return 10.0 ** (k + 1)


def symlog_band(peaks: Sequence[float], floor: float = 0.0) -> float | None:
    """The linear band of a symlog axis for lines with these peaks, or None for a linear axis.

    Peaks at or below `floor` set no scale. The band holds the group of small lines (peaks
    within 100× of the smallest) exactly, so they read as on a linear axis; only lines far above
    it (a diverging PD) go logarithmic. It is never narrower than `floor`.
    """
    peaks = sorted(p for p in peaks if math.isfinite(p) and p > floor)
    if len(peaks) < 2 or peaks[-1] / peaks[0] <= DECADES_FOR_SYMLOG:
        return None
    small = [p for p in peaks if p <= 100.0 * peaks[0]]
    return max(nice_ceil(max(small)), floor) if floor > 0 else nice_ceil(max(small))


def tick_label(v: float) -> str:
    if v == 0:
        return "0"
    if 1e-3 <= abs(v) < 1e4:
        return f"{v:g}"
    mant, k = f"{abs(v):.0e}".split("e")
    sign = "-" if v < 0 else ""
    k = int(k)
    return f"${sign}10^{{{k}}}$" if mant == "1" else f"${sign}{mant}\\times10^{{{k}}}$"


def apply_symlog(ax: Axes, band: float, lo: float, hi: float, note: bool = True) -> None:
    """A symlog y axis, linear within ±band (shaded), reaching lo..hi."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    top = max(abs(lo), abs(hi), band)
    decades = math.log10(top / band)
    # Half the height for the band: linscale is in decades per half-band.
    ax.set_yscale("symlog", linthresh=band, linscale=max(0.5, decades / 2))
    y0 = -band * 1.05 if lo >= -band else lo * 1.5
    y1 = band * 1.05 if hi <= band else hi * 1.5
    ax.set_ylim(y0, y1)
    ax.axhspan(-band, band, color="0.94", zorder=0, lw=0)
    # matplotlib's own symlog ticks put one tick in the band and crowd the decades: 0 and ±band
    # inside, at most four decades on each side outside, none within 3× of the band's edge.
    k0 = math.floor(math.log10(band)) + 1
    k1 = math.floor(math.log10(top))
    step = max(1, math.ceil((k1 - k0 + 1) / 4))
    ticks = [0.0, band, -band]
    for k in range(k1, k0 - 1, -step):
        if 10.0**k > 3.0 * band:
            ticks += [10.0**k, -(10.0**k)]
    ticks = sorted(t for t in ticks if y0 <= t <= y1)
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: tick_label(v)))
    if note:
        ax.set_ylabel(ax.get_ylabel() + "\nsymlog, linear in the shaded band")


def set_scale(axes: Sequence[Axes], peaks: Sequence[float], lo: float, hi: float,
              floor: float) -> None:
    """One y scale for `axes` holding lines with these peaks and range lo..hi: symlog across
    decades (symlog_band), else linear, never narrower than ±floor."""
    from matplotlib.ticker import FixedLocator, FuncFormatter

    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, 0.0
    band = symlog_band(peaks, floor)
    for i, ax in enumerate(axes):
        if band is not None:
            apply_symlog(ax, band, lo, hi, note=(i == 0))
        elif max(abs(lo), abs(hi)) <= floor:
            # Only round-off (or nothing) to draw: the floor is the scale, and the lines read 0.
            ax.set_ylim(-1.05 * floor, 1.05 * floor)
            ax.yaxis.set_major_locator(FixedLocator([-floor, 0.0, floor]))
            ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: tick_label(v)))
        elif hi - lo < 2 * floor:
            mid = (lo + hi) / 2  # a constant line, off zero: its round-off is not a scale
            ax.set_ylim(mid - floor, mid + floor)
        else:
            pad = 0.05 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)
