"""Bad input refused cleanly, interruption and divergence lose nothing, runs repeat exactly."""

import csv
import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import run_cli_in_process
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmr_mj.cli import main
from wmr_mj.errors import InputError
from wmr_mj.scenario import resolve
from wmr_mj.trajectories.csvfile import load_csv_reference
from wmr_mj.trajectories.spline import WaypointSpline

PY = [sys.executable, "-m", "wmr_mj.cli"]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_cli_in_process(args)


def _one_line_exit_2(r: subprocess.CompletedProcess, needle: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


# --- every class of bad input, through the command line ------------------------------------------

@pytest.mark.parametrize("toml,needle", [
    ('duration = "long"\n', "duration"),
    ("controller = 3\n", "controller"),
    ("[disturbance]\namplitdue = 3\n", "did you mean 'amplitude'"),
    ("[robot]\nm = -1.0\n", "robot.m"),
    ("[robot]\nI = 1.0\n", "robot.I"),
    ("[controller.inertia]\nout_range = [0.5, 0.1]\n", "controller.inertia.out_range"),
    ("[controller]\nkp = [1, 2]\n", "controller.kp"),
    ("plant = 'gazebo'\n", "plant"),
    ("seed = 1.5\n", "seed"),
    ("dt = 0.0\n", "dt"),
    ("duration = 1.0\ndt = 2.0\n", "dt"),
    ("[trajectory]\nname = 'circle'\nradius = -2\n", "trajectory.radius"),
    ("[sensors]\naccel_noise_std = -1\n", "sensors.accel_noise_std"),
    ("this is not toml\n", "--config"),
])
def test_bad_config_files(tmp_path, toml, needle):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    _one_line_exit_2(_cli("run", "--config", str(cfg), "--out", str(tmp_path / "o")), needle)
    assert not (tmp_path / "o").exists()  # refused before any work started


@pytest.mark.parametrize("text,needle", [
    ("a,b\n1,2\n", "trajectory"),
    ("x,y\n0,0\n1,oops\n2,0\n", "trajectory"),
    ("x,y\n0,0\n1,nan\n2,0\n3,1\n", "trajectory"),
    ("x,y\n0,0\n1,1\n", "trajectory"),
    ("t,x,y\n0,0,0\n1,1,0\n1,2,0\n3,3,0\n", "trajectory"),
])
def test_bad_trajectory_csv(tmp_path, text, needle):
    f = tmp_path / "path.csv"
    f.write_text(text)
    _one_line_exit_2(_cli("run", "--trajectory", str(f), "--duration", "1"), needle)


def test_missing_files_and_blocked_output(tmp_path):
    _one_line_exit_2(_cli("run", "--trajectory", str(tmp_path / "none.csv")), "trajectory")
    _one_line_exit_2(_cli("validate", "--profile", str(tmp_path / "none.csv")), "profile")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _one_line_exit_2(_cli("run", "--duration", "1", "--out", str(blocker / "sub")), "--out")
    _one_line_exit_2(_cli("run", "--duration", "1", "--out", str(blocker)), "--out")
    _one_line_exit_2(_cli("paper", "--jobs", "0"), "--jobs")
    _one_line_exit_2(_cli("paper", "--plants", "gazebo"), "--plants")
    _one_line_exit_2(_cli("replay", str(tmp_path / "nothing.rrd")), "FILE")


# --- divergence: valid strict JSON, the matrix goes on ------------------------------------------

def _strict(text: str):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_diverged_run_writes_strict_json_and_keeps_its_log(tmp_path):
    out = tmp_path / "d"
    # The paper's disturbance on MuJoCo throws the robot within milliseconds.
    assert main(["run", "--duration", "1", "--set", "trajectory.period=360", "--no-rerun",
                 "--out", str(out)]) == 0
    doc = _strict((out / "metrics.json").read_text())
    assert doc["status"] == "diverged" and 0 < doc["diverged_at"] < 1.0
    assert "MuJoCo" in doc["reason"]
    ts = np.load(out / "timeseries.npz")
    good = np.isfinite(ts["p"]).all(axis=1)
    assert good[0] and not good[-1]  # kept up to the divergence, NaN after
    assert main(["run", "--duration", "1", "--set", "trajectory.period=360", "--no-rerun",
                 "--out", str(out), "--strict"]) == 1


# --- interruption ---------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_stops_fast_and_claims_nothing(tmp_path, sig):
    out = tmp_path / "i"
    # MuJoCo, 2000 s: about 17 s of the compiled loop on an idle machine, so that 6 s falls
    # inside it.
    proc = subprocess.Popen([*PY, "run", "--plant", "mujoco", "--duration", "2000",
                             "--disturbance", "none", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6.0)  # past start-up, inside the loop
    assert proc.poll() is None
    t0 = time.perf_counter()
    proc.send_signal(sig)
    proc.wait(timeout=30)
    elapsed = time.perf_counter() - t0
    print(f"stopped {elapsed:.2f} s after the signal")
    assert elapsed < 5.0  # "within a second" on an idle machine; CI machines are shared
    assert proc.returncode != 0
    metrics = out / "metrics.json"
    if metrics.exists():
        assert _strict(metrics.read_text())["status"] == "interrupted"
    assert not list(out.glob(".*tmp*"))  # no temporary file left behind


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_stop_whose_interrupt_a_finalizer_swallowed_still_stops_the_run():
    """SIGTERM's KeyboardInterrupt raised inside a finalizer is printed and lost (Python's
    rule); the handler's record still stops the loop at its next chunk, as an interrupted run."""
    import gc
    import weakref

    from wmr_mj import interrupt
    from wmr_mj.runner import run_scenario

    class Held:
        pass

    sc = resolve({"plant": "analytic", "duration": 2.0, "disturbance": {"name": "none"}})
    with interrupt.handling():
        held = Held()
        weakref.finalize(held, interrupt.handler, signal.SIGTERM, None)
        del held
        gc.collect()  # the handler runs in the finalizer: its KeyboardInterrupt goes nowhere
        assert interrupt.asked()
        result = run_scenario(sc, None, rerun=False)
    assert result["status"] == "interrupted"
    assert not interrupt.asked()  # the record ends with the block that handled signals
    assert run_scenario(sc, None, rerun=False)["status"] == "ok"


def test_interrupted_paper_resumes_only_what_is_missing(tmp_path):
    out = tmp_path / "p"
    cfg = tmp_path / "base.toml"
    cfg.write_text('[trajectory]\nname = "circle"\nperiod = 360.0\n')
    # MuJoCo: 1000 s of the analytic plant's compiled loop take about a second, which may end
    # before the signal.
    args = ["paper", "--config", str(cfg), "--trajectories", "circle", "--controllers", "pd",
            "--disturbances", "none", "--plants", "mujoco", "--out", str(out)]
    # First a complete short matrix, then a longer one (a different scenario) interrupted.
    assert main([*args, "--duration", "1", "--jobs", "1"]) == 0
    proc = subprocess.Popen([*PY, *args, "--duration", "1000", "--jobs", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run_dir = out / "circle-pd-none-mujoco"
    # Signal once the long run has begun (it first removes the short run's metrics.json): a
    # fixed sleep would race a run that takes only seconds on an idle machine.
    deadline = time.monotonic() + 60.0
    while (run_dir / "metrics.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    assert proc.returncode != 0
    m = run_dir / "metrics.json"
    # The 1 s run's report was removed when the 1000 s run began: nothing vouches for new files.
    assert not m.exists() or _strict(m.read_text())["status"] == "interrupted"
    summary = list(csv.DictReader((out / "summary.csv").open()))
    assert summary[0]["status"] == "ok"  # the summary of the finished matrix is intact


# --- determinism ----------------------------------------------------------------------------------

def test_serial_and_parallel_give_identical_rows(tmp_path, start_method):
    cfg = tmp_path / "base.toml"
    cfg.write_text('[trajectory]\nname = "circle"\nperiod = 360.0\n[sensors]\n'
                   'accel_noise_std = 0.1\ntorque_noise_std = 0.01\n')
    base = ["paper", "--config", str(cfg), "--duration", "1", "--trajectories", "circle",
            "--controllers", "pd-afc", "--disturbances", "none"]
    assert main([*base, "--jobs", "1", "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--jobs", "2", "--out", str(tmp_path / "b")]) == 0
    a = (tmp_path / "a" / "summary.csv").read_text()
    b = (tmp_path / "b" / "summary.csv").read_text()
    assert a == b


def test_provenance_is_recorded(tmp_path):
    assert main(["run", "--plant", "analytic", "--duration", "0.1", "--no-rerun", "--seed", "5",
                 "--out", str(tmp_path)]) == 0
    prov = _strict((tmp_path / "metrics.json").read_text())["provenance"]
    assert prov["seed"] == 5
    for key in ("wmr_mj", "mujoco", "numpy", "scikit-fuzzy", "git_commit"):
        assert key in prov
    assert prov["mujoco"] and prov["numpy"] and prov["scikit-fuzzy"]


# --- property-based: the loaders never fail any other way -----------------------------------------

_KEYS = ["plant", "duration", "dt", "seed", "trajectory.name", "trajectory.radius",
         "trajectory.period", "controller.name", "controller.form", "controller.kp",
         "controller.feedforward", "controller.inertia.kind", "controller.inertia.out_range",
         "controller.inertia.scale", "disturbance.name", "disturbance.amplitude",
         "sensors.accel_noise_std", "robot.m", "robot.b", "robot.I", "divergence.max_error",
         "nonsense", "controller.kpp", "robot.mass"]
_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["circle", "leaf", "pd", "afc", "pd-afc", "mujoco", "analytic", "none",
                     "paper", "fuzzy", "constant", "velocity", "", "x.csv"]),
    st.lists(st.floats(-5, 5), max_size=4), st.dictionaries(st.text(max_size=4), st.integers()))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(_KEYS), _VALUES, max_size=4))
def test_config_loader_loads_or_refuses_cleanly(overrides):
    try:
        sc = resolve(overrides=overrides)
    except InputError as e:
        assert "\n" not in str(e)
        return
    assert sc["duration"] > 0 and sc["dt"] > 0 and sc["dt"] <= sc["duration"]
    assert math.isfinite(sc["duration"])


_POINTS = st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=0,
                   max_size=12)


