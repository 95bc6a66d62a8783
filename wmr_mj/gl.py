"""The OpenGL backend (MUJOCO_GL) of offscreen rendering: harmless where nothing renders, probed
before a run that renders.

`import mujoco` reads MUJOCO_GL and raises on a value it does not know, which would break every
command, rendering or not. `prepare_environment` (called before anything imports mujoco) sets
such a value aside, so that MuJoCo imports with rendering off, and remembers it for
`require_offscreen_rendering`, which `run --video` calls before it simulates: it refuses a value
set aside, and otherwise renders one tiny frame in a separate process, within a bounded time, so
that a backend that fails (a missing libOSMesa, no EGL device), hangs or crashes is one line
before the run rather than a traceback after it.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys

from wmr_mj.errors import InputError

# The values mujoco accepts (mujoco/rendering/classic/gl_context.py), by platform.
_OFF = ("disable", "disabled", "off", "false", "0")
_ANY = ("enable", "enabled", "on", "true", "1", "glfw", "")
_BY_SYSTEM = {"Linux": ("glx", "egl", "osmesa"), "Windows": ("wgl",), "Darwin": ("cgl",)}
PROBE_TIMEOUT_S = 30.0
_PROBE = ("import mujoco\n"
          "m = mujoco.MjModel.from_xml_string('<mujoco/>')\n"
          "with mujoco.Renderer(m, 16, 16) as r:\n"
          "    r.render()\n")

_set_aside: str | None = None


def _accepted() -> tuple[str, ...]:
    return _OFF + _ANY + _BY_SYSTEM.get(platform.system(), ())


def prepare_environment() -> None:
    """Default MUJOCO_GL to egl where there is no display; set aside a value mujoco refuses.

    Must run before mujoco is first imported; spawned workers inherit the result.
    """
    global _set_aside
    if not os.environ.get("DISPLAY"):
        # Offscreen rendering on a machine with no display: EGL, through Mesa on a CPU.
        os.environ.setdefault("MUJOCO_GL", "egl")
    value = os.environ.get("MUJOCO_GL")
    if value is not None and value.lower().strip() not in _accepted():
        _set_aside = value
        os.environ["MUJOCO_GL"] = "disable"


def require_offscreen_rendering(field: str = "--video", timeout: float = PROBE_TIMEOUT_S
                                ) -> None:
    """InputError unless the MUJOCO_GL backend renders a frame here, within `timeout` s."""
    usable = "MUJOCO_GL=egl (Mesa or a GPU driver), osmesa (libOSMesa) or glfw (a display)"
    if _set_aside is not None:
        known = ", ".join(v for v in _BY_SYSTEM.get(platform.system(), ()) + ("glfw",))
        raise InputError(field, f"MUJOCO_GL={_set_aside}",
                         f"a MUJOCO_GL that mujoco knows ({known}) and that renders here")
    value = os.environ.get("MUJOCO_GL", "")
    if value.lower().strip() in _OFF:
        raise InputError(field, f"MUJOCO_GL={value}", f"rendering on: {usable}")
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                           timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise InputError(field, f"MUJOCO_GL={value}",
                         f"{usable}; this one rendered no frame within {timeout:g} s") from None
    if r.returncode != 0:
        lines = [ln.strip() for ln in r.stderr.splitlines() if ln.strip()]
        why = lines[-1] if lines else f"the probe ended with status {r.returncode}"
        raise InputError(field, f"MUJOCO_GL={value}",
                         f"{usable}; this one cannot render here ({why[:300]})")
