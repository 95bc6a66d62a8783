"""The friction-limit study: its net wheel torque (from the full-rate metrics, not the npz, and
only from files that pass their checksums) and the slip onset it measures against the feasible
disturbance's bound."""

import json

import numpy as np
import pytest

from wmr_mj.outputs.completeness import seal
from wmr_mj.outputs.files import atomic_savez
from wmr_mj.studies import _net_torque_stats


def _folder(path, metrics: dict | None, torque: np.ndarray, stride: int | None):
    path.mkdir()
    arrays = {"torque": torque, "disturbance": np.zeros_like(torque)}
    if stride is not None:
        arrays |= {"stride": np.int64(stride), "dt": np.float64(stride * 1e-3)}
    d = atomic_savez(path / "timeseries.npz", **arrays)
    if metrics is not None:
        (path / "metrics.json").write_text(json.dumps(seal(
            {"status": "ok", "metrics": metrics, "files": {"timeseries.npz": d}})))


def test_net_torque_comes_from_metrics_json(tmp_path):
    # The npz says otherwise (decimated, the peak step dropped): metrics.json wins.
    _folder(tmp_path / "a", {"net_torque_p99": 3.0, "net_torque_max": 9.0},
            np.ones((10, 2)), stride=10)
    assert _net_torque_stats(tmp_path / "a") == (3.0, 9.0)
    # Edited by hand: no number rather than the edit.
    m = tmp_path / "a" / "metrics.json"
    m.write_text(m.read_text().replace("9.0", "1.0"))
    assert _net_torque_stats(tmp_path / "a") is None


def test_older_full_rate_folder_is_read_from_its_npz(tmp_path):
    torque = np.ones((100, 2))
    torque[5, 0] = -8.0
    _folder(tmp_path / "b", {"rms_pos": 0.1}, torque, stride=None)
    p99, peak = _net_torque_stats(tmp_path / "b")
    assert peak == 8.0 and p99 == float(np.percentile(np.abs(torque), 99))


def test_decimated_npz_without_the_metrics_gives_no_number(tmp_path):
    _folder(tmp_path / "c", None, np.ones((10, 2)), stride=10)
    assert _net_torque_stats(tmp_path / "c") is None
    assert _net_torque_stats(tmp_path / "missing") is None


def test_feasible_amplitude_matches_the_slip_onset_the_friction_limit_study_measures(tmp_path):
    """At fraction 1 the feasible disturbance is the friction bound; the friction-limit study,
    on a narrow grid about it, finds MuJoCo's PD runs diverging (a wheel slips and spins up)
    from an amplitude within 20 % of it. PD: its own torque is small beside the disturbance, so
    the wheel passes the disturbance itself to the floor. The grid reaches beyond +-20 %, so a
    bound that far off would show."""
    import re

    from wmr_mj.cli import main
    from wmr_mj.disturbances import DISTURBANCE_DEFAULTS, amplitude
    from wmr_mj.params import robot_params

    bound = amplitude({**DISTURBANCE_DEFAULTS, "name": "feasible", "fraction": 1.0},
                      robot_params())
    grid = [round(bound * f, 3) for f in (0.5, 0.7, 0.85, 0.95, 1.05, 1.15, 1.3, 1.6, 2.0)]
    out = tmp_path / "study"
    # 3 s: the paper's cos term puts A on the left wheel at t = 0, and a slip that starts later
    # than that (the robot under PD speeds up, loads shift) has had time to run away.
    assert main(["sweep", "--study", "friction-limit", "--param",
                 "disturbance.amplitude=" + ",".join(map(str, grid)),
                 "--param", "controller.name=pd", "--param", "plant=mujoco",
                 "--param", "duration=3", "--jobs", "1", "--out", str(out)]) == 0
    md = (out / "study.md").read_text()
    # The "diverges from" cell of the study's table: "| 12.6 (1.05 × bound) |".
    cells = [re.search(r"\| ([0-9.e+]+) \([0-9.]+ × bound\) \|$", ln) for ln in md.splitlines()
             if ln.startswith("| controller.name=pd, plant=mujoco |")]
    (onset,) = [float(c.group(1)) for c in cells if c]
    print(f"feasible amplitude at fraction 1: {bound:.4g} N m; slip onset measured: {onset:g}")
    assert onset == pytest.approx(bound, rel=0.2)
