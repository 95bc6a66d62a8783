"""The video's scenario keys, `[video]`: camera, frame size and frame rate, with their bounds.

Apart from outputs/video.py, which imports mujoco, so that checking a scenario does not.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

from wmr_mj.errors import InputError

# chase: behind the robot; top: straight down, following the robot when the path is large;
# overview: one fixed oblique view of the whole path.
CAMERAS = ("chase", "top", "overview")
MIN_SIZE = 16
MAX_SIZE = 4096
MAX_FPS = 240.0
VIDEO_DEFAULTS: dict[str, Any] = {"camera": "chase", "width": 640, "height": 480, "fps": 30.0}


def check_size(field: str, value: Any) -> int:
    """A frame side: an even integer (H.264 yuv420p halves both sides) within the bounds."""
    ok = (isinstance(value, numbers.Integral) and not isinstance(value, bool)
          and MIN_SIZE <= value <= MAX_SIZE and value % 2 == 0)
    if not ok:
        raise InputError(field, value,
                         f"an even integer in [{MIN_SIZE}, {MAX_SIZE}] (H.264 yuv420p)")
    return int(value)


def is_real(x: Any) -> bool:
    # bool is an int, but `fps = true` is a mistake, not 1 frame per second
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def check_fps(fps: Any, field: str = "video.fps") -> float:
    if not (is_real(fps) and math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise InputError(field, fps, f"a number in (0, {MAX_FPS:g}]")
    return float(fps)


def check_camera(camera: Any, field: str = "video.camera") -> str:
    if camera not in CAMERAS:
        raise InputError(field, camera, f"one of {list(CAMERAS)}")
    return str(camera)


def check_video(table: dict[str, Any]) -> None:
    """The `[video]` table of a scenario (its keys are those of VIDEO_DEFAULTS: merge refuses
    any other)."""
    check_camera(table["camera"])
    check_size("video.width", table["width"])
    check_size("video.height", table["height"])
    check_fps(table["fps"])
