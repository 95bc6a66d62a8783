"""The mp4 clip: size, frame count, cameras, refused inputs, frame times, and its cost against
mujoco.Renderer alone (printed; run with -s to see the numbers)."""

from __future__ import annotations

import math
import time

import imageio_ffmpeg
import mujoco
import numpy as np
import pytest

from wmr_mj.errors import InputError
from wmr_mj.model import build_model
from wmr_mj.outputs import video
from wmr_mj.outputs.video import frame_times, render_video
from wmr_mj.params import robot_params
from wmr_mj.plants.mujoco_plant import MujocoPlant

RADIUS = 5.0
FPS = 30.0


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_model(robot_params())


def synthetic_clip(k: int, compression: float = 4.0) -> dict[str, np.ndarray]:
    """k frames of the chassis driving 3/4 of a circle, P wobbling around the reference."""
    p = robot_params()
    q0 = MujocoPlant(p).qpos()
    th = np.linspace(0.0, 1.5 * math.pi, k)
    qpos = np.repeat(q0[None], k, axis=0)
    qpos[:, 0] = RADIUS * np.sin(th)
    qpos[:, 1] = RADIUS * (1.0 - np.cos(th))
    # Yaw only: the settled tilt of a few milliradians does not matter to a picture.
    qpos[:, 3:7] = np.column_stack([np.cos(th / 2), np.zeros(k), np.zeros(k), np.sin(th / 2)])
    heading = np.column_stack([np.cos(th), np.sin(th)])
    wobble = 0.05 * np.sin(4 * th)
    p_xy = qpos[:, :2] + p.d * heading + wobble[:, None] * heading[:, ::-1] * [-1, 1]
    tt = np.linspace(0.0, 1.5 * math.pi, 5000)
    ref_xy = np.column_stack([RADIUS * np.sin(tt) + p.d * np.cos(tt),
                              RADIUS * (1.0 - np.cos(tt)) + p.d * np.sin(tt)])
    return {"times": np.arange(k) * compression / FPS, "qpos": qpos, "ref_xy": ref_xy,
            "p_xy": p_xy, "err_pos": np.abs(wobble)}


def decode(path) -> tuple[dict, list[np.ndarray]]:
    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)  # the first yield is the metadata
    w, h = meta["size"]
    return meta, [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in frames]


@pytest.mark.parametrize("camera", ["chase", "top", "overview"])
def test_clip_has_configured_size_and_count(tmp_path, model, camera):
    clip = synthetic_clip(20)
    path = tmp_path / f"{camera}.mp4"
    info = render_video(path, model, **clip, width=320, height=240, fps=FPS, camera=camera)
    assert info["frames"] == 20 and (info["width"], info["height"]) == (320, 240)
    assert info["fps"] == FPS and info["seconds_per_frame"] > 0
    assert info["time_compression"] == pytest.approx(4.0)
    meta, frames = decode(path)
    assert meta["codec"] == "h264" and meta["size"] == (320, 240)
    assert len(frames) == 20
    # Not a blank picture: floor, robot, lines and text make a varied frame.
    assert frames[10].std() > 10
    # The text band in the top-left corner holds white glyph pixels.
    assert (frames[10][:20, :150] > 200).all(axis=2).sum() > 50
    assert not list(tmp_path.glob(".*tmp*")), "the temporary file was left behind"


def test_robot_is_in_the_middle_of_the_chase_view(tmp_path, model):
    clip = synthetic_clip(20)
    path = tmp_path / "c.mp4"
    render_video(path, model, **clip, width=320, height=240)
    _, frames = decode(path)
    f = frames[15].astype(int)
    # The chassis is blue (.20 .45 .80): look for it in the central third.
    blue = (f[..., 2] - f[..., 0] > 80) & (f[..., 2] > 120)
    ys, xs = np.nonzero(blue)
    assert len(xs) > 200
    assert 320 / 3 < np.median(xs) < 2 * 320 / 3


def test_larger_than_the_model_buffer_uses_a_copy(tmp_path, model):
    off = (model.vis.global_.offwidth, model.vis.global_.offheight)
    samples = model.vis.quality.offsamples
    clip = {k: v[:2] if k != "ref_xy" else v for k, v in synthetic_clip(2).items()}
    w, h = off[0] + 16, off[1] + 16
    render_video(tmp_path / "big.mp4", model, **clip, width=w, height=h)
    meta, frames = decode(tmp_path / "big.mp4")
    assert meta["size"] == (w, h) and len(frames) == 2
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == off
    assert model.vis.quality.offsamples == samples


@pytest.mark.parametrize("field,kwargs", [
    ("video.width", {"width": 641}),
    ("video.width", {"width": 0}),
    ("video.width", {"width": 8192}),
    ("video.width", {"width": 640.0}),
    ("video.height", {"height": 481}),
    ("video.height", {"height": True}),
    ("video.fps", {"fps": 0}),
    ("video.camera", {"camera": "side"}),
    ("video.time_compression", {"time_compression": -1.0}),
])
def test_bad_options_are_refused(tmp_path, model, field, kwargs):
    clip = synthetic_clip(3)
    with pytest.raises(InputError) as e:
        render_video(tmp_path / "x.mp4", model, **clip, **kwargs)
    assert e.value.field == field
    assert not any(tmp_path.iterdir())


