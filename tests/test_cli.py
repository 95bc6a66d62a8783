import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import run_cli_in_process

from wmr_mj.cli import main

RUN = ["run", "--duration", "1", "--set", "trajectory.period=360"]


def _process(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wmr_mj.cli", *args], capture_output=True,
                          text=True, timeout=300)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_cli_in_process(args)


def test_run_writes_the_contract_files(tmp_path):
    out = tmp_path / "r"
    assert main([*RUN, "--plant", "analytic", "--no-rerun", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["diverged_at"] is None
    for key in ("rms_x", "rms_y", "rms_pos", "max_x", "max_y", "max_pos", "rms_heading",
                "iae_pos", "effort_rms", "collisions", "min_clearance",
                "disturbance_estimate_rms"):
        assert key in m["metrics"]
    assert {"wall_s", "steps", "realtime_factor"} <= set(m["timing"])
    assert m["timing"]["compiled"] is True and 0 <= m["timing"]["compile_s"] < m["timing"]["wall_s"]
    assert m["timing"]["steps"] == 1000
    assert m["provenance"]["mujoco"]
    ts = np.load(out / "timeseries.npz")
    assert {"t", "ref", "p", "pose", "wheel_speed", "torque", "disturbance", "estimate",
            "inertia"} <= set(ts.files)
    # output.timeseries_hz = 25 by default: every 40th of the 1000 control steps, float32 but
    # t, ref and p
    assert ts["p"].shape == (25, 2) and ts["pose"].dtype == np.float32
    assert ts["t"].dtype == ts["ref"].dtype == ts["p"].dtype == np.float64
    assert float(ts["dt"]) == pytest.approx(0.04) and int(ts["stride"]) == 40
    np.testing.assert_allclose(ts["t"], np.arange(25) * 0.04, atol=1e-9)
    assert m["timeseries"] == {"hz": pytest.approx(25.0), "dt": pytest.approx(0.04),
                               "stride": 40, "rows": 25}


def test_timeseries_rate_decimates_the_file_not_the_metrics(tmp_path):
    full, dec = tmp_path / "full", tmp_path / "dec"
    common = [*RUN, "--plant", "analytic", "--no-rerun"]
    assert main([*common, "--out", str(full), "--set", "output.timeseries_hz=0"]) == 0
    assert main([*common, "--out", str(dec), "--set", "output.timeseries_hz=50"]) == 0
    zf, zd = np.load(full / "timeseries.npz"), np.load(dec / "timeseries.npz")
    assert len(zf["t"]) == 1000 and int(zf["stride"]) == 1 and float(zf["dt"]) == 0.001
    assert len(zd["t"]) == 50 and int(zd["stride"]) == 20
    assert zf["p"].dtype == np.float64  # every step: the log itself
    for k in ("t", "ref", "p", "pose", "wheel_speed", "torque", "disturbance", "estimate",
              "inertia"):
        # rows 0, 20, 40, ..., rounded to float32 (t, ref and p stay float64)
        want = zf[k][::20] if k in ("t", "ref", "p") else zf[k][::20].astype(np.float32)
        np.testing.assert_array_equal(zd[k], want, err_msg=k)
        assert zd[k].dtype == want.dtype, k
    mf = json.loads((full / "metrics.json").read_text())
    md = json.loads((dec / "metrics.json").read_text())
    assert mf["metrics"] == md["metrics"]  # computed from the full-rate log either way
    assert md["scenario"]["output"]["timeseries_hz"] == 50


def test_scenario_toml_repeats_the_run_exactly(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*RUN, "--plant", "mujoco", "--no-rerun", "--out", str(a),
                 "--set", "sensors.torque_noise_std=0.01", "--seed", "3"]) == 0
    assert main(["run", "--config", str(a / "scenario.toml"), "--no-rerun", "--out", str(b)]) == 0
    ma = json.loads((a / "metrics.json").read_text())
    mb = json.loads((b / "metrics.json").read_text())
    assert ma["metrics"] == mb["metrics"]
    assert ma["scenario"] == mb["scenario"]


@pytest.mark.parametrize("args,needle", [
    (["run", "--duration", "0"], "--duration"),
    (["run", "--dt", "abc"], "--dt"),
    (["run", "--controller", "pid"], "--controller"),
    (["run", "--seed", "-1"], "--seed"),
    (["run", "--set", "robot.m=-2"], "robot.m"),
    (["run", "--set", "disturbance.amplitdue=1"], "did you mean 'amplitude'"),
    (["run", "--trajectory", "square"], "trajectory.name"),
    (["run", "--config", "/nonexistent.toml"], "--config"),
    (["run", "--duration", "1", "--dt", "2"], "dt"),
    (["validate", "--profile", "zigzag"], "--profile"),
    (["run", "--set", "output.timeseries_hz=-1"], "output.timeseries_hz"),
    (["run", "--set", "output.timeseries_hz=fast"], "output.timeseries_hz"),
    (["run", "--set", "output.timeseries_hz=inf"], "output.timeseries_hz"),
    (["run", "--set", "trajectory.period=100", "--set", "trajectory.speed=0.2"],
     "trajectory.speed"),
    (["run", "--set", "trajectory.speed=-1"], "trajectory.speed"),
    (["run", "--set", "trajectory.period=fast"], "trajectory.period"),
])
def test_bad_input_is_one_line_and_exit_2(args, needle):
    r = _cli(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr


def test_malformed_toml_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = = 3\n")
    r = _cli("run", "--config", str(bad))
    assert r.returncode == 2 and "--config" in r.stderr and "Traceback" not in r.stderr


def test_validate_json_and_exit_status():
    r = _process("validate", "--profile", "straight", "--duration", "5", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["plants"]) == {"analytic", "mujoco"}
    assert set(doc["plants"]["mujoco"]) >= {"x", "y", "phi", "v", "w"}
    assert doc["ok"] is True and doc["max_deviation"] <= 0.01 * doc["distance"]
    r = _cli("validate", "--profile", "straight", "--duration", "5", "--tol", "1e-9")
    assert r.returncode == 1
