"""A real run's recording read back: the .rrd agrees with timeseries.npz."""

import json

import numpy as np
import pytest

from wmr_mj.cli import main
from wmr_mj.outputs.recording import entity_paths, read_series


@pytest.mark.parametrize("hz,stride", [(None, 40), ("0", 1), ("10", 100)])
def test_run_rrd_holds_the_runs_series(tmp_path, hz, stride):
    """The recording's rows are the full-rate log's, whatever the npz's rate: its series rows
    0, 200, 400, ... (5 Hz), the robot's pose rows 0, 20, 40, ... (50 Hz)."""
    from rerun.chunk import RrdReader

    out = tmp_path / "r"
    extra = [] if hz is None else ["--set", f"output.timeseries_hz={hz}"]
    assert main(["run", "--plant", "analytic", "--duration", "2", "--set",
                 "trajectory.period=360", "--out", str(out), *extra]) == 0
    rrd = out / "run.rrd"
    ts = np.load(out / "timeseries.npz")
    assert int(ts["stride"]) == stride and len(ts["t"]) == 2000 // stride
    assert ts["pose"].dtype == (np.float64 if stride == 1 else np.float32)
    assert ts["t"].dtype == ts["ref"].dtype == ts["p"].dtype == np.float64
    entities = entity_paths(rrd)
    base = "plots/circle/paper/analytic/pd-afc"
    for e in ("err_x", "err_y", "err_pos", "torque/right", "disturbance/left", "estimate/right",
              "inertia/left"):
        assert f"{base}/{e}" in entities, e
    assert any(p.startswith("world/circle/analytic/pd-afc/paper/path_p") for p in entities)
    t, err_x = read_series(rrd, f"{base}/err_x")
    np.testing.assert_allclose(t, np.arange(0, 2000, 200) * 1e-3, atol=1e-9)
    robot = "/world/circle/analytic/pd-afc/paper/robot"
    rows = sum(c.num_rows for c in RrdReader(str(rrd)).stream().filter(
        content=robot, components="Transform3D:translation", is_static=False))
    assert rows == 100  # 2 s at 50 Hz
    # P and its reference are float64 in the file at any rate: the same error, to the bit
    idx = np.arange(0, 2000 // stride, 200 // stride)
    np.testing.assert_array_equal(err_x, ts["ref"][idx, 0] - ts["p"][idx, 0])


def test_run_video_writes_an_mp4_of_the_configured_size_and_count(tmp_path):
    import imageio_ffmpeg

    from wmr_mj.outputs.video import frame_times

    out = tmp_path / "v"
    assert main(["run", "--disturbance", "none", "--duration", "3", "--set",
                 "trajectory.period=360", "--no-rerun", "--video", "--out", str(out)]) == 0
    frames = imageio_ffmpeg.read_frames(str(out / "video.mp4"))
    meta = next(frames)
    assert tuple(meta["size"]) == (640, 480)
    n = sum(1 for _ in frames)
    assert n == len(frame_times(3.0, 30.0))
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["video"]["frames"] == n
    from wmr_mj.outputs.completeness import check_run

    assert check_run(out, rerun=False, video=True).problem is None  # the mp4 listed and intact
