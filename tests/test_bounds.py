"""Bounds on input (wmr_mj.errors, README "Bounds"): every hostile input is refused through the
command line in one line, exit 2, before any work starts; the waypoint spline's memory is linear
and small; validate never reports a deviation past a non-finite pose."""

import math
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from wmr_mj.cli import RRD_MAGIC, main
from wmr_mj.errors import MAX_RUNS, MAX_WAYPOINTS
from wmr_mj.sweep import parse_param
from wmr_mj.trajectories.spline import WaypointSpline, _clamped_spline, _periodic_spline

PY = [sys.executable, "-m", "wmr_mj.cli"]
SHORT = ["--plant", "analytic", "--duration", "0.1", "--no-rerun"]


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*PY, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def _files(d: Path) -> dict[str, bytes | str]:
    """The hostile files the cases below name, written into d."""
    big = "x,y\n" + "".join(f"{0.05 * i:.3f},{math.sin(0.01 * i):.6f}\n"
                            for i in range(MAX_WAYPOINTS + 1))
    out = {
        "binary.csv": bytes(range(256)) * 4,
        "binary.toml": b"\xff\xfe\x00[robot]\x9d\n",
        "nul.csv": b"x,y\n0,0\x00\n1,1\n2,0\n",
        "huge.csv": "x,y\n0,0\n1e154,0\n2e154,1e154\n0,1e154\n",
        "far.csv": "x,y\n0,0\n1,0\n2,1\n2000001,1\n",
        "long.csv": big,
        "torque.csv": "t,tau_r,tau_l\n0,1,1\n1,1e308,1e308\n2,1,1\n",
        "odd.csv": "t,tau_r,tau_l\n0,1,1\n1,1,1\n2.0005,1,1\n",
        "text.rrd": "not a recording\n",
    }
    for name, data in out.items():
        (d / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    (d / "taken" / "metrics.json").mkdir(parents=True)
    (d / "taken" / "sweep.csv").mkdir()
    return out


HOSTILE = [
    # scenario numbers: magnitude, tiny values that divide, step counts, seeds, Nyquist
    (["run", *SHORT, "--set", "dt=1e-300", "--set", "duration=1e-300"], "dt: got 1e-300"),
    (["run", *SHORT, "--set", "robot.b=1e-300"], "robot.b: got 1e-300"),
    (["run", *SHORT, "--set", "..=1"], "--set: got '..=1'"),
    (["paper", "--jobs", "100000", "--plants", "analytic"], "--jobs: got '100000'"),
    (["sweep", "--param", "controller.kp=0.1,0.2", "--jobs", "257"], "--jobs: got '257'"),
    (["sweep", "--param", "controller.kp=0.1,0.2", "--scheduler", "tcp://127.0.0.1:9",
      "--scheduler-timeout", "1e9"], "--scheduler-timeout: got '1e9'"),
    # an unset $ADDRESS: refused, not run on this machine
    (["sweep", "--param", "plant=analytic", "--scheduler", ""], "--scheduler: got ''"),
    (["paper", "--plants", "analytic", "--scheduler", ""], "--scheduler: got ''"),
    (["run", *SHORT, "--set", "disturbance.frequency=-1e308"], "Nyquist"),
    (["run", *SHORT, "--set", "disturbance.frequency=3142"], "disturbance.frequency"),
    (["run", *SHORT, "--set", "disturbance.amplitude=1e7"], "disturbance.amplitude"),
    (["run", *SHORT, "--set", "controller.kp=[1, 1, 1e9]"], "controller.kp"),
    (["run", *SHORT, "--set", "trajectory.radius=1e-300"], "trajectory.radius"),
    (["run", *SHORT, "--set", "trajectory.center=[1e7, 0]"], "trajectory.center"),
    (["run", *SHORT, "--set", "trajectory.period=1e-300"], "trajectory.period"),
    (["run", *SHORT, "--set", "controller.accel_filter_hz=1e-300"], "accel_filter_hz"),
    (["run", *SHORT, "--set", "controller.inertia.mf.phi.M=['trimf', [-1, 0, 1e300]]"],
     "controller.inertia.mf.phi.M"),
    (["run", *SHORT, "--set", "divergence.max_error=1e13"], "divergence.max_error"),
    (["run", *SHORT, "--set", "sensors.torque_bias=-1e300"], "sensors.torque_bias"),
    (["run", *SHORT, "--set", "seed=1e20"], "seed: got 1e+20"),
    (["run", *SHORT, "--seed", "1" + "0" * 400], "seed"),
    (["run", *SHORT, "--set", "controller.inertia.table_points=100000000"], "<= 8193"),
    (["run", *SHORT, "--set", "controller.inertia.universe_points=100000000"], "<= 10001"),
    (["run", "--plant", "analytic", "--duration", "1", "--dt", "0.3"], "divisor of duration"),
    (["run", "--plant", "analytic", "--duration", "1e5", "--dt", "1e-3"], "5e+07 steps"),
    (["run", "--duration", "1e300"], "--duration"),
    # files: not text, too long, out of range; output folders
    (["run", *SHORT, "--trajectory", "binary.csv"], "UTF-8"),
    (["run", *SHORT, "--trajectory", "nul.csv"], "trajectory"),
    (["run", *SHORT, "--trajectory", "huge.csv"], "within ±1e+06"),
    (["run", *SHORT, "--trajectory", "far.csv"], "line 5, column x"),
    (["run", *SHORT, "--trajectory", "long.csv"], f"at most {MAX_WAYPOINTS} rows"),
    (["run", *SHORT, "--config", "binary.toml"], "--config"),
    (["run", *SHORT, "--config", "taken"], "--config"),
    (["run", *SHORT, "--out", "taken"], "metrics.json"),
    (["run", *SHORT, "--out", "/proc/wmr-mj-x"], "making one in /proc failed"),
    # validate
    (["validate", "--profile", "binary.csv"], "UTF-8"),
    (["validate", "--profile", "torque.csv"], "within ±1e+06"),
    (["validate", "--profile", "odd.csv"], "whole number of 0.001 s steps"),
    (["validate", "--profile", "taken"], "--profile"),
    (["validate", "--duration", "1e5"], "5e+07 steps"),
    (["validate", "--duration", "1.0005"], "whole number"),
    # sweep: the run count before anything is expanded; repeats; seeds
    (["sweep", "--param", "disturbance.amplitude=1:1e4:log:1000000"], "1000000 values"),
    (["sweep", "--param", "robot.m=30:40:lin:1000", "--param", "robot.I=18:20:lin:1000"],
     "1000000 runs"),
    (["sweep", "--param", "plant=analytic,mujoco", "--repeats", "6000"], "12000 runs"),
    (["sweep", "--param", "plant=analytic", "--max-runs", "0"], "--max-runs"),
    (["sweep", "--param", "duration=1,1.0"], "distinct values"),
    (["sweep", "--param", "seed=9223372036854775807", "--param", "plant=analytic",
      "--repeats", "2"], "--repeats"),
    (["sweep", "--param", "plant=analytic", "--config", "binary.toml"], "--config"),
    (["sweep", "--param", "plant=analytic", "--out", "taken"], "sweep.csv"),
    # other commands
    (["replay", "text.rrd"], "rerun recording"),
    (["plan", "roundabout", "--margin", "1e308"], "--margin"),
    (["plan", "roundabout", "--start", "nan,0"], "--start"),
]


@pytest.fixture(scope="module")
def hostile_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    _files(d)
    return d


@pytest.mark.parametrize("args,needle", HOSTILE, ids=[" ".join(a)[:60] for a, _ in HOSTILE])
def test_hostile_input_is_one_line_and_exit_2(hostile_dir, cli_in_process, args, needle):
    if "/proc/wmr-mj-x" in args and not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    before = sorted(p.name for p in hostile_dir.iterdir())
    t0 = time.perf_counter()
    r = cli_in_process(args, cwd=hostile_dir)
    wall = time.perf_counter() - t0
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr and not r.stdout
    # refused before any work: nothing written (recordings/ is every command's default output)
    assert sorted(p.name for p in hostile_dir.iterdir()) == before
    assert wall < 120  # a million-run sweep used to validate for about ten minutes


# The same refusals from a real process, for a few of them: the exit status and stderr a shell sees.
PROCESS_CASES = [HOSTILE[0], HOSTILE[17], next(c for c in HOSTILE if "1000000 runs" in c[1])]


@pytest.mark.parametrize("args,needle", PROCESS_CASES,
                         ids=[" ".join(a)[:60] for a, _ in PROCESS_CASES])
def test_hostile_input_refused_by_a_real_process(hostile_dir, args, needle):
    r = _cli(*args, cwd=hostile_dir)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr and not r.stdout


def test_a_real_recording_has_the_magic_replay_checks(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--plant", "analytic", "--duration", "0.05", "--out", str(out)]) == 0
    assert (out / "run.rrd").read_bytes()[:4] in RRD_MAGIC


def test_repeated_paper_subset_items_run_once(tmp_path):
    out = tmp_path / "p"
    r = _cli("paper", "--trajectories", "circle,circle", "--controllers", "pd,pd",
             "--disturbances", "none", "--plants", "analytic", "--duration", "0.05",
             "--jobs", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    rows = (out / "summary.csv").read_text().strip().splitlines()
    assert len(rows) == 2  # header and the one run


def test_sweep_values_are_equal_by_value_and_the_run_bound_is_the_flag():
    for text in ("x=1,1.0", "x=[1, 2],[1.0, 2]", "x=2:3:lin:2,3"):
        with pytest.raises(Exception, match="distinct values"):
            parse_param(text)
    assert parse_param("x=1,1.5,true").values == (1, 1.5, True)
    # the axis alone is refused from its text, before its range is expanded
    with pytest.raises(Exception, match="10000000000 values"):
        parse_param("x=1:2:lin:10000000000", MAX_RUNS)
    assert len(parse_param("x=1:2:lin:20", 20).values) == 20


def test_validate_stops_at_a_non_finite_pose_and_reports_no_deviation(monkeypatch, capsys):
    from wmr_mj import validate
    from wmr_mj.params import robot_params

    # No input reaches this any more (torques are bounded): force it, to check the report.
    monkeypatch.setitem(validate.PROFILES, "blowup",
                        lambda t: (0.1, 0.1) if t < 0.05 else (math.nan, math.nan))
    res = validate.run_validation(robot_params(), "blowup", 0.1)
    assert res.non_finite_at is not None and 0.05 <= res.non_finite_at <= 0.06
    assert not res.ok
    doc = res.to_json()
    assert doc["max_deviation"] is None and doc["distance"] is None and doc["ok"] is False
    assert main(["validate", "--profile", "blowup", "--duration", "0.1"]) == 1
    out = capsys.readouterr().out
    assert "not finite from t=0.05" in out and "deviation" not in out


# --- the waypoint spline: memory linear and small, results unchanged -----------------------------

def _wavy(n: int) -> np.ndarray:
    s = np.arange(n) * 0.05
    return np.column_stack([s, 0.5 * np.sin(s / 3.0)])


def test_spline_memory_at_the_waypoint_bound():
    """MAX_WAYPOINTS waypoints fitted: the peak of everything allocated (tracemalloc) stays under
    4 kB a waypoint (it was 10.6 kB: the cusp check's 256 samples a knot interval and the
    quadrature nodes were evaluated all at once), and what the spline keeps under 2 kB."""
    points = _wavy(MAX_WAYPOINTS)
    tracemalloc.start()
    try:
        ref = WaypointSpline(points)
        kept, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak / MAX_WAYPOINTS < 4000, peak / MAX_WAYPOINTS
    assert kept / MAX_WAYPOINTS < 2000, kept / MAX_WAYPOINTS
    assert np.isfinite(ref.tabulate(np.linspace(0.0, 360.0, 1001))).all()


def _loop(n: int) -> np.ndarray:
    th = np.linspace(0.0, 2.0 * np.pi, n)
    r = 1000.0 + 5.0 * np.sin(7.0 * th)
    pts = np.column_stack([r * np.cos(th), r * np.sin(th)])
    pts[-1] = pts[0]
    return pts


@pytest.mark.parametrize("shape", [_wavy, _loop], ids=["open", "closed"])
def test_spline_memory_grows_linearly(shape):
    peaks = []
    for n in (5_000, 20_000):
        tracemalloc.start()
        try:
            WaypointSpline(shape(n))
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
    per_waypoint = (peaks[1] - peaks[0]) / 15_000
    assert per_waypoint < 3500, per_waypoint  # scipy's CubicSpline alone needs 4.4 (open) / 5.7


@pytest.mark.parametrize("n", [4, 5, 500])
def test_the_inverse_splines_are_cubicsplines_own(n):
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.uniform(0.01, 1.0, n))
    y = np.cumsum(rng.uniform(0.01, 1.0, n))
    yp = rng.normal(size=n)
    yp[-1] = yp[0]
    t = np.linspace(x[0] - 1.0, x[-1] + 1.0, 2001)  # with extrapolation (periodic: wrapped)
    for ours, theirs in ((_clamped_spline(x, y, 0.7, 1.3),
                          CubicSpline(x, y, bc_type=((1, 0.7), (1, 1.3)))),
                         (_periodic_spline(x, yp), CubicSpline(x, yp, bc_type="periodic"))):
        # the same operations: equal to the last bit with this scipy, to rounding with another
        np.testing.assert_allclose(ours.c, theirs.c, rtol=1e-13, atol=1e-13)
        for nu in (0, 1, 2):
            np.testing.assert_allclose(ours(t, nu), theirs(t, nu), rtol=1e-12, atol=1e-12)
