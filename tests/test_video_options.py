"""The [video] scenario keys (camera, size, fps) reach the clip, with clean refusals; the
overview frames the whole path; the result line counts the rendering in its real-time factor."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_video import decode, synthetic_clip

from wmr_mj.cli import main
from wmr_mj.model import build_model
from wmr_mj.outputs.video import render_video
from wmr_mj.params import robot_params


def test_overview_is_fixed_and_holds_the_whole_path(tmp_path):
    clip = synthetic_clip(6)
    path = tmp_path / "o.mp4"
    render_video(path, build_model(robot_params()), **clip, width=320, height=240,
                 camera="overview")
    _, frames = decode(path)
    for f in (frames[0], frames[-1]):
        body = f[24:].astype(int)  # below the text band
        dark = np.nonzero((body.max(axis=2) < 70).any(axis=0))[0]  # columns holding the path
        # The path spans most of the width and is not cut by the frame's edges.
        assert dark.min() > 2 and dark.max() < 317 and dark.max() - dark.min() > 320 * 0.5
        rows = np.nonzero((body.max(axis=2) < 70).any(axis=1))[0]
        assert rows.min() > 0 and rows.max() < body.shape[0] - 1


def test_video_keys_reach_the_clip_and_the_line_counts_rendering(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["run", "--plant", "mujoco", "--disturbance", "none", "--duration", "1",
                 "--video", "--out", str(out), "--set", "video.camera=top", "--set",
                 "video.width=160", "--set", "video.height=96", "--set", "video.fps=12"]) == 0
    line = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    v = m["video"]
    assert (v["camera"], v["width"], v["height"], v["fps"]) == ("top", 160, 96, 12.0)
    meta, frames = decode(out / "video.mp4")
    assert meta["size"] == (160, 96) and len(frames) == v["frames"] == 13  # 0..1 s at 12 fps
    t = m["timing"]
    assert t["total_wall_s"] > t["wall_s"] > 0
    assert t["total_realtime_factor"] == pytest.approx(1.0 / t["total_wall_s"])
    total, loop = f"{t['total_realtime_factor']:.1f}", f"{t['realtime_factor']:.1f}"
    assert f"{total}x real time" in line
    # the loop's own figure beside it wherever the two differ as printed
    assert (f"(the loop alone {loop}x)" in line) == (total != loop)
    assert 'camera = "top"' in (out / "scenario.toml").read_text()


@pytest.mark.parametrize("setting,field", [
    ("video.camera=side", "video.camera"),
    ("video.width=641", "video.width"),
    ("video.height=8", "video.height"),
    ("video.fps=0", "video.fps"),
    ("video.fps=1000", "video.fps"),
    ("video.lens=3", "video.lens"),
])
def test_bad_video_keys_are_refused_before_the_run(tmp_path, capsys, setting, field):
    out = tmp_path / "bad"
    assert main(["run", "--plant", "mujoco", "--duration", "0.1", "--video", "--out", str(out),
                 "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"wmr-mj: {field}: got"), err
    assert not out.exists()


def test_rendering_reports_progress_per_frame(tmp_path, capsys):
    from wmr_mj.runner import Progress

    seen = []
    clip = synthetic_clip(5)
    render_video(tmp_path / "p.mp4", build_model(robot_params()), **clip, width=64, height=48,
                 progress=lambda i, k: seen.append((i, k)))
    assert seen == [(i, 5) for i in range(1, 6)]
    bar = Progress("run video", enabled=True, unit="frames")
    for i in range(1, 6):
        bar(i, 5)
    err = capsys.readouterr().err
    assert err.endswith("run video: 100% (5/5 frames)\n") and "\r" in err
