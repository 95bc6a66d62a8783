"""The roundabout end to end: planned path, roads in the MuJoCo scene, collisions counted."""

import json
import subprocess

import pytest
from conftest import run_cli_in_process

from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_cli_in_process(args)


def test_pd_afc_drives_the_roundabout_on_mujoco_without_collisions():
    sc = resolve(overrides={"trajectory.name": "roundabout", "plant": "mujoco",
                            "disturbance.name": "none"})
    r = run_scenario(sc, None, rerun=False, progress=False)
    m = r["metrics"]
    print(f"roundabout, mujoco: rms_pos {m['rms_pos']:.4f} m, min_clearance "
          f"{m['min_clearance']:.3f} m")
    assert r["status"] == "ok"
    assert m["collisions"] == 0
    assert m["min_clearance"] > 0.3
    assert m["rms_pos"] < 0.05


def test_a_reference_offset_into_the_island_collides():
    sc = resolve(overrides={"trajectory.name": "roundabout", "trajectory.offset": 3.0,
                            "plant": "mujoco", "disturbance.name": "none"})
    r = run_scenario(sc, None, rerun=False, progress=False)
    assert r["metrics"]["collisions"] > 0
    # Driven into the island until MuJoCo gives up: no clearance figure for the run, but its
    # rows before the divergence came within 0.1 m.
    assert r["status"] == "diverged" and r["metrics"]["min_clearance"] is None
    assert r["before_divergence"]["metrics"]["min_clearance"] < 0.1


def test_plan_command_writes_path_figure_and_summary(tmp_path):
    out = tmp_path / "plan"
    r = _cli("plan", "roundabout", "--out", str(out), "--exit", "west")
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "plan.json").read_text())
    assert {"start", "goal", "rule", "length", "min_clearance"} <= set(doc)
    assert doc["goal"][0] < -10  # the west arm
    assert (out / "plan.png").stat().st_size > 10_000
    assert (out / "path.csv").read_text().startswith("x,y\n")


@pytest.mark.parametrize("args,needle", [
    (["--start", "0,0"], "start"),          # inside the island
    (["--goal", "0,2"], "goal"),
    (["--exit", "nowhere"], "exit_arm"),
    (["--start", "abc"], "--start"),
])
def test_plan_refuses_bad_input(tmp_path, args, needle):
    r = _cli("plan", "roundabout", "--out", str(tmp_path / "p"), *args)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr
