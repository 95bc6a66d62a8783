"""A run that did not finish reports no result figure, anywhere; it is dated to its bad step,
and says in words why it stopped."""

import csv
import json
import math
import re
import subprocess

import numpy as np
import pytest
from conftest import run_cli_in_process

from wmr_mj.build import build
from wmr_mj.cli import main
from wmr_mj.loop import run_loop
from wmr_mj.metrics import METRIC_KEYS
from wmr_mj.model import friction_bound
from wmr_mj.params import robot_params
from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve

SLOW = ["--set", "trajectory.period=360"]  # the paper's speed on its circle
FACTS = {"collisions"}


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_cli_in_process(args)


def _mujoco_time(reason: str) -> float:
    """The time MuJoCo printed in its own warning ("... Time = 0.0040.")."""
    return float(re.search(r"Time = ([0-9.]+)\.\)", reason).group(1))


def test_the_default_run_says_why_it_diverged_and_reports_no_figure(tmp_path):
    # The default scenario (the paper's: circle, PD-AFC, 10 kN m, MuJoCo), its first 0.5 s.
    out = tmp_path / "d"
    r = _cli("run", "--duration", "0.5", *SLOW, "--no-rerun", "--out", str(out))
    assert r.returncode == 0, r.stderr
    line = r.stdout.strip()
    assert "\n" not in line
    doc = json.loads((out / "metrics.json").read_text())
    # Dated to the bad step: MuJoCo's own warning time, to the control step.
    assert doc["status"] == "diverged"
    assert doc["diverged_at"] == pytest.approx(_mujoco_time(doc["reason"]), abs=1e-9)
    assert doc["diverged_at"] == pytest.approx(doc["timing"]["steps"] * 0.001, abs=1e-12)
    assert doc["diverged_at"] == pytest.approx(0.004, abs=1e-12)
    # The line: status, time, reason; no figure.
    assert line.startswith("circle-pd-afc-paper-mujoco: diverged at t=0.004 s (")
    for figure in ("rms_pos", "max_pos", "effort_rms", "real time"):
        assert figure not in line
    # The reason in words: both torques, their ratio, where to read more, the joint by name.
    bound = friction_bound(robot_params(None))
    assert f"the disturbance reached 10000 N m on a wheel, {10000 / bound:.0f}x the " \
           f"{bound:#.3g} N m that a drive wheel's friction with the floor can pass" in line
    assert "docs/paper-mapping.md" in line
    assert "the right drive wheel (joint wheel_right, DOF 6)" in line
    assert doc["reason"] in line
    # metrics.json: every figure null, the facts kept; the rows before, filed apart.
    m = doc["metrics"]
    assert set(METRIC_KEYS) <= set(m)
    assert all(v is None for k, v in m.items() if k not in FACTS), m
    assert m["collisions"] == 0
    before = doc["before_divergence"]
    assert before["span_s"] == pytest.approx([0.0, 0.004])
    assert all(isinstance(before["metrics"][k], float) for k in ("rms_pos", "net_torque_max"))


def test_analytic_runs_name_no_friction(tmp_path, capsys):
    # The ideal model has no friction limit: a run stopped by the error bound says only that.
    out = tmp_path / "a"
    assert main(["run", "--plant", "analytic", "--controller", "pd", "--duration", "1", *SLOW,
                 "--set", "divergence.max_error=1.0", "--no-rerun", "--out", str(out)]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "diverged"
    assert doc["reason"] == "tracking error beyond divergence.max_error=1 m"
    line = capsys.readouterr().out.strip()
    assert line == (f"circle-pd-paper-analytic: diverged at t={doc['diverged_at']:.3f} s "
                    f"({doc['reason']}) -> {out}")


@pytest.mark.parametrize("compiled", [True, False])
def test_diverged_at_is_the_first_step_past_the_bound(compiled):
    # The same run without the bound logs every step. The bound is checked after each step k
    # on P's new position (log row k + 1) against the reference of step k: the first k past it
    # is the bad step, which the bounded run must name, to the step.
    over = {"plant": "analytic", "controller.name": "pd", "duration": 0.5,
            "disturbance.amplitude": 100.0, "trajectory.period": 360.0}
    free = build(resolve(overrides=over))
    log = run_loop(free.plant, free.controller, free.ref, free.dist, free.sensors, free.n,
                   compiled=compiled).log
    bound = 0.05
    err = np.abs(free.ref[:-1, :2] - log[1:, 1:3]).max(axis=1)
    k = int(np.argmax(err > bound))
    assert 10 < k < free.n - 2 and k % 10 != 0  # off the grid of a check every 10 steps
    parts = build(resolve(overrides={**over, "divergence.max_error": bound}))
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                   parts.n, max_error=bound, compiled=compiled)
    assert res.status == "diverged" and res.steps == k
    assert res.diverged_at == pytest.approx(k * parts.plant.dt, abs=1e-15)
    # Every row up to the bad step is kept (the same bits as the free run); none after it.
    np.testing.assert_array_equal(res.log[: k + 1], log[: k + 1])
    assert np.isnan(res.log[k + 1:]).all()


def test_paper_summary_and_report_show_no_figure_for_a_diverged_run(tmp_path):
    out = tmp_path / "p"
    cfg = tmp_path / "base.toml"
    cfg.write_text('[trajectory]\nname = "circle"\nperiod = 360.0\n')
    assert main(["paper", "--duration", "0.5", "--trajectories", "circle", "--controllers",
                 "pd-afc", "--disturbances", "none,paper", "--jobs", "1", "--config", str(cfg),
                 "--out", str(out)]) == 0
    rows = {(r["controller"], r["disturbance"], r["plant"]): r
            for r in csv.DictReader((out / "summary.csv").open())}
    assert len(rows) == 4
    for (_, dist, plant), r in rows.items():
        if (dist, plant) == ("paper", "mujoco"):
            assert r["status"] == "diverged", r
            assert all(r[k] == "" for k in METRIC_KEYS if k not in FACTS), r
            assert r["collisions"] == "0"
            assert float(r["diverged_at"]) == pytest.approx(0.004)
        else:
            assert r["status"] == "ok", r
            assert all(math.isfinite(float(r[k])) for k in ("rms_pos", "max_pos", "effort_rms"))
    report = (out / "report.md").read_text()
    table = [ln for ln in report.splitlines() if ln.startswith("| circle | ")]
    assert len(table) == 4
    for ln in table:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        figures = cells[5:-1]  # rms x ... effort rms; collisions last
        if cells[2:4] == ["paper", "mujoco"]:
            assert cells[4] == "diverged at 0.004 s" and figures == ["—"] * 8, ln
            assert cells[-1] == "0"
        else:
            assert cells[4] == "ok" and "—" not in figures, ln
    # A claim never takes a diverged run's missing figure for a small error.
    mujoco = report.split("**mujoco plant**")[1].split("**analytic plant**")[0]
    claim = next(ln for ln in mujoco.splitlines() if "PD-AFC keeps errors at zero" in ln)
    assert "**does not hold**" in claim and "diverged at 0.004 s with the disturbance" in claim


