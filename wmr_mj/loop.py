"""The control loop: the one hot path. It runs the loop body (wmr_mj/body.py) over the run's
steps, a chunk at a time, compiled where every component offers a kernel
(wmr_mj/compiled_loop.py) and as Python otherwise, and fills a preallocated log.

Between chunks: the progress callback and a video's frames. The body itself does, per step, one
controller call, one plant step, one row write and one health check (so that a divergence is
dated to the control step it happened in).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wmr_mj import interrupt
from wmr_mj.body import (
    Steps,
    algebraic,
    bind,
    controller_kernel,
    python_control,
    too_far,
    unsolved,
)
from wmr_mj.plants.base import PlantKernel
from wmr_mj.schema import ALGEBRAIC_SOLVES, LOG_COLUMNS, OBS, ROW

_NCOL = len(LOG_COLUMNS)
_CHUNK = 4096
__all__ = ["ALGEBRAIC_SOLVES", "LOG_COLUMNS", "LoopResult", "algebraic", "run_loop",
           "step_time", "too_far", "unsolved", "wire_response"]


@dataclass
class LoopResult:
    log: np.ndarray        # (n, len(LOG_COLUMNS)); rows past a divergence are NaN
    estimate: np.ndarray   # (n, 2) AFC estimate of the disturbance of each step, NaN if none
    steps: int             # steps actually taken
    status: str            # "ok" | "diverged" | "interrupted"
    diverged_at: float | None  # k dt, k the first step after which the check failed
    reason: str | None
    compiled: bool = False  # run by the compiled loop (wmr_mj/compiled_loop.py)
    compile_s: float = 0.0  # of the wall time: compiling the kernels or loading numba's cache


def wire_response(plant, controller) -> None:
    """Hand the plant's acceleration response to a controller that needs one; refuse a plant
    that has none."""
    if not algebraic(controller):
        return
    if not all(hasattr(plant, a) for a in ("response", "respond", "step_responded")):
        from wmr_mj.errors import InputError

        raise InputError("controller.afc_loop", "algebraic",
                         f"'sampled' on plant {getattr(plant, 'name', type(plant).__name__)!r}"
                         ", which gives no acceleration response")
    controller.response = plant.response


def step_time(k: int, dt: float) -> float:
    """The start of step k, k dt, as its shortest decimal: 9 * 0.001 is 0.009000000000000001,
    which metrics.json and sweep.csv would print as such."""
    return float(f"{k * dt:.15g}")


def python_steps(plant, controller, sensors, ref: np.ndarray, dist: np.ndarray,
                 buf: np.ndarray, max_error: float) -> Steps:
    """The loop body run as Python: the components' kernels in their Python form, and a
    controller without one called through its own step(obs, ref) (body.python_control)."""
    pk = plant.kernel(False) if hasattr(plant, "kernel") else None
    if pk is None:
        pk = _methods_kernel(plant)
    sense = sensors.kernel()
    ck = controller_kernel(controller)
    control, resolve = ck if ck is not None else python_control(controller, plant.obs)
    body, _ = bind(pk, sense, control, resolve, algebraic(controller))
    return Steps(body, plant, pk, controller, ck, sensors, ref, dist, buf, max_error, False)


def _methods_kernel(plant) -> PlantKernel:
    """For a plant that offers only the methods of plants.base.Plant: kernel functions that call
    them and copy its Observation into the observation array (and back, before health)."""
    o = plant.obs
    ob = [getattr(o, f) for f in OBS]

    def read() -> list[float]:
        return [o.t, o.x, o.y, o.phi, o.px, o.py, o.wr, o.wl, o.ar, o.al, o.tr, o.tl]

    def step(c, s, ob, tr, tl, dr, dl):
        plant.step(tr, tl, dr, dl)
        ob[:] = read()

    def step_responded(c, s, ob, tr, tl, dr, dl):
        plant.step_responded(tr, tl, dr, dl)
        ob[:] = read()

    def health(c, s, ob):
        o.load(ob)
        return plant.health() is None

    def respond(c, s, ob, dr, dl, resp):
        plant.respond(dr, dl)

    refine = getattr(plant, "refine", None)
    return PlantKernel(step, health, None, None, ob, getattr(plant, "response", None), respond,
                       (lambda c, s, tr, tl, resp: refine(tr, tl)) if refine is not None
                       else (lambda c, s, tr, tl, resp: True), step_responded)


def run_loop(plant, controller, ref: np.ndarray, dist: np.ndarray, sensors, n: int,
             max_error: float = math.inf,
             progress: Callable[[int, int], None] | None = None,
             on_frame: Callable[[int], None] | None = None, frame_every: int = 0,
             compiled: bool = True,
             on_scan: Callable[[int], None] | None = None,
             scan_every: int = 0) -> LoopResult:
    """Run n control steps. `on_frame(k)` is called before step k every `frame_every` steps
    (a video's snapshots); `progress(k, n)` after each chunk. `compiled=False` keeps the run in
    Python even where the compiled loop applies (wmr_mj/compiled_loop.py; same bits).

    `on_scan(k)` is called before step k for k = 0, scan_every, 2 scan_every, ... (a laser's
    scans, of the plant's state at k dt). It may rewrite rows k on of `ref` in place: both
    loops read `ref` a chunk at a time, and a chunk ends before every scan step, so step k
    on follows the rewritten rows."""
    # One row per step: LOG_COLUMNS, then the estimate the controller made at that step (of the
    # step before, or of that step: estimate_lag), aligned in `est` at the end. Rows never
    # reached stay NaN.
    buf = np.full((n, ROW), np.nan)
    controller.reset()
    wire_response(plant, controller)
    fast = None
    t0 = time.perf_counter()
    if compiled:
        from wmr_mj.compiled_loop import compile_loop

        fast = compile_loop(plant, controller, sensors, ref, dist, buf, max_error)
    # A controller without a kernel: its step() called back from the compiled body where the
    # other components have theirs (still `compiled` False: the controller runs in Python).
    back = None
    if compiled and fast is None:
        from wmr_mj.compiled_loop import compile_callback

        back = compile_callback(plant, controller, sensors, ref, dist, buf, max_error)
    compile_s = time.perf_counter() - t0 if fast is not None or back is not None else 0.0
    steps = fast or back or python_steps(plant, controller, sensors, ref, dist, buf, max_error)
    status, reason, diverged_at = "ok", None, None
    dt = plant.dt
    if on_frame is None or frame_every <= 0:
        frame_every = 0
    scan = 0 if on_scan is not None and scan_every > 0 else n  # the next scan step
    k = 0
    # A plant's set-up while it steps (MuJoCo's: keep its warnings for the health check).
    stepping = getattr(plant, "stepping", contextlib.nullcontext)()
    stepping.__enter__()
    try:
        while k < n:
            if interrupt.asked():  # a stop whose KeyboardInterrupt was lost (wmr_mj/interrupt.py)
                raise KeyboardInterrupt
            if frame_every and k % frame_every == 0:
                on_frame(k)
            if k == scan:
                on_scan(k)
                scan += scan_every
            # Stop at the end of the progress chunk and before the next frame.
            k1 = min(n, (k // _CHUNK + 1) * _CHUNK)
            if frame_every:
                k1 = min(k1, (k // frame_every + 1) * frame_every)
            k1 = min(k1, scan)
            why = steps(k, k1)
            if why is not None:
                # Not o.t: MuJoCo resets its data (and clock) on a bad acceleration.
                status, reason, diverged_at = "diverged", why, step_time(steps.k, dt)
                break
            k = k1
            if progress is not None and (k % _CHUNK == 0 or k == n):
                progress(k, n)
    except KeyboardInterrupt:  # SIGINT, and SIGTERM (the CLI turns it into KeyboardInterrupt)
        status, reason = "interrupted", "interrupted by a signal"
        diverged_at = None
    except (ArithmeticError, ValueError) as e:
        # A state gone NaN or infinite between two health checks reaches math.* or the IN table.
        status, reason, diverged_at = "diverged", f"non-finite state ({e})", \
            step_time(steps.k, dt)
    finally:
        stepping.__exit__(None, None, None)
    steps.sync()
    k = steps.k
    n_steps = k + 1 if status == "ok" else k
    log = buf[:, :_NCOL]
    est = np.full((n, 2), np.nan)
    # Row k holds the estimate made at step k, which is of the disturbance of step k - lag: one
    # step before in the sampled loop, the same step where it is predicted or algebraic.
    lag = int(getattr(controller, "estimate_lag", 1))
    est[:n - lag] = buf[lag:, _NCOL:]
    # A diverged run stopped right after its bad step k: row k (the state before it, checked
    # healthy after step k - 1) is its last row, and no later row was written.
    return LoopResult(log, est, n_steps, status, diverged_at, reason, fast is not None,
                      compile_s)
