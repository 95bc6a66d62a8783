"""What a run writes stays within the paper matrix's size budget, and `--full-rate` keeps every
control step, bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import wmr_mj
from wmr_mj.cli import main

# The paper's own matrix (36 runs of 360 s) writes at most 150 MB: per run and simulated second,
# its files (timeseries.npz, run.rrd) and its share of paper.rrd.
BUDGET_BYTES_PER_RUN = 150e6 / 36
PAPER_DURATION = 360.0


def _run_bytes(out: Path, duration: float) -> tuple[int, int]:
    """(the run folder's bytes, its share of a paper.rrd) for one analytic run of `duration`."""
    from wmr_mj.outputs.recording import Rates, record_runs
    from wmr_mj.outputs.report import PAPER_RRD_HZ, PAPER_RRD_KEYS, load_decimated

    # What a run of the paper matrix writes: no figure of its own (the report draws them).
    assert main(["run", "--plant", "analytic", "--duration", str(duration), "--set",
                 "trajectory.period=360", "--figure-format", "none", "--out", str(out)]) == 0
    folder = sum(p.stat().st_size for p in out.iterdir() if p.name != ".wmr-mj.lock")
    log = load_decimated(out)
    meta = {"trajectory": "circle", "controller": "pd-afc", "disturbance": "paper",
            "plant": "analytic", "status": "ok", "diverged_at": None}
    share = record_runs(out.parent / f"paper-{duration:g}.rrd",
                        [(meta, {k: log[k] for k in PAPER_RRD_KEYS if k in log})],
                        decimate_to_hz=Rates(**PAPER_RRD_HZ))["bytes"]
    return folder, share


def test_a_full_length_run_fits_the_paper_matrix_budget(tmp_path, capsys):
    """Two short runs give the bytes per simulated second; a 360 s run, scaled from them, with
    its share of paper.rrd, stays within 85 % of 150 MB / 36, the rest left for the matrix's
    figures and tables (this run, the ideal model under the paper's disturbance, makes about
    3.1 MB)."""
    short, long_ = 2.0, 8.0
    a, pa = _run_bytes(tmp_path / "a", short)
    b, pb = _run_bytes(tmp_path / "b", long_)
    capsys.readouterr()
    per_s = (b + pb - a - pa) / (long_ - short)
    projected = a + pa + per_s * (PAPER_DURATION - short)
    print(f"{per_s:.0f} B per simulated second; a {PAPER_DURATION:g} s run: "
          f"{projected / 1e6:.2f} MB (budget {BUDGET_BYTES_PER_RUN / 1e6:.2f} MB)")
    assert 0 < per_s and projected <= 0.85 * BUDGET_BYTES_PER_RUN
    # timeseries.npz: 25 rows a second of 11 float64 columns (t, ref, p) and 13 float32 ones
    npz = (tmp_path / "b" / "timeseries.npz").stat().st_size
    assert npz < 25 * long_ * (11 * 8 + 13 * 4) + 4096


def test_full_rate_keeps_every_step_bit_for_bit(tmp_path, capsys):
    sc = {"plant": "analytic", "duration": 1.0, "trajectory": {"period": 360.0}}
    out = tmp_path / "r"
    assert main(["run", "--plant", "analytic", "--duration", "1", "--set",
                 "trajectory.period=360", "--no-rerun", "--full-rate", "--out", str(out)]) == 0
    capsys.readouterr()
    mem = wmr_mj.simulate(sc)  # the log, in memory, at the full rate
    with np.load(out / "timeseries.npz") as z:
        assert int(z["stride"]) == 1 and float(z["dt"]) == 0.001
        for k, v in mem.timeseries.items():
            assert z[k].dtype == np.float64, k
            np.testing.assert_array_equal(z[k], v, err_msg=k)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenario"]["output"]["timeseries_hz"] == 0
    assert doc["timeseries"]["rows"] == 1000 and doc["timeseries"]["stride"] == 1
    back = wmr_mj.load(out)
    assert back.full_rate and back.rate_hz == pytest.approx(1000.0)


@pytest.mark.parametrize("command", ["paper", "sweep"])
def test_full_rate_reaches_every_run_of_a_batch(tmp_path, capsys, command):
    out = tmp_path / command
    if command == "paper":
        args = ["paper", "--trajectories", "circle", "--controllers", "pd", "--disturbances",
                "none", "--plants", "analytic", "--readings", "none", "--duration", "0.5"]
    else:
        args = ["sweep", "--param", "plant=analytic", "--param", "duration=0.5"]
    assert main([*args, "--jobs", "1", "--full-rate", "--out", str(out)]) == 0
    capsys.readouterr()
    npz = [p / "timeseries.npz" for p in out.iterdir() if (p / "timeseries.npz").exists()]
    assert len(npz) == 1
    with np.load(npz[0]) as z:
        assert len(z["t"]) == 500 and int(z["stride"]) == 1 and z["p"].dtype == np.float64
