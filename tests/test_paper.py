"""`wmr-mj paper` on a reduced matrix: every file, a row per run, resume, diverged rows."""

import csv
import json
import re

from wmr_mj.cli import main
from wmr_mj.metrics import METRIC_KEYS

ARGS = ["paper", "--duration", "1", "--trajectories", "circle", "--controllers", "pd,pd-afc",
        "--jobs", "2"]


def test_paper_reduced_matrix_writes_every_file_and_resumes(tmp_path, capsys):
    out = tmp_path / "paper"
    # One second of the paper's 360 s circle (at the paper's speed), for every run.
    cfg = tmp_path / "base.toml"
    cfg.write_text('[trajectory]\nname = "circle"\nperiod = 360.0\n')
    args = [*ARGS, "--config", str(cfg), "--out", str(out)]
    assert main(args) == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert len(rows) == 1 * 2 * 3 * 2
    assert list(rows[0])[:5] == ["trajectory", "controller", "disturbance", "plant", "status"]
    assert tuple(list(rows[0])[5:5 + len(METRIC_KEYS)]) == METRIC_KEYS
    assert {r["plant"] for r in rows} == {"mujoco", "analytic"}
    # The paper disturbance diverges MuJoCo within milliseconds; the matrix goes on regardless
    # and reports it in its row.
    diverged = [r for r in rows if r["status"] == "diverged"]
    assert diverged and all(r["plant"] == "mujoco" and r["disturbance"] == "paper"
                            for r in diverged)
    assert all(float(r["diverged_at"]) < 1.0 for r in diverged)
    assert all(r["status"] == "ok" for r in rows if r["disturbance"] == "none")
    # Half the friction bound: contact physics carries it.
    assert all(r["status"] == "ok" for r in rows if r["disturbance"] == "feasible")
    report = (out / "report.md").read_text()
    figures = re.findall(r"\]\((figures/[^)]+\.png)\)", report)
    assert len(figures) == 3
    for f in figures:
        assert (out / f).stat().st_size > 10_000
    assert (out / "paper.rrd").stat().st_size > 0
    for r in rows:
        sub = out / f"{r['trajectory']}-{r['controller']}-{r['disturbance']}-{r['plant']}"
        assert (sub / "metrics.json").exists() and (sub / "run.rrd").exists()

    # Re-running skips what is complete.
    stamp = (out / "circle-pd-none-analytic" / "metrics.json").stat().st_mtime_ns
    capsys.readouterr()
    assert main(args) == 0
    # The 12 runs of the matrix and the 5 readings of the zero-error claim beside it.
    assert "17 already complete" in capsys.readouterr().err
    assert len(list(csv.DictReader((out / "readings.csv").open()))) == 5
    assert (out / "circle-pd-none-analytic" / "metrics.json").stat().st_mtime_ns == stamp
    doc = json.loads((out / "circle-pd-none-analytic" / "metrics.json").read_text())
    assert doc["scenario"]["duration"] == 1.0


def test_quick_drives_the_papers_paths_at_the_papers_speed(tmp_path):
    """`--quick` is the same physics for a shorter time: the first 60 s of the paper's 360 s
    paths, so the leaf and the roundabout on MuJoCo without disturbance track as in the paper run
    (driven in 60 s, they diverged)."""
    out = tmp_path / "quick"
    assert main(["paper", "--quick", "--trajectories", "leaf,roundabout", "--controllers",
                 "pd-afc", "--disturbances", "none", "--plants", "mujoco", "--jobs", "2",
                 "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [(r["trajectory"], r["status"]) for r in rows] == [("leaf", "ok"), ("roundabout", "ok")]
    assert all(float(r["rms_pos"]) < 0.005 for r in rows)
    for r in rows:
        doc = json.loads((out / f"{r['trajectory']}-pd-afc-none-mujoco" / "metrics.json")
                         .read_text())
        assert doc["scenario"]["duration"] == 60.0
        assert doc["reference"]["period"] > 359.99 and doc["reference"]["period"] <= 360.0
    assert "leaf 23.4 m in 360 s" in (out / "report.md").read_text()


def test_paper_judges_the_zero_error_claim_reading_by_reading(tmp_path):
    """Each reading's verdict in report.md quotes its own run (readings.csv), and the contact
    physics section computes the paper amplitude's ratio to the friction bound."""
    out = tmp_path / "paper"
    assert main(["paper", "--duration", "2", "--trajectories", "circle", "--controllers",
                 "pd,pd-afc", "--disturbances", "paper,feasible", "--plants", "analytic",
                 "--jobs", "1", "--out", str(out)]) == 0
    rows = {r["reading"]: r for r in csv.DictReader((out / "readings.csv").open())}
    # The readings on the analytic plant (the MuJoCo one is left out with --plants analytic).
    assert set(rows) == {"algebraic", "common", "differential", "model-linear"}
    assert all(r["status"] == "ok" and r["plant"] == "analytic" for r in rows.values())
    rms = {k: float(r["rms_pos"]) for k, r in rows.items()}
    # The delay-free loop cancels the disturbance; the sampled loop does not; the model IN
    # with a prediction comes within millimetres (docs/paper-mapping.md).
    assert rms["algebraic"] < 1e-5
    assert rms["model-linear"] < 1e-2
    assert rms["common"] > 0.1 and rms["differential"] > 0.1
    summary = {(r["controller"], r["disturbance"]): r
               for r in csv.DictReader((out / "summary.csv").open())}
    assert float(summary["pd-afc", "paper"]["rms_pos"]) > 0.1
    report = (out / "report.md").read_text()
    for name, r in rows.items():
        verdict = "holds" if rms[name] < 0.01 else "does not hold"
        line = next(ln for ln in report.splitlines() if ln.startswith(f"| {name} |"))
        assert f"{float(r['rms_pos']):.3g} m RMS" in line and f"**{verdict}**" in line, line
    sampled = next(ln for ln in report.splitlines() if ln.startswith("| sampled |"))
    assert "**does not hold**" in sampled
    from wmr_mj.model import friction_bound
    from wmr_mj.params import robot_params

    bound = friction_bound(robot_params(None))
    assert f"is {10000 / bound:.0f}× the {bound:.3g} N m" in report
    # PD-AFC against PD under the feasible disturbance, from their rows.
    pd, pa = summary["pd", "feasible"], summary["pd-afc", "feasible"]
    holds = float(pd["rms_pos"]) >= 10 * float(pa["rms_pos"])
    assert (f"**{'holds' if holds else 'does not hold'}** — PD-AFC "
            f"{float(pa['rms_pos']):.3g} m RMS") in report
