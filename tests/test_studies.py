"""The friction-limit study's net wheel torque: from the full-rate metrics, not the npz."""

import json

import numpy as np

from wmr_mj.studies import _net_torque_stats


def _folder(path, metrics: dict | None, torque: np.ndarray, stride: int | None):
    path.mkdir()
    if metrics is not None:
        (path / "metrics.json").write_text(json.dumps({"status": "ok", "metrics": metrics}))
    arrays = {"torque": torque, "disturbance": np.zeros_like(torque)}
    if stride is not None:
        arrays |= {"stride": np.int64(stride), "dt": np.float64(stride * 1e-3)}
    np.savez(path / "timeseries.npz", **arrays)


def test_net_torque_comes_from_metrics_json(tmp_path):
    # The npz says otherwise (decimated, the peak step dropped): metrics.json wins.
    _folder(tmp_path / "a", {"net_torque_p99": 3.0, "net_torque_max": 9.0},
            np.ones((10, 2)), stride=10)
    assert _net_torque_stats(tmp_path / "a") == (3.0, 9.0)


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
