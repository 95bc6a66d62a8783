"""The control loop: the one hot path. It steps plant, sensors, disturbance and controller at the
control step and fills a preallocated log.

Per step: one controller call, one plant step, one row write, one health check (so that a
divergence is dated to the control step it happened in). Everything the loop reads per step
(reference, disturbance, sensor noise) is tabulated before and converted to Python floats a chunk
at a time, because indexing numpy arrays element by element costs more than the arithmetic.
"""

from __future__ import annotations

import contextlib
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# Columns of the main log buffer, in order.
LOG_COLUMNS = ("t", "px", "py", "x", "y", "phi", "wr", "wl", "tau_r", "tau_l",
               "dist_r", "dist_l", "in_r", "in_l")
_NCOL = len(LOG_COLUMNS)
_ROW = _NCOL + 2  # + the AFC estimate (right, left)
# A row written with struct.pack_into costs a third of a numpy row assignment (log[k] = tuple),
# which converts each float through numpy's generic sequence path.
_PACK = struct.Struct(f"={_ROW}d")
_ROW_BYTES = _PACK.size
_CHUNK = 4096
# Solves of the algebraic AFC loop within one step at most (Newton iterations on a plant whose
# response is affine only piecewise, MuJoCo's); past them the run ends, unsolved.
ALGEBRAIC_SOLVES = 8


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


class _PythonSteps:
    """Steps k0..k1-1 in Python, for any plant and controller (the reference the compiled loop
    matches)."""

    def __init__(self, plant, controller, ref: np.ndarray, dist: np.ndarray, sensors,
                 buf: np.ndarray, max_error: float) -> None:
        self.plant, self.controller, self.sensors = plant, controller, sensors
        self.ref, self.dist, self.max_error = ref, dist, max_error
        self.mem = memoryview(buf).cast("B")  # pack_into writes the doubles straight into buf
        self.k = 0
        # The logged extras, resolved once: read per step where the controller has them all,
        # NaN where it has none, looked up with a default otherwise (controllers/base.py).
        self.extras = _extras(controller)

    def __call__(self, k0: int, k1: int) -> str | None:
        """None if steps k0..k1-1 all ran; otherwise why the run diverged at step self.k."""
        pack, mem = _PACK.pack_into, self.mem
        plant, controller, sensors = self.plant, self.controller, self.sensors
        o = plant.obs
        step_plant, step_ctrl, health = plant.step, controller.step, plant.health
        # The algebraic AFC loop: the plant's response at the instant, solved against (again
        # where the plant has a `refine` and its response did not hold), then the step it began.
        respond = refine = None
        if algebraic(controller):
            respond, step_plant = plant.respond, plant.step_responded
            refine, resolve = getattr(plant, "refine", None), controller.resolve
        extras, nan = self.extras, math.nan
        noisy = sensors.active
        ba, bt = (sensors.ba, sensors.bt) if noisy else (0.0, 0.0)
        max_error = self.max_error
        refs = self.ref[k0:k1].tolist()
        dists = self.dist[k0:k1].tolist()
        noise = (sensors.chunk(k0, k1) if noisy else None) or [None] * (k1 - k0)
        # self.k is set once, on the way out (a return, the end, or an exception in a step):
        # not an attribute store per step.
        k = k0
        try:
            for k, rk, (dr, dl), nz in zip(range(k0, k1), refs, dists, noise, strict=True):
                if respond is not None:
                    respond(dr, dl)
                tr, tl = step_ctrl(o, rk)
                if refine is not None:
                    solves = 1
                    while not refine(tr, tl):
                        if solves == ALGEBRAIC_SOLVES:
                            return unsolved()
                        tr, tl = resolve()
                        solves += 1
                if extras is _ALL:
                    pack(mem, k * _ROW_BYTES, o.t, o.px, o.py, o.x, o.y, o.phi, o.wr, o.wl,
                         tr, tl, dr, dl, controller.inertia_r, controller.inertia_l,
                         controller.estimate_r, controller.estimate_l)
                elif extras is _NONE:
                    pack(mem, k * _ROW_BYTES, o.t, o.px, o.py, o.x, o.y, o.phi, o.wr, o.wl,
                         tr, tl, dr, dl, nan, nan, nan, nan)
                else:
                    pack(mem, k * _ROW_BYTES, o.t, o.px, o.py, o.x, o.y, o.phi, o.wr, o.wl,
                         tr, tl, dr, dl, *(getattr(controller, a, nan) for a in _EXTRAS))
                step_plant(tr, tl, dr, dl)
                if noisy:
                    # Sensors.apply, inlined (same operations in the same order).
                    if nz is not None:
                        o.ar += nz[0]
                        o.al += nz[1]
                        o.tr += nz[2]
                        o.tl += nz[3]
                    o.ar += ba
                    o.al += ba
                    o.tr += bt
                    o.tl += bt
                why = health()
                if why is None and not (abs(rk[0] - o.px) <= max_error
                                        and abs(rk[1] - o.py) <= max_error):
                    why = too_far(max_error)
                if why is not None:
                    return why
            return None
        finally:
            self.k = k


# What the loop logs of a controller besides its torques, where it has them (controllers/base.py).
_EXTRAS = ("inertia_r", "inertia_l", "estimate_r", "estimate_l")
_ALL, _NONE, _SOME = "all", "none", "some"


def _extras(controller) -> str:
    have = [hasattr(controller, a) for a in _EXTRAS]
    return _ALL if all(have) else _NONE if not any(have) else _SOME


def algebraic(controller) -> bool:
    """Whether the controller closes its AFC loop algebraically (it reads the plant's
    acceleration response: controllers/tracking.py)."""
    return bool(getattr(controller, "needs_response", False))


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


def unsolved() -> str:
    """The reason of a run whose algebraic AFC loop found no torques within the step."""
    return (f"the algebraic AFC loop did not converge in {ALGEBRAIC_SOLVES} Newton iterations "
            "(the wheels' response to their torques changes at each: a contact slips)")


def step_time(k: int, dt: float) -> float:
    """The start of step k, k dt, as its shortest decimal: 9 * 0.001 is 0.009000000000000001,
    which metrics.json and sweep.csv would print as such."""
    return float(f"{k * dt:.15g}")


def too_far(max_error: float) -> str:
    """The reason of a run stopped by divergence.max_error."""
    return f"tracking error beyond divergence.max_error={max_error:g} m"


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
    buf = np.full((n, _ROW), np.nan)
    controller.reset()
    wire_response(plant, controller)
    fast = None
    t0 = time.perf_counter()
    if compiled:
        from wmr_mj.compiled_loop import compile_loop

        fast = compile_loop(plant, controller, sensors, ref, dist, buf, max_error)
    compile_s = time.perf_counter() - t0 if fast is not None else 0.0
    steps = fast if fast is not None else _PythonSteps(
        plant, controller, ref, dist, sensors, buf, max_error)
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
    if fast is not None:
        fast.sync()
    k = steps.k
    if status == "diverged" and reason == unsolved():
        # Step k found no torques, so it has no row: the Python loop writes none, the compiled
        # one had begun it (after sync, which reads the IN of step k from it).
        buf[k] = np.nan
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
