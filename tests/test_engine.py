"""The one executor of `paper` and `sweep` (wmr_mj/engine.py): the error policy, a dead pool
worker, a Dask cluster started with `dask scheduler` / `dask worker` on 127.0.0.1 (the paper's
rows identical to the local pool's; a killed worker's runs redone), big grids refused within
seconds, the progress line, and the newer scenario keys as sweep axes.

Small on purpose: the analytic plant, runs of a fraction of a second.
"""

import csv
import io
import json
import os
import signal
import tempfile
from pathlib import Path

import pytest
from conftest import kill_a_busy_dask_worker

import wmr_mj
from wmr_mj import interrupt
from wmr_mj.batch import paper_matrix, run_batch
from wmr_mj.cli import main
from wmr_mj.engine import Dask, Job, Pool, Serial, Stats, execute
from wmr_mj.outputs.completeness import check_run
from wmr_mj.progress import Progress
from wmr_mj.registry import CONTROLLERS
from wmr_mj.scenario import label, resolve

CALM = {"plant": "analytic", "duration": 0.3, "trajectory.period": 360.0,
        "disturbance.name": "none"}


class Faulty:
    """A controller that fails on purpose: raises, or kills its own process (once, or always)."""

    def __init__(self, mode: str, marker: str) -> None:
        self.name, self.mode, self.marker = "faulty", mode, marker

    def reset(self) -> None:
        pass

    def step(self, o, ref):
        if self.mode == "raise":
            raise RuntimeError("broken on purpose\nsecond line")
        if self.mode == "kill" or (self.mode == "kill-once" and not Path(self.marker).exists()):
            Path(self.marker).write_text("killed")
            os.kill(os.getpid(), signal.SIGKILL)  # as the OOM killer would
        return 0.0, 0.0


def make_faulty(*, params, dt, mode: str = "raise", marker: str = ""):
    return Faulty(mode, marker)


@pytest.fixture
def faulty():
    wmr_mj.register_controller("faulty", make_faulty)
    yield
    CONTROLLERS.unregister("faulty")


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


# --- the error policy -------------------------------------------------------------------------

def test_a_failing_run_is_an_error_row_and_the_batch_goes_on(tmp_path, faulty, capsys):
    out = tmp_path / "s"
    cfg = tmp_path / "base.toml"
    cfg.write_text('plant = "analytic"\nduration = 0.3\n[trajectory]\nperiod = 360.0\n'
                   '[disturbance]\nname = "none"\n')
    assert main(["sweep", "--config", str(cfg), "--param", "controller.name=pd,faulty,afc",
                 "--jobs", "1", "--out", str(out)]) == 1  # some failed: exit status 1
    err = capsys.readouterr().err
    rows = _rows(out / "sweep.csv")
    assert [r["status"] for r in rows] == ["ok", "error", "ok"]
    assert rows[1]["rms_pos"] == ""
    line = next(ln for ln in err.splitlines() if "controller.name=faulty" in ln)
    assert "RuntimeError: broken on purpose second line" in line  # one line
    # Not taken for a finished run: the next invocation tries it again, and only it.
    assert main(["sweep", "--config", str(cfg), "--param", "controller.name=pd,faulty,afc",
                 "--jobs", "1", "--out", str(out)]) == 1
    assert "2 already complete" in capsys.readouterr().err


def test_paper_reports_a_failed_run_as_a_row(tmp_path, faulty, capsys):
    out = tmp_path / "p"
    assert main(["paper", "--duration", "0.3", "--trajectories", "circle", "--controllers",
                 "pd,faulty", "--disturbances", "none", "--plants", "analytic", "--readings",
                 "none", "--jobs", "1", "--out", str(out)]) == 1
    rows = {r["controller"]: r for r in _rows(out / "summary.csv")}
    assert rows["pd"]["status"] == "ok" and rows["faulty"]["status"] == "error"
    assert "| error |" in (out / "report.md").read_text()
    assert "broken on purpose" in capsys.readouterr().err