@settings(max_examples=150, deadline=None)
@given(_POINTS, st.floats(0.1, 1e3), st.sampled_from([None, True, False]))
def test_waypoint_fitter_fits_or_refuses_cleanly(points, duration, closed):
    try:
        ref = WaypointSpline(np.array(points, dtype=float).reshape(-1, 2), duration, closed=closed)
    except InputError:
        return
    table = ref.tabulate(np.linspace(0, 2 * duration, 50))
    assert np.isfinite(table).all()


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(alphabet="xyt,0123456789.-e\nna ", max_size=80))
def test_csv_loader_loads_or_refuses_cleanly(tmp_path, text):
    f = tmp_path / "p.csv"
    f.write_text(text)
    try:
        ref = load_csv_reference(str(f))
    except InputError as e:
        assert "\n" not in str(e)
        return
    assert np.isfinite(ref.tabulate(np.linspace(0, 2 * ref.period, 20))).all()



def test_error_beyond_the_bound_ends_the_run_as_diverged():
    from wmr_mj.runner import run_scenario

    sc = resolve(overrides={"plant": "analytic", "controller.name": "pd", "duration": 5.0,
                            "trajectory.period": 360.0, "divergence.max_error": 10.0})
    r = run_scenario(sc, None, rerun=False, progress=False)
    assert r["status"] == "diverged" and "max_error" in r["reason"]
    assert 0 < r["diverged_at"] < 5.0
    # No figure for the run; its rows before the bad step, filed apart, all passed the bound
    # (checked every step, per axis).
    assert r["metrics"]["max_pos"] is None
    before = r["before_divergence"]
    assert before["span_s"] == pytest.approx([0.0, r["diverged_at"]])
    assert 5.0 < before["metrics"]["max_pos"] <= 10.0 * math.sqrt(2)