def test_bad_arrays_are_refused(tmp_path, model):
    clip = synthetic_clip(3)
    with pytest.raises(InputError, match="video.qpos"):
        render_video(tmp_path / "x.mp4", model, **{**clip, "qpos": clip["qpos"][:, :5]})
    with pytest.raises(InputError, match="video.p_xy"):
        render_video(tmp_path / "x.mp4", model, **{**clip, "p_xy": clip["p_xy"][:2]})
    with pytest.raises(InputError, match="video.times"):
        render_video(tmp_path / "x.mp4", model, **{**clip, "times": []})


def test_frame_times():
    # 60 s at the default compression (2x, to fit 30 s) and 30 fps: one frame per 1/15 s.
    t = frame_times(60.0, 30.0)
    assert len(t) == 901 and t[0] == 0.0 and t[-1] == pytest.approx(60.0)
    assert np.diff(t) == pytest.approx(np.full(900, 1 / 15))
    # Short runs play in real time.
    assert len(frame_times(10.0, 30.0)) == 301
    assert len(frame_times(10.0, 30.0, time_compression=4.0)) == 76
    assert len(frame_times(0.0, 30.0)) == 1
    # Any duration gives about 30 s of video.
    for duration in (45.0, 360.0, 3600.0):
        assert len(frame_times(duration, 25.0)) / 25.0 == pytest.approx(30.0, abs=0.1)
    for bad in ({"duration": -1.0}, {"duration": math.nan}, {"fps": 0.0},
                {"time_compression": 0.0}):
        args = {"duration": 10.0, "fps": 30.0, **bad}
        with pytest.raises(InputError):
            frame_times(**args)


def test_polylines_are_capped_and_faithful():
    tt = np.linspace(0, 2 * math.pi, 100_000)
    circle = np.column_stack([RADIUS * np.cos(tt), RADIUS * np.sin(tt)])
    pts = video._simplify(circle, 300)
    assert 10 < len(pts) - 1 <= 300
    assert np.abs(np.hypot(*pts.T) - RADIUS).max() < 1e-9  # kept points are path points
    mid = (pts[1:] + pts[:-1]) / 2
    assert (RADIUS - np.hypot(*mid.T)).max() < 2 * video._SIMPLIFY_TOL
    noisy = np.random.default_rng(0).normal(size=(5000, 2))
    assert len(video._simplify(noisy, 300)) - 1 <= 300
    trail = video._Trail(circle[::100], 300)
    for i in (0, 1, 500, 999):
        seg = trail.points(i)
        assert np.array_equal(seg[-1], circle[::100][i])
        assert len(seg) - 1 <= 300


def test_text_covers_what_is_shown():
    for text in (video._status_text(1234.56, 0.0123), video._status_text(0.0, math.nan),
                 video._speed_text(12.0)):
        assert set(text) <= set(video._FONT_ROWS), text
    assert video._status_text(12.34, 0.0123) == "t = 12.3 s   |e| = 0.012 m"
    assert video._speed_text(1.0) == ""
    frame = np.full((100, 400, 3), 200, dtype=np.uint8)
    video._TextOverlay(scale=2).draw(frame, "t = 1.0 s", "x4")
    assert frame[0, 0, 0] == 100 and frame[50, 50, 0] == 200  # band darkened, rest untouched
    assert (frame[:20, :120] == 255).any() and (frame[:20, -40:] == 255).any()


def test_cost_against_the_renderer_alone(tmp_path, model):
    """The clip's cost per frame (scene lines, text, encoding included) against update_scene +
    render alone at the same size and options; shadows priced the same way."""
    k = 30
    clip = synthetic_clip(k)

    def bare(shadows: bool) -> float:
        m = video._render_model(model, 640, 480, shadows)
        d = mujoco.MjData(m)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.elevation = 6.0, -35.0
        out = np.empty((480, 640, 3), dtype=np.uint8)
        with mujoco.Renderer(m, 480, 640) as r:
            t0 = time.perf_counter()
            for q in clip["qpos"]:
                d.qpos[:] = q
                mujoco.mj_forward(m, d)
                cam.lookat[:] = d.xpos[1]
                r.update_scene(d, cam)
                r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
                r.render(out=out)
            return (time.perf_counter() - t0) / k

    costs = {}
    for shadows in (False, True):
        costs[("bare", shadows)] = bare(shadows)
        info = render_video(tmp_path / f"s{shadows}.mp4", model, **clip, shadows=shadows)
        # Per frame, without the fixed start and finish that 30 frames cannot amortise.
        costs[("full", shadows)] = info["loop_seconds_per_frame"]
    ratio = costs[("full", False)] / costs[("bare", False)]
    print(f"\nper frame at 640x480: render alone {1e3 * costs[('bare', False)]:.1f} ms, "
          f"render_video {1e3 * costs[('full', False)]:.1f} ms ({ratio:.2f}x); with shadows: "
          f"alone {1e3 * costs[('bare', True)]:.1f} ms, "
          f"render_video {1e3 * costs[('full', True)]:.1f} ms")
    # Loose: the target is 1.5x on an idle machine; this catches a regression (thick geoms for
    # the lines cost 5x), not the noise of a shared CPU.
    assert ratio < 3.0
