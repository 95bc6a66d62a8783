"""Every registered trajectory, on both plants, briefly: finite outputs and determinism."""

import math

import pytest

from wmr_mj.registry import TRAJECTORIES
from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
@pytest.mark.parametrize("name", TRAJECTORIES.names())
def test_every_registered_trajectory_runs(name, plant):
    over = {"trajectory.name": name, "trajectory.period": 360.0, "plant": plant,
            "duration": 0.5, "disturbance.name": "none"}
    a = run_scenario(resolve(overrides=over), None, rerun=False, progress=False)
    b = run_scenario(resolve(overrides=over), None, rerun=False, progress=False)
    assert a["status"] == "ok"
    assert a["metrics"] == b["metrics"]
    for key in ("rms_pos", "max_pos", "effort_rms"):
        assert math.isfinite(a["metrics"][key])
    assert a["metrics"]["rms_pos"] < 0.05
