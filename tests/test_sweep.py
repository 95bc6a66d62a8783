"""`wmr-mj sweep`: the grid, its rows on every backend (in process, spawn pool, Dask), resume,
input refused before any run, a lost Dask worker, and the friction-limit study on a tiny grid.

Small on purpose: the analytic plant, 1 s runs of the paper's circle at the paper's speed.
"""

import csv
import json
import subprocess
import sys

import pytest
from conftest import kill_a_busy_dask_worker

from wmr_mj.cli import main
from wmr_mj.errors import InputError
from wmr_mj.model import friction_bound
from wmr_mj.params import robot_params
from wmr_mj.sweep import (
    FIXED_COLUMNS,
    Axis,
    parse_param,
    parse_range,
    parse_scalar,
    plan_grid,
    run_sweep,
)

GRID = ["--param", "controller.name=pd,pd-afc", "--param", "disturbance.amplitude=1,100"]


@pytest.fixture
def base(tmp_path):
    # One second of the paper's 360 s circle, on the ideal model; a little accelerometer noise so
    # that the seeds of --repeats make a difference.
    cfg = tmp_path / "base.toml"
    cfg.write_text('plant = "analytic"\nduration = 1.0\n[trajectory]\nname = "circle"\n'
                   'period = 360.0\n[sensors]\naccel_noise_std = 0.01\n')
    return cfg


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as c:
        yield c


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


# --- parsing -----------------------------------------------------------------------------------

def test_values_parse_like_toml_scalars_and_ranges():
    assert parse_scalar("1e4") == 10000.0 and parse_scalar("3") == 3
    assert parse_scalar("true") is True and parse_scalar("pd-afc") == "pd-afc"
    assert parse_scalar("[1, 2, 3]") == [1, 2, 3]
    assert parse_range("k", "0.1:1000:log:5") == [0.1, 1.0, 10.0, 100.0, 1000.0]
    assert parse_range("k", "0:1:lin:3") == [0.0, 0.5, 1.0]
    assert parse_range("k", "2:9:lin:1") == [2.0]
    assert parse_range("k", "a:b") is None
    ax = parse_param("controller.kp=[1,1,1],[2,2,2]")
    assert ax == Axis("controller.kp", ([1, 1, 1], [2, 2, 2]))
    assert parse_param("x=1,10:100:log:2").values == (1, 10.0, 100.0)


def test_repeats_get_consecutive_seeds(base):
    tasks = plan_grid([Axis("controller.name", ("pd",))], base, {"seed": 5}, repeats=3)
    assert [(t.repeat, t.seed) for t in tasks] == [(0, 5), (1, 6), (2, 7)]
    assert len({t.name for t in tasks}) == 3


# --- one row per combination, the same on every backend ---------------------------------------

def test_grid_rows_identical_on_every_backend(tmp_path, base, cluster):
    outs = {}
    for name, extra in (("jobs1", ["--jobs", "1"]), ("jobs2", ["--jobs", "2"]),
                        ("dask", ["--scheduler", cluster.scheduler_address])):
        out = tmp_path / name
        assert main(["sweep", "--config", str(base), *GRID, "--repeats", "2", "--out", str(out),
                     *extra]) == 0
        outs[name] = out
    rows = _rows(outs["jobs1"] / "sweep.csv")
    assert list(rows[0]) == ["controller.name", "disturbance.amplitude", *FIXED_COLUMNS]
    # the full grid, in order, repeats innermost, seed = base seed (0) + repeat
    assert [(r["controller.name"], r["disturbance.amplitude"], r["repeat"], r["seed"])
            for r in rows] == [(c, a, r, r) for c in ("pd", "pd-afc") for a in ("1", "100")
                               for r in ("0", "1")]
    assert all(r["status"] == "ok" and float(r["rms_pos"]) > 0 for r in rows)
    # the seeds matter (the AFC reads the noisy accelerometer), the amplitude matters
    assert rows[4]["rms_pos"] != rows[5]["rms_pos"]
    assert float(rows[2]["rms_pos"]) > float(rows[0]["rms_pos"])
    for r in rows:
        assert (outs["jobs1"] / r["run"] / "metrics.json").exists()
        assert not (outs["jobs1"] / r["run"] / "run.rrd").exists()  # --no-rerun by default
    # deterministic runs: every backend gives the very same rows, to the last digit
    assert _rows(outs["jobs2"] / "sweep.csv") == rows
    assert _rows(outs["dask"] / "sweep.csv") == rows
    for r in rows:  # the Dask workers' files came back to DIR
        assert (outs["dask"] / r["run"] / "timeseries.npz").exists()
    assert (outs["jobs1"] / "sweep.png").stat().st_size > 10_000


def test_lost_dask_worker_is_retried(tmp_path, base, cluster):
    from distributed import Client

    # Longer runs (about a second each), so that one is in flight when its worker is killed.
    tasks = plan_grid([Axis("controller.name", ("pd", "afc", "pd-afc")),
                       Axis("duration", (40.0,))], base, repeats=2)
    killed = []

    with Client(cluster) as client:
        def report(done, total, what, row):
            if row is not None:
                kill_a_busy_dask_worker(client, killed)

        rows = run_sweep(tasks, tmp_path / "dask", client=client, report=report)
    assert killed
    assert [r["status"] for r in rows] == ["ok"] * len(tasks)
    local = run_sweep(tasks, tmp_path / "local", jobs=1)
    assert [r["rms_pos"] for r in rows] == [r["rms_pos"] for r in local]


# --- resume -----------------------------------------------------------------------------------

