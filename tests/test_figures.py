"""Matplotlib figures: files, sizes, divergence notes, the axis scale across decades."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from test_recording import synthetic_run  # the one synthetic log generator of the tests

from wmr_mj.outputs.figures import (
    figure_paths_and_errors,
    figure_single_run,
    plot_errors,
    plot_paths,
    symlog_band,
)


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


def test_paths_and_errors_figure(tmp_path: Path) -> None:
    path = tmp_path / "figures" / "circle_paper.png"
    figure_paths_and_errors(path, _six(diverge=True), "circle — paper disturbance")
    assert path.stat().st_size > 50_000
    assert _png_size(path) == (1280, 1300)  # two plant columns of 6.4 in, 13 in tall, 100 dpi
    assert [p.name for p in path.parent.iterdir()] == [path.name]


def test_one_plant_gives_one_column(tmp_path: Path) -> None:
    path = tmp_path / "leaf.png"
    runs = [r for r in _six(diverge=False) if r[0]["plant"] == "analytic"]
    figure_paths_and_errors(path, runs, "leaf — no disturbance")
    assert _png_size(path) == (640, 1300)


@pytest.mark.parametrize("diverge", [False, True])
def test_single_run_figure(tmp_path: Path, diverge: bool) -> None:
    meta, log = synthetic_run(controller="pd", diverge_at=8.0 if diverge else None)
    path = tmp_path / "run.png"
    figure_single_run(path, meta, log)
    assert path.stat().st_size > 50_000
    assert _png_size(path) == (1300, 1200)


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


def test_symlog_band_holds_the_small_lines() -> None:
    assert symlog_band([0.01, 0.02]) is None
    assert symlog_band([1e5, 0.013, 0.004]) == pytest.approx(0.02)
    assert symlog_band([1e5, 1.0, 0.004]) == pytest.approx(0.005)  # 1.0 is not "small" here


def test_lines_are_decimated() -> None:
    fig = Figure()
    ax = fig.add_subplot()
    meta, log = synthetic_run(duration=60.0)  # 60,001 samples
    plot_paths(ax, [(meta, log)], max_points=2000)
    assert all(len(line.get_xdata()) <= 2001 for line in ax.get_lines())