def test_a_dead_pool_worker_is_replaced_and_its_runs_redone(tmp_path, faulty, capsys,
                                                          start_method):
    def sc(mode, marker=""):
        return resolve(overrides={**CALM, "controller.name": "faulty",
                                  "controller.mode": mode, "controller.marker": marker})

    once = sc("kill-once", str(tmp_path / "once"))
    always = sc("kill", str(tmp_path / "always"))
    pd = resolve(overrides={**CALM, "controller.name": "pd"})
    jobs = [Job("once", once), Job("always", always), Job("pd", pd)]
    stats = Stats()
    docs = execute(jobs, tmp_path / "out", Pool(2), rerun=False, stats=stats)
    assert (tmp_path / "once").exists()  # it did kill its worker the first time
    assert [d["status"] for d in docs] == ["ok", "error", "ok"]
    assert "its worker process died each of the 2 times it ran alone" in docs[1]["reason"]
    assert "each in a worker of its own" in capsys.readouterr().err
    for name in ("once", "pd"):
        assert check_run(tmp_path / "out" / name, dict(jobs[0 if name == "once" else 2].scenario),
                         rerun=False).doc is not None
    assert check_run(tmp_path / "out" / "always", always, rerun=False).doc is None


def test_a_stop_while_a_lost_run_gets_its_own_worker_stops_that_worker(tmp_path, faulty,
                                                                        monkeypatch,
                                                                        start_method):
    # The stop comes as the first lost run is handed to a new one-worker pool, held back until
    # the hand-over is done (pool.held_while_forking): that pool, in no list of the engine's
    # yet, is stopped too, and no worker outlives the batch.
    import contextlib
    import multiprocessing as mp

    import wmr_mj.pool

    real, uses = wmr_mj.pool.held_while_forking, []

    @contextlib.contextmanager
    def held(method):
        with real(method):
            yield
            uses.append(method)
            if len(uses) == 2:  # the pool's, then the first lost run's own
                os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(wmr_mj.pool, "held_while_forking", held)
    once = resolve(overrides={**CALM, "controller.name": "faulty", "controller.mode": "kill-once",
                              "controller.marker": str(tmp_path / "once")})
    long = resolve(overrides={**CALM, "duration": 3000.0})
    jobs = [Job("once", once), Job("long", long)]
    before = set(mp.active_children())  # an earlier test's spawned workers may still be ending
    with interrupt.handling(), pytest.raises(KeyboardInterrupt):
        execute(jobs, tmp_path / "out", Pool(2), rerun=False)
    assert len(uses) == 2 and not set(mp.active_children()) - before


def _pd_factory_in(folder: Path, monkeypatch):
    """A PD factory from a module of its own in `folder`, importable in this process only (its
    folder on this process's sys.path): what a plugin not installed on the workers is."""
    import importlib

    name = f"factory_{folder.parent.name.replace('-', '_')}"
    folder.mkdir()
    (folder / f"{name}.py").write_text("from wmr_mj.controllers.tracking import PD\n"
                                       "def make(*, params, dt):\n"
                                       "    return PD(params=params, dt=dt)\n")
    monkeypatch.syspath_prepend(str(folder))
    return importlib.import_module(name).make