def test_interrupted_sweep_completes_only_the_missing_runs(tmp_path, base, capsys):
    out = tmp_path / "s"
    args = ["sweep", "--config", str(base), *GRID, "--jobs", "1", "--out", str(out)]
    tasks = plan_grid([Axis("controller.name", ("pd", "pd-afc")),
                       Axis("disturbance.amplitude", (1, 100))], base)

    # Stopped after 2 of the 4 runs (as Ctrl-C would): their folders are complete.
    def stop(done, total, what, row):
        if done == 2 and row is not None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(tasks, out, jobs=1, report=stop)
    capsys.readouterr()
    assert main(args) == 0
    assert "2 already complete" in capsys.readouterr().err
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)

    # Lost outputs: only the runs without a complete metrics.json are done again.
    stamps = {r["run"]: (out / r["run"] / "metrics.json").stat().st_mtime_ns for r in rows}
    for r in rows[1:3]:
        (out / r["run"] / "metrics.json").unlink()
    assert main(args) == 0
    assert "2 already complete" in capsys.readouterr().err
    assert _rows(out / "sweep.csv") == rows
    for i, r in enumerate(rows):
        same = (out / r["run"] / "metrics.json").stat().st_mtime_ns == stamps[r["run"]]
        assert same == (i not in (1, 2))

    # A different scenario in the same folders is not taken for a finished run.
    other = tmp_path / "other.toml"
    other.write_text(base.read_text().replace("0.01", "0.02"))
    assert main(["sweep", "--config", str(other), *args[3:]]) == 0
    assert "0 already complete" in capsys.readouterr().err


# --- bad input: refused before any run ---------------------------------------------------------

@pytest.mark.parametrize("extra,needle", [
    (["--param", "disturbance.amplitud=1,2"], "did you mean 'amplitude'"),
    (["--param", "disturbance.amplitude=1,abc"], "disturbance.amplitude"),
    (["--param", "controller.name=pd,fuzzy"], "controller.name"),
    (["--param", "plant=7"], "plant"),
    (["--param", "robot.m=heavy"], "robot.m"),
    (["--param", "trajectory.radius=-1"], "trajectory.radius"),
    (["--param", "nonsense=1"], "nonsense"),
    (["--param", "disturbance.amplitude=0:10:log:3"], "lo:hi:log:N"),
    (["--param", "disturbance.amplitude=1:10:lin:x"], "lo:hi:lin:N"),
    (["--param", "disturbance.amplitude=1,1"], "distinct"),
    (["--param", "plant=mujoco", "--param", "plant=analytic"], "each key once"),
    (["--param", "=1"], "--param"),
    (["--metric", "speed"], "--metric"),
    ([], "at least one"),
])
def test_bad_sweep_input_is_refused_before_any_run(tmp_path, base, capsys, extra, needle):
    out = tmp_path / "s"
    param = [] if extra == [] or extra[0] == "--param" else ["--param", "seed=1"]
    assert main(["sweep", "--config", str(base), *param, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()  # no run folder, no sweep.csv


def test_bad_sweep_input_from_the_shell_is_one_line(tmp_path, base):
    out = tmp_path / "s"
    r = subprocess.run([sys.executable, "-m", "wmr_mj.cli", "sweep", "--config", str(base),
                        "--param", "disturbance.amplitude=1,2", "--param", "robot.m=-3",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "robot.m" in r.stderr
    assert not out.exists()


# --- the friction-limit study -----------------------------------------------------------------

def test_friction_limit_study_on_a_tiny_grid(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["sweep", "--study", "friction-limit", "--param", "disturbance.amplitude=1,1e3",
                 "--param", "controller.name=pd-afc", "--param", "duration=1",
                 "--jobs", "2", "--out", str(out)]) == 0
    rows = _rows(out / "sweep.csv")
    assert {(r["disturbance.amplitude"], r["plant"]) for r in rows} == {
        ("1", "analytic"), ("1", "mujoco"), ("1000.0", "analytic"), ("1000.0", "mujoco")}
    # 1 kN m throws the MuJoCo robot off the floor; the ideal model goes on.
    status = {(r["disturbance.amplitude"], r["plant"]): r["status"] for r in rows}
    assert status[("1000.0", "mujoco")] == "diverged" and status[("1", "mujoco")] == "ok"
    assert status[("1000.0", "analytic")] == "ok"
    md = (out / "study.md").read_text()
    bound = friction_bound(robot_params(None))
    assert f"**{bound:.3g} N m**" in md and "rms_pos > 0.1 m" in md
    line = next(ln for ln in md.splitlines()
                if ln.startswith("| controller.name=pd-afc, plant=mujoco |"))
    assert "| 1 | 1e+03 |" in line and f"{1000 / bound:.3g}" in line
    assert "## Where MuJoCo parts from the ideal model" in md
    assert "## Net wheel torque on MuJoCo" in md
    assert (out / "sweep.png").exists()
    # The diverged run has no figure in sweep.csv; the study's net torque "to the divergence"
    # is that of its rows before the bad step, filed apart in metrics.json.
    diverged = next(r for r in rows if (r["disturbance.amplitude"], r["plant"]) == (
        "1000.0", "mujoco"))
    assert diverged["rms_pos"] == "" and diverged["effort_rms"] == ""
    before = json.loads((out / diverged["run"] / "metrics.json").read_text())[
        "before_divergence"]["metrics"]
    net = next(ln for ln in md.split("## Net wheel torque on MuJoCo")[1].splitlines()
               if ln.startswith("| controller.name=pd-afc, plant=mujoco |"))
    assert (f"| 1e+03 | {before['net_torque_p99']:.3g} / {before['net_torque_max']:.3g} |"
            in net)


def test_plan_grid_raises_input_error_for_a_bad_csv_path(tmp_path):
    with pytest.raises(InputError, match="trajectory"):
        plan_grid([Axis("trajectory.name", (str(tmp_path / "missing.csv"),))])