def test_sweep_csv_leaves_a_diverged_runs_figures_empty(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("WMR_MJ_PROGRESS", "1")  # the per-run lines, as on a terminal
    out = tmp_path / "s"
    cfg = tmp_path / "base.toml"
    cfg.write_text('duration = 0.3\n[trajectory]\nperiod = 360.0\n')
    assert main(["sweep", "--config", str(cfg), "--param", "plant=mujoco,analytic", "--jobs",
                 "1", "--out", str(out)]) == 0
    r = capsys.readouterr()
    rows = {row["plant"]: row for row in csv.DictReader((out / "sweep.csv").open())}
    assert rows["mujoco"]["status"] == "diverged" and rows["analytic"]["status"] == "ok"
    assert all(rows["mujoco"][k] == "" for k in METRIC_KEYS if k not in FACTS)
    assert float(rows["analytic"]["rms_pos"]) > 0
    # The progress line of a diverged run gives no figure either.
    line = next(ln for ln in r.err.splitlines() if ln.startswith("[ 1/2] plant=mujoco"))
    assert "diverged at 0.004 s" in line and "rms_pos" not in line
    assert (out / "sweep.png").stat().st_size > 0


def test_an_interrupted_run_reports_no_figure(tmp_path, monkeypatch, capsys):
    from wmr_mj import runner

    class Interrupt(runner.Progress):  # Ctrl-C after the first chunk of steps
        def __call__(self, k: int, n: int) -> None:
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "Progress", Interrupt)
    out = tmp_path / "i"
    assert main(["run", "--plant", "analytic", "--duration", "10", *SLOW, "--no-rerun",
                 "--out", str(out)]) == 130
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "interrupted" and doc["diverged_at"] is None
    assert all(v is None for k, v in doc["metrics"].items() if k not in FACTS)
    assert "before_divergence" not in doc
    line = capsys.readouterr().out.strip()
    # Stopped after the first 4096-step chunk (where its last step ends: 4.095 or 4.096 s).
    assert re.fullmatch(r"circle-pd-afc-paper-analytic: interrupted at t=4\.09[56] s "
                        r"\(interrupted by a signal\) -> .*", line), line
    assert line.endswith(f" -> {out}")
    assert "rms_pos" not in line


def test_an_older_metrics_json_does_not_bring_figures_back():
    # A diverged run's file written before figures were withheld still had them.
    from wmr_mj.batch import summary_row

    sc = resolve(overrides={"duration": 1.0})
    doc = {"status": "diverged", "diverged_at": 0.01,
           "metrics": {k: 2.7e-17 for k in METRIC_KEYS} | {"collisions": 0}}
    row = summary_row(sc, doc)
    assert all(row[k] is None for k in METRIC_KEYS if k not in FACTS)
    assert row["collisions"] == 0


def test_a_run_that_writes_nothing_is_dated_and_explained_alike():
    r = run_scenario(resolve(overrides={"duration": 0.1, "controller.name": "pd",
                                        "trajectory.period": 360.0}), None, rerun=False,
                     progress=False)
    assert r["status"] == "diverged" and r["reason"].startswith("the disturbance reached")
    assert r["diverged_at"] == pytest.approx(_mujoco_time(r["reason"]), abs=1e-9)
    assert r["metrics"]["rms_pos"] is None and r["before_divergence"]["metrics"]["rms_pos"] > 0


@pytest.mark.parametrize("warning,index,words", [
    ("mjWARN_BADQACC", 6, "acceleration of the right drive wheel (joint wheel_right, DOF 6)"),
    ("mjWARN_BADQACC", 7, "acceleration of the left drive wheel (joint wheel_left, DOF 7)"),
    ("mjWARN_BADQVEL", 9, "velocity of the castor wheel (joint castor_roll, DOF 9)"),
    ("mjWARN_BADQVEL", 2, "velocity of the chassis along z (up) (joint root, DOF 2)"),
    ("mjWARN_BADQACC", 4, "acceleration of the chassis about y (pitch) (joint root, DOF 4)"),
    ("mjWARN_BADQPOS", 5, "position of the chassis' pose (joint root, qpos 5)"),
    ("mjWARN_BADQPOS", 9, "position of the castor's swivel (joint castor_swivel, qpos 9)"),
])
def test_mujoco_warnings_name_the_part_of_the_robot(warning, index, words):
    import mujoco

    from wmr_mj.plants.mujoco_plant import instability_reason

    model = build(resolve(overrides={"duration": 0.01})).plant.model
    reason = instability_reason(model, getattr(mujoco.mjtWarning, warning), index)
    assert reason.startswith(f"MuJoCo instability warning: a NaN, infinite or huge {words}")