def test_input_and_output_errors_cross_a_process_boundary_intact():
    # Pickled as a pool worker's or a Dask worker's reply carries them.
    import pickle

    from wmr_mj.errors import InputError, OutputError

    for e in (InputError("controller.kp", [1, 2], "a number"),
              OutputError("/x/metrics.json", "No space left on device (ENOSPC)")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and vars(back) == vars(e)


def test_a_controller_a_pool_worker_cannot_load_is_an_error_row(tmp_path, monkeypatch):
    # Importable here when registered, gone before the pool's workers start: spawned workers
    # cannot unpickle its factory (forked ones inherit it). Its run is a row saying so; the
    # other run goes on.
    import shutil

    monkeypatch.setattr("wmr_mj.pool.start_method", lambda: "spawn")

    wmr_mj.register_controller("gone-later", _pd_factory_in(tmp_path / "mod", monkeypatch))
    shutil.rmtree(tmp_path / "mod")
    try:
        runs = [resolve(None, {**CALM, "controller.name": n}) for n in ("pd", "gone-later")]
        rows = run_batch(runs, tmp_path / "pool", backend=Pool(2))
    finally:
        CONTROLLERS.unregister("gone-later")
    assert [r["status"] for r in rows] == ["ok", "error"]
    assert "controller.name 'gone-later'" in rows[1]["reason"]
    assert "does not load in this worker" in rows[1]["reason"]


def test_longest_first_on_every_backend(tmp_path):
    runs = [resolve(overrides={**CALM, "duration": d}) for d in (0.1, 0.3, 0.2)]
    stats = Stats()
    execute([Job(f"d{sc['duration']}", sc) for sc in runs], tmp_path, Serial(), rerun=False,
            stats=stats)
    assert [s[0] for s in stats.spans] == ["d0.3", "d0.2", "d0.1"]


# --- Dask: `dask scheduler` and `dask worker` on 127.0.0.1 -----------------------------------

@pytest.fixture(scope="module")
def dask_cli():
    """A scheduler and two single-threaded workers, started as a user would (docs/scale.md)."""
    pytest.importorskip("distributed")
    from wmr_mj.dask_cluster import local_cluster

    with local_cluster(2) as address:
        yield address


PAPER_SUBSET = ["paper", "--duration", "0.5", "--trajectories", "circle", "--controllers",
                "pd,pd-afc", "--disturbances", "none,feasible", "--plants", "analytic",
                "--readings", "none"]
# Columns that depend on the run alone (not on where or when it ran).
DETERMINISTIC = ("trajectory", "controller", "disturbance", "plant", "status", "rms_x", "rms_y",
                 "rms_pos", "max_pos", "effort_rms", "disturbance_estimate_rms", "diverged_at")


def test_paper_on_a_dask_cluster_gives_the_local_pools_rows(tmp_path, dask_cli):
    assert main([*PAPER_SUBSET, "--jobs", "2", "--out", str(tmp_path / "local")]) == 0
    assert main([*PAPER_SUBSET, "--scheduler", dask_cli, "--out", str(tmp_path / "dask")]) == 0
    local, remote = (_rows(tmp_path / n / "summary.csv") for n in ("local", "dask"))
    assert len(local) == 4 and all(r["status"] == "ok" for r in local)
    assert [{k: r[k] for k in DETERMINISTIC} for r in remote] == [
        {k: r[k] for k in DETERMINISTIC} for r in local]
    assert (tmp_path / "dask" / "paper.rrd").stat().st_size > 0
    for sc in paper_matrix(0.5, ("circle",), ("pd",), ("none",), ("analytic",)):
        assert (tmp_path / "dask" / label(sc) / "run.rrd").exists()  # the files came back


def test_a_killed_dask_worker_has_its_runs_redone_and_nothing_half_written(tmp_path, dask_cli):
    from distributed import Client

    # Runs of about a second, so that one is in flight when its worker is killed.
    runs = paper_matrix(30.0, ("circle",), ("pd", "afc", "pd-afc"), ("none",), ("analytic",))
    scratch = set(Path(tempfile.gettempdir()).glob("wmr-run-*"))
    killed = []
    with Client(dask_cli, timeout=30) as client:
        def report(done, total, what, row):
            if row is not None:
                kill_a_busy_dask_worker(client, killed)
            # Whatever has been written by now is whole: every folder there passes the check.
            for sc in runs:
                d = tmp_path / "dask" / label(sc)
                if (d / "metrics.json").exists():
                    assert check_run(d, sc).doc is not None

        rows = run_batch(runs, tmp_path / "dask", report=report, backend=Dask(client))
        client.wait_for_workers(2, timeout=90)  # the nanny's fresh worker, for the next test
    assert killed
    assert [r["status"] for r in rows] == ["ok"] * len(runs)
    local = run_batch(runs, tmp_path / "local", jobs=1)
    assert [r["rms_pos"] for r in rows] == [r["rms_pos"] for r in local]
    assert not [p for p in (tmp_path / "dask").rglob("*") if ".tmp" in p.name]
    # The killed worker's run folder was in its Dask directory, not left in the system's.
    assert set(Path(tempfile.gettempdir()).glob("wmr-run-*")) <= scratch


def test_a_controller_the_workers_cannot_load_is_an_error_row_not_the_batchs_end(
        tmp_path, dask_cli, monkeypatch):
    # Registered in this process from a module that only this process can import: the workers
    # cannot unpickle its factory. Its runs are rows saying so; the other runs go on.
    from distributed import Client

    wmr_mj.register_controller("only-here", _pd_factory_in(tmp_path / "mod", monkeypatch))
    try:
        runs = [resolve(None, {**CALM, "controller.name": name}) for name in ("pd", "only-here")]
        with Client(dask_cli, timeout=30) as client:
            rows = run_batch(runs, tmp_path / "dask", backend=Dask(client))
    finally:
        CONTROLLERS.unregister("only-here")
    assert [r["status"] for r in rows] == ["ok", "error"]
    doc = json.loads((tmp_path / "dask" / label(runs[0]) / "metrics.json").read_text())
    assert doc["status"] == "ok"
    reason = rows[1]["reason"] if "reason" in rows[1] else ""
    assert "controller.name 'only-here'" in reason, rows[1]
    assert "does not load in this worker" in reason and "on its Dask worker" in reason
    assert "ModuleNotFoundError" in reason and "\n" not in reason


# --- big grids --------------------------------------------------------------------------------

@pytest.mark.parametrize("params,count", [
    (["disturbance.amplitude=1:2:lin:1000", "robot.m=1:2:lin:1000"], "1000000 runs"),
    (["disturbance.amplitude=1:2:lin:1000000"], "1000000 values"),
])
def test_a_million_run_grid_is_refused_within_seconds(tmp_path, capsys, monkeypatch, params,
                                                      count):
    # Within seconds because nothing of its size is made: no long value list, no grid of
    # scenarios (bench/ holds the times; here, that the work is never started).
    import wmr_mj.sweep
    import wmr_mj.sweep.grid as grid

    expand = grid._expand_range
    sizes = []
    monkeypatch.setattr(grid, "_expand_range",
                        lambda *spec: sizes.append(spec[-1]) or expand(*spec))

    def never(*a, **k):
        raise AssertionError("the grid was planned")

    monkeypatch.setattr(wmr_mj.sweep, "plan_grid", never)
    args = [x for p in params for x in ("--param", p)]
    assert main(["sweep", *args, "--out", str(tmp_path / "s")]) == 2
    assert all(n <= 1000 for n in sizes), sizes
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and count in err[0] and "--max-runs" in err[0]
    assert not (tmp_path / "s").exists()


def test_paper_counts_its_runs_before_resolving_them(tmp_path, capsys):
    assert main(["paper", "--max-runs", "10", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "paper: got '" in err[0] and "at most 10 runs" in err[0]
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("axes", [
    {},  # the quick matrix with every reading
    {"trajectories": "circle", "controllers": "pd-afc", "disturbances": "paper",
     "plants": "analytic,mujoco"},
    {"plants": "analytic", "readings": "none"},
], ids=["quick", "one-cell-both-plants", "analytic-no-readings"])
def test_paper_counts_exactly_the_runs_it_would_make(tmp_path, capsys, axes):
    from wmr_mj import batch
    from wmr_mj import readings as rd

    # What the command would make: its matrix and its readings, resolved.
    scenarios = batch.paper_matrix(60.0, *(axes[k].split(",") if k in axes else None
                                           for k in ("trajectories", "controllers",
                                                     "disturbances")),
                                   plants=axes.get("plants", ",".join(batch.PLANTS)).split(","))
    names = [] if axes.get("readings") == "none" else list(rd.NAMES)
    trajectories = sorted({sc["trajectory"]["name"] for sc in scenarios})
    made = len(scenarios) + len(rd.readings_matrix(60.0, trajectories, names,
                                                   sorted({sc["plant"] for sc in scenarios})))
    flags = [f for k, v in axes.items() for f in (f"--{k}", v)]
    # One short of it is refused, naming the count the command would run.
    assert main(["paper", "--quick", *flags, "--max-runs", str(made - 1),
                 "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"wmr-mj: paper: got '{made} runs'; allowed: at most {made - 1} runs "
                   "(--max-runs N allows more)"]


# --- progress ---------------------------------------------------------------------------------

def test_progress_shows_done_total_and_an_eta_on_a_terminal_only():
    doc = {"status": "ok", "metrics": {"rms_pos": 0.0123}}
    for tty in (True, False):
        buf = io.StringIO()
        p = Progress(buf, costs={"a": 3.0, "b": 1.0}, tty=tty)
        p(0, 2, "0 already complete", None)
        p.plan(["a", "b"])
        p(1, 2, "a", doc)
        p(2, 2, "b", doc)
        lines = buf.getvalue().splitlines()
        if tty:
            assert lines[1].startswith("[ 1/2] a: ok, rms_pos=0.0123 m") and "ETA" in lines[1]
            assert lines[2].startswith("[ 2/2] b: ok") and "ETA" not in lines[2]
        else:
            assert lines == ["[ 0/2] 0 already complete"]  # quiet in a pipe


# --- the newer keys sweep like any other -------------------------------------------------------

def test_a_kind_axis_drops_the_options_of_the_base_kind_it_does_not_take(tmp_path, capsys):
    # As docs/sweep.md says: the constant estimator's value in the file, the kinds on the axis.
    cfg = tmp_path / "base.toml"
    cfg.write_text('plant = "analytic"\nduration = 0.2\n[trajectory]\nperiod = 360.0\n'
                   '[controller]\nname = "pd-afc"\n[controller.inertia]\nkind = "constant"\n'
                   'value = 0.2\n')
    out = tmp_path / "s"
    assert main(["sweep", "--config", str(cfg), "--param",
                 "controller.inertia.kind=fuzzy,constant,model", "--jobs", "1",
                 "--out", str(out)]) == 0, capsys.readouterr().err
    tables = [json.loads((out / r["run"] / "metrics.json").read_text())["scenario"][
        "controller"]["inertia"] for r in _rows(out / "sweep.csv")]
    assert [t["kind"] for t in tables] == ["fuzzy", "constant", "model"]
    assert [t.get("value") for t in tables] == [None, 0.2, None]


@pytest.mark.parametrize("param", [
    "controller.afc_loop=sampled,algebraic",
    "controller.inertia.kind=fuzzy,model",
    # A kind with a key of its own (constant: value) is swept as a whole table.
    'controller.inertia={kind="fuzzy"},{kind="constant",value=0.2},{kind="model"}',
    "disturbance.mode=both,common,differential",
    "disturbance.name=none,paper,feasible",
    "controller.name=pd-afc,smc,dob",
])
def test_newer_keys_are_sweep_axes(tmp_path, param, capsys):
    cfg = tmp_path / "base.toml"
    cfg.write_text('plant = "analytic"\nduration = 0.2\n[trajectory]\nperiod = 360.0\n'
                   '[controller]\nname = "pd-afc"\n')
    if param.startswith("controller.name"):
        cfg.write_text(cfg.read_text().replace('[controller]\nname = "pd-afc"\n', ""))
    out = tmp_path / "s"
    assert main(["sweep", "--config", str(cfg), "--param", param, "--jobs", "1",
                 "--out", str(out)]) == 0, capsys.readouterr().err
    key, _, values = param.partition("=")
    rows = _rows(out / "sweep.csv")
    assert all(r["status"] == "ok" for r in rows)
    if "{" in values:
        kinds = [json.loads((out / r["run"] / "metrics.json").read_text())["scenario"][
            "controller"]["inertia"]["kind"] for r in rows]
        assert kinds == ["fuzzy", "constant", "model"]
        return
    assert [r[key] for r in rows] == values.split(",")
    for r in rows:
        sc = json.loads((out / r["run"] / "metrics.json").read_text())["scenario"]
        node = sc
        for part in key.split("."):
            node = node[part]
        assert node == r[key]
    # Each value made a run of its own.
    assert len({r["rms_pos"] for r in rows}) == len(rows)
