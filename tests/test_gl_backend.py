"""MUJOCO_GL: a value mujoco refuses is harmless for commands that do not render, and every
backend that cannot render is one line, exit 2, before a `--video` run simulates anything."""

import ctypes.util
import json
import os
import subprocess
import sys
import time

import pytest

PY = [sys.executable, "-m", "wmr_mj.cli"]
# A --video run refused before it simulates ends in start-up plus the probe; this one would take
# minutes to simulate.
LONG_VIDEO_RUN = ["run", "--plant", "mujoco", "--duration", "360", "--disturbance", "none",
                  "--no-rerun", "--video"]


def _cli(args, gl, timeout=120):
    env = {**os.environ, "MUJOCO_GL": gl}
    t0 = time.monotonic()
    r = subprocess.run([*PY, *args], capture_output=True, text=True, env=env, timeout=timeout)
    return r, time.monotonic() - t0


def test_an_unknown_backend_is_harmless_where_nothing_renders(tmp_path):
    out = tmp_path / "run"
    r, _ = _cli(["run", "--plant", "analytic", "--duration", "1", "--no-rerun", "--out", str(out)],
                "nonsense")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"
    # validate runs the MuJoCo plant (which imports mujoco, where MUJOCO_GL is read)
    r, _ = _cli(["validate", "--duration", "0.5", "--json"], "nonsense")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert json.loads(r.stdout)["ok"] is True


def _refused_before_the_run(tmp_path, gl, needle):
    out = tmp_path / "video"
    r, elapsed = _cli([*LONG_VIDEO_RUN, "--out", str(out)], gl)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("wmr-mj: --video: ") and needle in lines[0], lines[0]
    assert not out.exists()  # nothing simulated, nothing written
    print(f"MUJOCO_GL={gl}: refused in {elapsed:.1f} s")
    assert elapsed < 60


def test_an_unknown_backend_is_one_line_for_video(tmp_path):
    _refused_before_the_run(tmp_path, "nonsense", "MUJOCO_GL=nonsense")


# In this process (mujoco already imported with the tests' backend): the probe reads MUJOCO_GL
# from the environment it passes on.

def _refused_in_process(tmp_path, monkeypatch, capsys, gl, needle):
    from wmr_mj.cli import main

    monkeypatch.setenv("MUJOCO_GL", gl)
    out = tmp_path / "video"
    t0 = time.monotonic()
    assert main([*LONG_VIDEO_RUN, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not out.exists()
    assert time.monotonic() - t0 < 60


def test_rendering_switched_off_is_refused_for_video(tmp_path, monkeypatch, capsys):
    _refused_in_process(tmp_path, monkeypatch, capsys, "disable", "rendering on")


def test_a_backend_that_cannot_render_here_is_refused_before_the_run(tmp_path, monkeypatch,
                                                                     capsys):
    if ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is installed here: osmesa may well render")
    _refused_in_process(tmp_path, monkeypatch, capsys, "osmesa", "cannot render here")
