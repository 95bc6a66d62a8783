"""Matplotlib figures: files and formats, sizes, units, divergence notes, the axis scales."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from test_recording import synthetic_run  # the one synthetic log generator of the tests

from wmr_mj.errors import InputError
from wmr_mj.outputs.figure_style import DPI, parse_formats
from wmr_mj.outputs.figures import (
    draw_paths_and_errors,
    draw_run,
    figure_paths_and_errors,
    figure_run,
    plot_errors,
    plot_paths,
    symlog_band,
)

UNIT = re.compile(r"^.+ \([^()]+\)(\n.*)?$")  # "x error (m)", with symlog's note below it


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def _six(diverge: bool) -> list:
    return [synthetic_run(controller=c, plant=p, seed=i,
                          diverge_at=(6.0 if p == "mujoco" else 14.0) if diverge and c == "pd"
                          else None,
                          truncate=p == "analytic")
            for i, (c, p) in enumerate((c, p) for c in ("pd", "afc", "pd-afc")
                                       for p in ("mujoco", "analytic"))]


def _texts(fig: Figure) -> list[str]:
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))]


def _panels(fig: Figure) -> list:
    return [ax for ax in fig.axes if ax.axison]


def test_paths_and_errors_figure_in_every_format(tmp_path: Path) -> None:
    path = tmp_path / "figures" / "circle_paper.png"
    written = figure_paths_and_errors(path, _six(diverge=True), "circle — paper disturbance",
                                      formats=("png", "svg", "pdf"), max_points=300)
    assert [p.name for p in written] == ["circle_paper.png", "circle_paper.svg",
                                         "circle_paper.pdf"]
    assert sorted(p.name for p in path.parent.iterdir()) == sorted(p.name for p in written)
    assert _png_size(path)[0] == 2 * 6.4 * DPI == 1920  # two plant columns of 6.4 in
    assert path.stat().st_size > 20_000
    svg = (tmp_path / "figures" / "circle_paper.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg and svg.rstrip().endswith("</svg>")
    pdf = (tmp_path / "figures" / "circle_paper.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-32:]


def test_figures_are_the_same_bytes_twice(tmp_path: Path) -> None:
    runs = [synthetic_run(controller="pd-afc", duration=4.0)]
    a = figure_run(tmp_path / "a.png", runs, formats=("png", "svg", "pdf"), max_points=200)
    b = figure_run(tmp_path / "b.png", runs, formats=("png", "svg", "pdf"), max_points=200)
    for x, y in zip(a, b, strict=True):
        assert x.read_bytes() == y.read_bytes(), x.name


def test_every_panel_has_units_and_a_heading_error() -> None:
    for fig in (draw_paths_and_errors(_six(diverge=True), "t"),
                draw_run([synthetic_run(controller="pd-afc")])):
        panels = _panels(fig)
        assert panels
        for ax in panels:
            assert UNIT.match(ax.get_xlabel()), ax.get_xlabel()
            assert UNIT.match(ax.get_ylabel()), ax.get_ylabel()
        assert any(ax.get_ylabel().startswith("heading error (rad)") for ax in panels)


def test_one_plant_gives_one_column() -> None:
    runs = [r for r in _six(diverge=False) if r[0]["plant"] == "analytic"]
    fig = draw_paths_and_errors(runs, "leaf — no disturbance")
    assert fig.get_size_inches()[0] == pytest.approx(6.4)


def test_run_figure_has_the_six_panels(tmp_path: Path) -> None:
    meta, log = synthetic_run(controller="pd-afc", disturbance="paper")
    path = tmp_path / "figure.png"
    figure_run(path, [(meta, log)])
    assert _png_size(path)[0] == 13 * DPI
    titles = [ax.get_title() for ax in _panels(draw_run([(meta, log)]))]
    assert len(titles) == 6
    assert any("torque" in t for t in titles) and any("AFC estimate" in t for t in titles)


def test_a_diverged_run_says_when_and_why_and_no_peak() -> None:
    meta, log = synthetic_run(controller="pd", plant="mujoco", diverge_at=0.004,
                              duration=10.0)
    meta["reason"] = ("the disturbance reached 10000 N m on a wheel. MuJoCo instability "
                      "warning: a NaN")
    meta["duration"] = 10.0
    fig = draw_run([(meta, log)])
    text = "\n".join(_texts(fig))
    assert "diverged at t = 0.004 s — the disturbance reached 10000 N m on a wheel" in text
    assert "peak" not in text  # a run that did not finish has no error figure
    assert "diverged by t = 0.004 s" in text  # the empty panels say why they are empty
    for ax in _panels(fig)[1:]:
        # The time axes span the scenario: the run is seen to end at its start.
        assert ax.get_xlim() == pytest.approx((0.0, 10.0))


def test_round_off_sets_no_scale() -> None:
    # A run that diverged in its first steps: errors of 1e-17 m before it did.
    meta, log = synthetic_run(controller="pd", plant="mujoco", diverge_at=0.003,
                              duration=2.0)
    log["p"] = log["ref"][:, :2] + 1e-17
    fig = draw_run([(meta, log)])
    err = [ax for ax in _panels(fig) if ax.get_ylabel().startswith(("x error", "y error"))]
    assert err
    for ax in err:
        lo, hi = ax.get_ylim()
        assert hi == pytest.approx(1.05e-6) and lo == pytest.approx(-1.05e-6)
        assert ax.get_yscale() == "linear"


def test_diverged_run_is_noted_and_clipped() -> None:
    fig = Figure()
    ax = fig.add_subplot()
    runs = [r for r in _six(diverge=True) if r[0]["plant"] == "mujoco"]
    plot_paths(ax, runs)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "reference"
    pd_label = next(s for s in labels if s.startswith("pd "))
    assert "diverged at 6.000 s" in pd_label and "leaves view" in pd_label
    assert "peak" not in pd_label  # a run that did not finish has no error figure
    # Framed on the reference circle, not on the 1e5 m excursion.
    assert ax.get_xlim()[1] < 2.0 and ax.get_ylim()[1] < 2.0
    # The diverged line stops at its divergence.
    pd_line = next(line for line in ax.get_lines() if line.get_label() == pd_label)
    assert np.isfinite(pd_line.get_xdata()).all()


def test_error_axis_goes_symlog_only_across_decades() -> None:
    fig = Figure()
    calm = fig.subplots(2)
    plot_errors(calm, [r for r in _six(diverge=False) if r[0]["plant"] == "mujoco"])
    assert [a.get_yscale() for a in calm] == ["linear", "linear"]
    wild = fig.subplots(2)
    plot_errors(wild, [r for r in _six(diverge=True) if r[0]["plant"] == "mujoco"])
    assert wild[0].get_yscale() == "symlog"  # the x error of the diverging PD reaches 1e5 m
    ticks = wild[0].get_yticks()
    assert len(ticks) <= 11 and min(abs(t) for t in ticks if t) >= 1e-6


def test_symlog_band_holds_the_small_lines() -> None:
    assert symlog_band([0.01, 0.02]) is None
    assert symlog_band([1e5, 0.013, 0.004]) == pytest.approx(0.02)
    assert symlog_band([1e5, 1.0, 0.004]) == pytest.approx(0.005)  # 1.0 is not "small" here
    # Round-off below the floor sets no band.
    assert symlog_band([1e5, 1e-17, 3e-16], floor=1e-6) is None
    assert symlog_band([1e5, 1e-9, 0.5], floor=1e-6) == pytest.approx(0.5)


def test_lines_are_decimated() -> None:
    fig = Figure()
    ax = fig.add_subplot()
    meta, log = synthetic_run(duration=60.0)  # 60,001 samples
    plot_paths(ax, [(meta, log)], max_points=2000)
    assert all(len(line.get_xdata()) <= 2001 for line in ax.get_lines())


def test_figure_formats_are_checked() -> None:
    assert parse_formats("svg, PNG,svg") == ("svg", "png")
    for bad in ("", "jpeg", "png,gif"):
        with pytest.raises(InputError, match="--figure-format.*png,svg,pdf"):
            parse_formats(bad)
