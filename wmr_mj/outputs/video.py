"""An H.264 clip of a run, rendered offscreen from stored configurations (no physics here).

The control loop stores one qpos snapshot per frame time (`frame_times`); `render_video` sets each
snapshot into an MjData, runs forward kinematics, renders it with `mujoco.Renderer`, draws the
reference path and the trail of P into the scene, burns a time / error line into the pixels and
pipes the frames to ffmpeg through mediapy.

Choices (for a CPU machine, Mesa llvmpipe through EGL):

- Sizes: the model's offscreen buffer (visual/global offwidth x offheight, 1280x720 in wmr.xml)
  is enlarged when a bigger frame is asked for, on a private copy of the model: the caller's model
  is never modified. Width and height must be even (yuv420p, the pixel format every player
  decodes, halves both) and within [16, 4096].
- MSAA is off (offsamples = 0 on the copy): on llvmpipe 4x MSAA doubles the render cost.
- Shadows are off by default: wmr.xml has shadowsize = 0 and a light with castshadow = false, so
  `shadows=True` gives the copy a 2048 shadow map and lets its lights cast; it costs several times
  the unshadowed frame on llvmpipe.
- The drawn lines are mjGEOM_LINE connectors (width in pixels, emissive so that their colour
  shows), the cheapest geom to draw (capsules cost several times more): each geom is a separate
  draw call, so the
  polylines are simplified (Ramer-Douglas-Peucker, 5 mm) before being capped at _MAX_SEGMENTS.
- The text is a 5x7 bitmap font in numpy: a negligible part of a frame's cost.
- Cameras. "chase": a free camera aimed at the centre of the chassis box, 6 m away, 35 degrees
  down, its azimuth the robot's heading smoothed forwards and backwards (no lag: every frame is
  known before the first is drawn). "top": straight down, +x to the right and +y up; it frames
  the reference, the robot and the trail together when they fit a view 30 m high, and otherwise
  follows the robot in a view that size, clamped so that it does not leave the region they cover.
  "overview": one fixed camera 55 degrees down from the south, far enough to hold that whole
  region in every frame.
- Cost: bench/run.py measures the whole call against mujoco.Renderer alone (bench/results.json,
  "video"); the test suite checks the same ratio (tests/test_video.py).

MUJOCO_GL must be chosen before mujoco is first imported; this module settles it as the command
line does (wmr_mj.gl: egl when there is no display), which only takes effect if it is imported
before anything else imports mujoco (tests/conftest.py sets it for the tests).
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from wmr_mj.gl import prepare_environment

prepare_environment()

import mujoco  # noqa: E402 (MUJOCO_GL is read when mujoco is imported)
import numpy as np  # noqa: E402

from wmr_mj.errors import InputError  # noqa: E402
from wmr_mj.outputs.files import atomic_path, external_writer  # noqa: E402
from wmr_mj.outputs.video_options import (  # noqa: E402
    CAMERAS,  # noqa: F401
    MAX_SIZE,  # noqa: F401 (the bounds, for callers of this module)
    MIN_SIZE,  # noqa: F401
    check_camera,
    check_fps,
    check_size,
    is_real,
)

# Length of a watchable clip: a run of any duration is compressed to about this (frame_times).
TARGET_CLIP_S = 30.0

_MAX_SEGMENTS = 300
_SIMPLIFY_TOL = 0.005  # m: below a pixel in the chase view
_Z_REF = 0.01
_Z_TRAIL = 0.014  # above the reference, so that the two never z-fight where they overlap
_REF_RGBA = np.array([0.10, 0.10, 0.12, 1.0], dtype=np.float32)
_TRAIL_RGBA = np.array([0.90, 0.25, 0.05, 1.0], dtype=np.float32)

_CHASE_ELEVATION = -35.0
_CHASE_DISTANCE = 6.0
# Zero-phase smoothing of the chase camera's azimuth, in video seconds: long enough to hide the
# heading's wobble under the controller, short enough to stay behind the robot in a turn.
_CHASE_SMOOTH_S = 0.4
_OVERVIEW_ELEVATION = -55.0
_TOP_MARGIN = 1.5  # m around the path, robot and trail in the top view
_TOP_MIN_HALF = 3.0  # m: smallest half-height of the top view
_TOP_MAX_HALF = 15.0  # m: beyond this the top view follows the robot instead of showing it all
_SHADOW_MAP = 2048
# x264's fastest preset: on a CPU shared with llvmpipe, "veryfast" costs each frame a good part
# of a render more for files about a third the size. A clip is written once and watched a few
# times: time wins (bench/results.json, "video", holds the cost of the preset chosen).
_PRESET = "ultrafast"


def frame_times(duration: float, fps: float = 30.0,
                time_compression: float | None = None) -> np.ndarray:
    """Simulated times (s) at which the control loop stores a qpos snapshot for the video.

    With time compression c (simulated seconds per video second) there is one frame every c / fps
    simulated seconds, from 0 to `duration` inclusive when it falls on the grid. The default
    c = max(1, duration / 30) plays any run in about 30 s, and short runs in real time.
    """
    if not (_is_real(duration) and math.isfinite(duration) and duration >= 0):
        raise InputError("video.duration", duration, "a finite number >= 0")
    _check_fps(fps)
    c = _compression(duration, time_compression)
    step = c / fps
    # Counting frames on an integer grid (not accumulating step) keeps the last one at duration.
    n = int(math.floor(duration / step + 1e-9)) + 1
    return np.arange(n, dtype=float) * step


def render_video(path: str | os.PathLike[str], model: mujoco.MjModel, times: np.ndarray,
                 qpos: np.ndarray, ref_xy: np.ndarray, p_xy: np.ndarray, err_pos: np.ndarray, *,
                 width: int = 640, height: int = 480, fps: float = 30.0, camera: str = "chase",
                 shadows: bool = False, time_compression: float | None = None,
                 lines: Callable[[float], Iterable[tuple[np.ndarray, float, np.ndarray]]]
                 | None = None,
                 progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Render one frame per row of `qpos` and write them as an H.264 mp4 at `fps`.

    `lines(t)`, where given, names more polylines (xy (n, 2), z, rgba) to draw in the frame of
    time t (a laser's latest scan, the re-planned paths).

    times (k,) are the simulated times of the rows, qpos (k, nq) the configurations, ref_xy (n, 2)
    the reference path of P, p_xy (k, 2) the position of P and err_pos (k,) the position error at
    each frame. `camera` is "chase" (behind the robot, smoothed), "top" (straight down) or
    "overview" (one fixed oblique view of the whole path). `progress(i, k)` is called after each
    frame.
    `time_compression` is only reported (and shown as "x c" in the corner); by default it is read
    off the spacing of `times`.

    Returns {"frames", "width", "height", "fps", "seconds_per_frame" (wall time of the whole call
    per frame, encoding included), "loop_seconds_per_frame" (the same without `setup_seconds`),
    "render_seconds_per_frame" (update_scene + render alone), "setup_seconds" (copying the
    model, the camera track, starting the renderer and ffmpeg, and closing the file), "camera",
    "shadows", "time_compression", "path"}.
    """
    width = _check_size("video.width", width)
    height = _check_size("video.height", height)
    _check_fps(fps)
    camera = check_camera(camera)
    times, qpos, ref_xy, p_xy, err_pos = _check_arrays(model, times, qpos, ref_xy, p_xy, err_pos)
    k = len(times)
    if time_compression is None:
        spacing = float(np.median(np.diff(times))) if k > 1 else 0.0
        time_compression = spacing * fps if spacing > 0 and math.isfinite(spacing) else 1.0
    time_compression = _compression(0.0, time_compression)

    import imageio_ffmpeg
    import mediapy

    # mediapy looks for `ffmpeg` on PATH; the one bundled with imageio-ffmpeg is always there.
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())

    t_start = time.perf_counter()
    m = _render_model(model, width, height, shadows)
    d = mujoco.MjData(m)
    qpos = _hold_finite(qpos)
    centres, headings = _robot_track(m, d, qpos)
    cams = _cameras(m, camera, centres, headings, ref_xy, p_xy, width / height, fps)
    if cams.far > m.vis.map.zfar * m.stat.extent:
        m.vis.map.zfar = 1.2 * cams.far / m.stat.extent
    line_px = float(max(2, round(height / 180)))
    ref_pts = _simplify(ref_xy, _MAX_SEGMENTS)
    trail = _Trail(p_xy, _MAX_SEGMENTS)
    overlay = _TextOverlay(scale=max(1, height // 240))
    render_s = 0.0
    renderer = mujoco.Renderer(m, height, width)
    try:
        scene = renderer.scene
        geoms = scene.geoms  # one tuple of wrappers: fetching it is not free
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        frame = np.empty((height, width, 3), dtype=np.uint8)
        speed = _speed_text(time_compression)
        with atomic_path(path) as tmp, external_writer(path), mediapy.VideoWriter(
                tmp, (height, width), fps=fps, codec="h264", crf=23,
                ffmpeg_args=["-preset", _PRESET, "-movflags", "+faststart"]) as writer:
            t_loop = time.perf_counter()
            for i in range(k):
                d.qpos[:] = qpos[i]
                # Not mj_kinematics alone: the lights' world poses come from mj_camlight.
                mujoco.mj_forward(m, d)
                cams.apply(cam, i)
                t0 = time.perf_counter()
                renderer.update_scene(d, cam)
                scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
                render_s += time.perf_counter() - t0
                _add_polyline(scene, geoms, ref_pts, _Z_REF, _REF_RGBA, line_px)
                _add_polyline(scene, geoms, trail.points(i), _Z_TRAIL, _TRAIL_RGBA, line_px)
                for xy, z, rgba in (lines(float(times[i])) if lines is not None else ()):
                    _add_polyline(scene, geoms, xy, z, rgba, line_px)
                t0 = time.perf_counter()
                renderer.render(out=frame)
                render_s += time.perf_counter() - t0
                overlay.draw(frame, _status_text(times[i], err_pos[i]), speed)
                writer.add_image(frame)
                if progress is not None:
                    progress(i + 1, k)
            t_loop = time.perf_counter() - t_loop
    finally:
        renderer.close()
    wall = time.perf_counter() - t_start
    return {"frames": k, "width": width, "height": height, "fps": fps,
            "seconds_per_frame": wall / k, "loop_seconds_per_frame": t_loop / k,
            "render_seconds_per_frame": render_s / k, "setup_seconds": wall - t_loop,
            "camera": camera, "shadows": bool(shadows), "time_compression": time_compression,
            "path": str(Path(path))}


# --- input checks ---------------------------------------------------------------------------


_check_size = check_size
_check_fps = check_fps
_is_real = is_real


def _compression(duration: float, c: float | None) -> float:
    if c is None:
        return max(1.0, duration / TARGET_CLIP_S)
    if not (_is_real(c) and math.isfinite(c) and c > 0):
        raise InputError("video.time_compression", c, "a finite number > 0")
    return float(c)


def _check_arrays(model: mujoco.MjModel, times: Any, qpos: Any, ref_xy: Any, p_xy: Any,
                  err_pos: Any) -> tuple[np.ndarray, ...]:
    times = np.asarray(times, dtype=float).reshape(-1)
    k = len(times)
    if k == 0:
        raise InputError("video.times", "[]", "at least one frame")
    qpos = np.asarray(qpos, dtype=float)
    if qpos.shape != (k, model.nq):
        raise InputError("video.qpos", qpos.shape, f"shape ({k}, {model.nq})")
    ref_xy = np.asarray(ref_xy, dtype=float)
    if ref_xy.size == 0:
        ref_xy = np.zeros((0, 2))
    if ref_xy.ndim != 2 or ref_xy.shape[1] != 2:
        raise InputError("video.ref_xy", ref_xy.shape, "shape (n, 2)")
    p_xy = np.asarray(p_xy, dtype=float)
    if p_xy.shape != (k, 2):
        raise InputError("video.p_xy", p_xy.shape, f"shape ({k}, 2)")
    err_pos = np.asarray(err_pos, dtype=float).reshape(-1)
    if err_pos.shape != (k,):
        raise InputError("video.err_pos", err_pos.shape, f"shape ({k},)")
    return times, qpos, ref_xy, p_xy, err_pos


# --- model, robot and cameras ------------------------------------------------------------------


def _render_model(model: mujoco.MjModel, width: int, height: int,
                  shadows: bool) -> mujoco.MjModel:
    """A copy of `model` set up for this clip; the caller's model stays as it was."""
    m = copy.copy(model)
    g = m.vis.global_
    g.offwidth = max(int(g.offwidth), width)
    g.offheight = max(int(g.offheight), height)
    m.vis.quality.offsamples = 0
    if shadows:
        if m.vis.quality.shadowsize <= 0:
            m.vis.quality.shadowsize = _SHADOW_MAP
        m.light_castshadow[:] = True
    return m


def _hold_finite(qpos: np.ndarray) -> np.ndarray:
    """Rows with non-finite entries (a diverged run) repeat the last finite one."""
    bad = ~np.isfinite(qpos).all(axis=1)
    if not bad.any():
        return qpos
    qpos = qpos.copy()
    last = None
    for i in range(len(qpos)):
        if bad[i]:
            if last is not None:
                qpos[i] = last
            else:
                qpos[i] = 0.0
                qpos[i, 3] = 1.0 if qpos.shape[1] >= 7 else 0.0
        else:
            last = qpos[i]
    return qpos


def _robot_track(m: mujoco.MjModel, d: mujoco.MjData,
                 qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (k, 3) and unwrapped heading (k,) of the robot at each frame.

    The centre is the chassis box's, not A's: A sits at the rear of a 1.9 m chassis, and a camera
    aimed at A would put the robot in the upper half of the frame.
    """
    body = _name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis", default=1 if m.nbody > 1 else 0)
    geom = _name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "chassis", default=-1)
    k = len(qpos)
    centres = np.empty((k, 3))
    headings = np.empty(k)
    for i in range(k):
        d.qpos[:] = qpos[i]
        mujoco.mj_kinematics(m, d)
        centres[i] = d.geom_xpos[geom] if geom >= 0 else d.xpos[body]
        x_axis = d.xmat[body].reshape(3, 3)[:, 0]
        headings[i] = math.atan2(x_axis[1], x_axis[0])
    return centres, np.unwrap(headings)


def _name2id(m: mujoco.MjModel, obj: mujoco.mjtObj, name: str, default: int) -> int:
    i = mujoco.mj_name2id(m, obj, name)
    return i if i >= 0 else default


class _CameraTrack:
    """Per-frame free-camera poses, all computed before the first frame."""

    def __init__(self, lookat: np.ndarray, azimuth: np.ndarray, elevation: float,
                 distance: float) -> None:
        self.lookat, self.azimuth = lookat, azimuth
        self.elevation, self.distance = elevation, distance
        self.far = distance + 20.0

    def apply(self, cam: mujoco.MjvCamera, i: int) -> None:
        cam.lookat[:] = self.lookat[i]
        cam.azimuth = float(self.azimuth[i])
        cam.elevation = self.elevation
        cam.distance = self.distance


def _cameras(m: mujoco.MjModel, camera: str, centres: np.ndarray, headings: np.ndarray,
             ref_xy: np.ndarray, p_xy: np.ndarray, aspect: float, fps: float) -> _CameraTrack:
    if camera == "chase":
        # MuJoCo's free camera sits at lookat - distance * (cos az cos el, sin az cos el, sin el):
        # azimuth = heading puts it behind the robot.
        az = np.degrees(_zero_phase_smooth(headings, _CHASE_SMOOTH_S * fps))
        return _CameraTrack(centres, az, _CHASE_ELEVATION, _CHASE_DISTANCE)
    if camera == "overview":
        return _overview_camera(m, centres, ref_xy, p_xy, aspect)
    return _top_camera(m, centres, ref_xy, p_xy, aspect)


def _region(centres: np.ndarray, ref_xy: np.ndarray, p_xy: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the region the path, the robot and the trail cover, with a margin."""
    pts = [centres[:, :2], p_xy[np.isfinite(p_xy).all(axis=1)]]
    if len(ref_xy):
        pts.append(ref_xy[np.isfinite(ref_xy).all(axis=1)])
    allp = np.concatenate(pts)
    return allp.min(axis=0) - _TOP_MARGIN, allp.max(axis=0) + _TOP_MARGIN


def _overview_camera(m: mujoco.MjModel, centres: np.ndarray, ref_xy: np.ndarray,
                     p_xy: np.ndarray, aspect: float) -> _CameraTrack:
    """One fixed view of the whole region from the south (-y), _OVERVIEW_ELEVATION down: the
    robot is small on a large path, but every part of the path is in view all along."""
    lo, hi = _region(centres, ref_xy, p_xy)
    mid = (lo + hi) / 2
    half_x, half_y = (hi - lo) / 2
    el = math.radians(-_OVERVIEW_ELEVATION)
    tan_v = math.tan(math.radians(float(m.vis.global_.fovy)) / 2)
    # The ground's depth is foreshortened by sin(el) on screen; its near edge comes closer by
    # half_y cos(el), where it looks larger: framed at that nearer distance.
    d_h = half_x / (aspect * tan_v)
    d_v = half_y * math.sin(el) / tan_v
    distance = max(d_h, d_v) + half_y * math.cos(el)
    k = len(centres)
    lookat = np.tile([mid[0], mid[1], 0.0], (k, 1))
    track = _CameraTrack(lookat, np.full(k, 90.0), _OVERVIEW_ELEVATION, distance)
    track.far = distance + float(np.hypot(half_x, half_y)) + 5.0
    return track


def _zero_phase_smooth(x: np.ndarray, frames: float) -> np.ndarray:
    """First-order low-pass run forwards then backwards: no lag, since every frame is known.

    The ends are padded with the point reflection of the signal (as scipy's filtfilt does):
    without it each pass starts from a lagging value, and the first and last second of a clip
    in a turn show the robot askew.
    """
    # A short clip cannot hold the padding a long time constant needs: smooth it less.
    frames = min(frames, (len(x) - 1) / 4)
    if frames <= 1:
        return x.copy()
    pad = int(math.ceil(4 * frames))
    y = np.concatenate([2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]])
    a = 1.0 - math.exp(-1.0 / frames)
    for i in range(1, len(y)):
        y[i] = y[i - 1] + a * (y[i] - y[i - 1])
    for i in range(len(y) - 2, -1, -1):
        y[i] = y[i + 1] + a * (y[i] - y[i + 1])
    return y[pad:pad + len(x)]


def _top_camera(m: mujoco.MjModel, centres: np.ndarray, ref_xy: np.ndarray, p_xy: np.ndarray,
                aspect: float) -> _CameraTrack:
    """Straight down, framing the path, the robot and the trail together when they fit within
    _TOP_MAX_HALF; otherwise following the robot, clamped so that the view does not drift off
    the region they cover."""
    lo, hi = _region(centres, ref_xy, p_xy)
    need = max((hi[1] - lo[1]) / 2, (hi[0] - lo[0]) / 2 / aspect)
    half_h = float(np.clip(need, _TOP_MIN_HALF, _TOP_MAX_HALF))
    half = np.array([half_h * aspect, half_h])
    mid = (lo + hi) / 2
    # Where the box is smaller than the view on an axis, the interval is empty: stay centred.
    low = np.minimum(lo + half, mid)
    high = np.maximum(hi - half, mid)
    xy = np.clip(centres[:, :2], low, high)
    lookat = np.column_stack([xy, np.zeros(len(xy))])
    fovy = math.radians(float(m.vis.global_.fovy))
    distance = half_h / math.tan(fovy / 2)
    # azimuth 90 with elevation -90: +x to the right of the image, +y up, as on a map.
    track = _CameraTrack(lookat, np.full(len(xy), 90.0), -90.0, distance)
    track.far = distance + 5.0
    return track


# --- lines in the scene ------------------------------------------------------------------------


def _simplify(xy: np.ndarray, max_segments: int, tol: float = _SIMPLIFY_TOL) -> np.ndarray:
    """A polyline within `tol` of `xy` (Ramer-Douglas-Peucker), then strided to at most
    `max_segments` segments; non-finite points are dropped."""
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) < 3:
        return xy
    return xy[_rdp_indices(xy, tol, max_segments)]


def _rdp_indices(xy: np.ndarray, tol: float, max_segments: int) -> np.ndarray:
    # A control-rate path has 10^5 points: a stride first bounds the cost of the simplification.
    stride = max(1, len(xy) // 20000)
    idx = np.unique(np.r_[np.arange(0, len(xy), stride), len(xy) - 1])
    pts = xy[idx]
    keep = np.zeros(len(pts), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = pts[b] - pts[a]
        rel = pts[a + 1:b] - pts[a]
        norm = math.hypot(seg[0], seg[1])
        if norm > 1e-12:
            dist = np.abs(seg[0] * rel[:, 1] - seg[1] * rel[:, 0]) / norm
        else:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        j = int(np.argmax(dist))
        if dist[j] > tol:
            mid = a + 1 + j
            keep[mid] = True
            stack.append((a, mid))
            stack.append((mid, b))
    kept = idx[keep]
    if len(kept) - 1 > max_segments:
        pick = np.round(np.linspace(0, len(kept) - 1, max_segments + 1)).astype(int)
        kept = kept[np.unique(pick)]
    return kept


class _Trail:
    """The path of P up to frame i: the last `max_segments` frames, simplified once for all."""

    def __init__(self, p_xy: np.ndarray, max_segments: int) -> None:
        self.p = p_xy
        self.n = max_segments
        finite = np.flatnonzero(np.isfinite(p_xy).all(axis=1))
        if len(finite) >= 3:
            self.kept = finite[_rdp_indices(p_xy[finite], _SIMPLIFY_TOL, len(finite))]
        else:
            self.kept = finite

    def points(self, i: int) -> np.ndarray:
        lo = np.searchsorted(self.kept, i - self.n, side="left")
        hi = np.searchsorted(self.kept, i, side="right")
        idx = self.kept[lo:hi]
        # The simplified path may end before frame i: the trail always reaches P now.
        if np.isfinite(self.p[i]).all() and (len(idx) == 0 or idx[-1] != i):
            idx = np.r_[idx, i]
        return self.p[idx]


_EYE = np.eye(3).ravel()
_ZERO3 = np.zeros(3)


def _add_polyline(scene: mujoco.MjvScene, geoms: tuple, xy: np.ndarray, z: float,
                  rgba: np.ndarray, width_px: float) -> None:
    """Append a line strip to the scene, as many segments as scene.maxgeom leaves room for."""
    n = min(len(xy) - 1, scene.maxgeom - scene.ngeom)
    if n <= 0:
        return
    start = scene.ngeom
    a = np.empty(3)
    b = np.empty(3)
    a[2] = b[2] = z
    line = mujoco.mjtGeom.mjGEOM_LINE
    for j in range(n):
        g = geoms[start + j]
        mujoco.mjv_initGeom(g, line, _ZERO3, _ZERO3, _EYE, rgba)
        g.emission = 1.0  # lit like a surface, a line is drawn near black whatever its colour
        a[:2] = xy[j]
        b[:2] = xy[j + 1]
        mujoco.mjv_connector(g, line, width_px, a, b)
    scene.ngeom = start + n


# --- text ---------------------------------------------------------------------------------------

# 5x7 glyphs, one string of five bits per row, top row first.
_FONT_ROWS: dict[str, tuple[str, ...]] = {
    "0": ("01110", "10001", "10011", "10101", "11001", "10001", "01110"),
    "1": ("00100", "01100", "00100", "00100", "00100", "00100", "01110"),
    "2": ("01110", "10001", "00001", "00010", "00100", "01000", "11111"),
    "3": ("11110", "00001", "00001", "01110", "00001", "00001", "11110"),
    "4": ("00010", "00110", "01010", "10010", "11111", "00010", "00010"),
    "5": ("11111", "10000", "11110", "00001", "00001", "10001", "01110"),
    "6": ("00110", "01000", "10000", "11110", "10001", "10001", "01110"),
    "7": ("11111", "00001", "00010", "00100", "01000", "01000", "01000"),
    "8": ("01110", "10001", "10001", "01110", "10001", "10001", "01110"),
    "9": ("01110", "10001", "10001", "01111", "00001", "00010", "01100"),
    ".": ("00000", "00000", "00000", "00000", "00000", "01100", "01100"),
    "=": ("00000", "00000", "11111", "00000", "11111", "00000", "00000"),
    "-": ("00000", "00000", "00000", "11111", "00000", "00000", "00000"),
    "|": ("00100", "00100", "00100", "00100", "00100", "00100", "00100"),
    " ": ("00000",) * 7,
    "s": ("00000", "00000", "01111", "10000", "01110", "00001", "11110"),
    "m": ("00000", "00000", "11010", "10101", "10101", "10101", "10101"),
    "t": ("01000", "01000", "11100", "01000", "01000", "01001", "00110"),
    "e": ("00000", "00000", "01110", "10001", "11111", "10000", "01110"),
    "x": ("00000", "00000", "10001", "01010", "00100", "01010", "10001"),
}
_GLYPH_W, _GLYPH_H = 5, 7


def _status_text(t: float, err: float) -> str:
    e = f"{err:.3f}" if math.isfinite(err) else "-"
    return f"t = {t:.1f} s   |e| = {e} m"


def _speed_text(c: float) -> str:
    # Real-time clips say nothing; compressed ones say how much faster than real time they run.
    return "" if abs(c - 1.0) < 0.05 else f"x{c:.3g}"


class _TextOverlay:
    """Burns white text on a darkened band into the top corners of an RGB frame."""

    def __init__(self, scale: int) -> None:
        self.scale = scale
        self.pad = 3 * scale
        self.glyphs = {
            ch: np.kron(np.array([[c == "1" for c in row] for row in rows], dtype=np.uint8),
                        np.ones((scale, scale), dtype=np.uint8)).astype(bool)
            for ch, rows in _FONT_ROWS.items()}
        self.gap = np.zeros((_GLYPH_H * scale, scale), dtype=bool)
        self._cache: dict[str, np.ndarray] = {}

    def mask(self, text: str) -> np.ndarray:
        if text not in self._cache:
            if len(self._cache) > 256:
                self._cache.clear()
            parts = []
            for ch in text:
                parts.append(self.glyphs.get(ch, self.glyphs[" "]))
                parts.append(self.gap)
            self._cache[text] = np.hstack(parts[:-1]) if parts else self.gap
        return self._cache[text]

    def draw(self, frame: np.ndarray, left: str, right: str = "") -> None:
        if left:
            self._blit(frame, self.mask(left), at_right=False)
        if right:
            self._blit(frame, self.mask(right), at_right=True)

    def _blit(self, frame: np.ndarray, mask: np.ndarray, at_right: bool) -> None:
        h, w = frame.shape[:2]
        p = self.pad
        mh, mw = mask.shape
        bw = min(mw + 2 * p, w)
        bh = min(mh + 2 * p, h)
        x0 = w - bw if at_right else 0
        box = frame[:bh, x0:x0 + bw]
        # Halving the band behind the text keeps it legible on the light floor and on the sky.
        box >>= 1
        glyphs = box[p:p + mh, p:p + mw]
        glyphs[mask[:glyphs.shape[0], :glyphs.shape[1]]] = 255
