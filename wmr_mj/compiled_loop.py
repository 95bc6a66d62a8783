"""Which runs take the compiled loop: numba's compilation of the loop body (wmr_mj/body.py)
with the run's component kernels (docs/api.md, "Fast controllers: the kernel contract").

A run is compiled where every component offers a kernel: the plant (`kernel(compiled=True)`),
the sensor model (`kernel()`), and the controller (`kernel()`, declared by its own class, and
`resolve_kernel()` for the algebraic AFC loop). Any other run, one whose kernels cannot load
(numba missing, say), or WMR_MJ_NO_COMPILE=1: `compile_loop` gives None and the same body runs
as Python (wmr_mj/loop.py). Both give the same bits (tests/test_compiled_loop.py).

One difference in kind: a MuJoCo *fatal* error inside compiled code (mju_error, such as an
arena overflow) ends the process with MuJoCo's own one-line message and exit status 1, where
the bindings would raise mujoco.FatalError. This robot never comes near it: a run into the
roundabout's island uses 20 kB of its 14 MB arena (10 contacts at most).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from wmr_mj.body import Steps, algebraic, bind, controller_kernel
from wmr_mj.schema import OBS, K  # noqa: F401  (the observation array's layout, its step slot)


def compile_loop(plant: Any, controller: Any, sensors: Any, ref: np.ndarray, dist: np.ndarray,
                 buf: np.ndarray, max_error: float) -> Steps | None:
    """The compiled steps for this run, or None where the Python loop must run it."""
    if os.environ.get("WMR_MJ_NO_COMPILE", "") not in ("", "0"):
        return None
    ck = controller_kernel(controller)
    if ck is None:
        return None
    make = getattr(plant, "kernel", None)
    pk = make(True) if make is not None else None
    sense = sensors.kernel() if hasattr(sensors, "kernel") else None
    if pk is None or sense is None or not _kernels_available():
        return None
    alg = algebraic(controller)
    fn = _compiled_body(pk, sense, ck[0], ck[1], alg)
    steps = Steps(fn, plant, pk, controller, ck, sensors, ref, dist, buf, max_error, True)
    # Compile (or load the cache) now with a zero-step chunk: inside run_loop, whose handler
    # takes ValueError for a diverged run, a compile error would pass for one.
    steps(0, 0)
    return steps


def compile_callback(plant: Any, controller: Any, sensors: Any, ref: np.ndarray,
                     dist: np.ndarray, buf: np.ndarray, max_error: float) -> Steps | None:
    """For a controller without a kernel (compile_loop gives None): the compiled steps that
    call its step(obs, ref) back in Python once a step (wmr_mj/callback.py), every other part
    compiled; None where the Python loop must run it (the plant or the sensor model has no
    compiled kernel, the controller closes the algebraic AFC loop, WMR_MJ_NO_COMPILE=1, or the
    kernels do not load). The same bits as the Python loop."""
    if os.environ.get("WMR_MJ_NO_COMPILE", "") not in ("", "0") or algebraic(controller):
        return None
    make = getattr(plant, "kernel", None)
    pk = make(True) if make is not None else None
    sense = sensors.kernel() if hasattr(sensors, "kernel") else None
    if pk is None or sense is None or not _kernels_available():
        return None
    from wmr_mj import kernels
    from wmr_mj.callback import CallbackSteps

    fn = _compiled_body(pk, sense, kernels.call_controller, None, False)
    steps = CallbackSteps(fn, plant, pk, controller, sensors, ref, dist, buf, max_error)
    steps(0, 0)  # as compile_loop's
    return steps


def _compiled_body(pk: Any, sense: Any, control: Any, resolve: Any, alg: bool) -> Any:
    """The loop body bound to these kernels, compiled (or loaded from numba's cache)."""
    from wmr_mj import kernels

    body, parts = bind(pk, sense, control, resolve, alg)
    key = tuple(f"{getattr(f, '__module__', '')}.{getattr(f, '__qualname__', f)}"
                for f in parts) + (alg,)
    return kernels.compile_body(body, parts, key)


_AVAILABLE: list[bool] = []


def _kernels_available() -> bool:
    """Whether wmr_mj.kernels loads here; if not, say why once and run the Python loop (same
    results, slower) rather than fail the run."""
    if not _AVAILABLE:
        try:
            import wmr_mj.kernels  # noqa: F401
        except (ImportError, OSError, RuntimeError) as e:
            import sys

            print(f"wmr-mj: the compiled loop is unavailable ({e}); running the Python loop",
                  file=sys.stderr)
            _AVAILABLE.append(False)
        else:
            _AVAILABLE.append(True)
    return _AVAILABLE[0]
