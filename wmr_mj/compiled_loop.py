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
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

from wmr_mj.body import Steps, algebraic, bind, controller_kernel, too_far

# OBS, K: the observation array's layout and its step slot, for callers.
from wmr_mj.schema import DONE, OBS, ROW, UNHEALTHY, K  # noqa: F401


def _no_compile() -> bool:
    return os.environ.get("WMR_MJ_NO_COMPILE", "") not in ("", "0")


def _component_kernels(plant: Any, sensors: Any) -> tuple[Any, Any] | None:
    """The plant's and the sensor model's compiled kernels, or None where a body cannot be
    compiled (either has none, WMR_MJ_NO_COMPILE=1, or the kernels do not load)."""
    if _no_compile():
        return None
    make = getattr(plant, "kernel", None)
    pk = make(True) if make is not None else None
    sense = sensors.kernel() if hasattr(sensors, "kernel") else None
    if pk is None or sense is None or not _kernels_available():
        return None
    return pk, sense


def compile_loop(plant: Any, controller: Any, sensors: Any, ref: np.ndarray, dist: np.ndarray,
                 buf: np.ndarray, max_error: float) -> Steps | None:
    """The compiled steps for this run, or None where the Python loop must run it."""
    if _no_compile():
        return None
    ck = controller_kernel(controller)
    found = _component_kernels(plant, sensors) if ck is not None else None
    if found is None:
        return None
    pk, sense = found
    alg = algebraic(controller)
    fn = _compiled_body(pk, sense, ck[0], ck[1], alg)
    steps = Steps(fn, plant, pk, controller, ck, sensors, ref, dist, buf, max_error, True)
    # Compile (or load the cache) now with a zero-step chunk: inside run_loop, whose handler
    # takes ValueError for a diverged run, a compile error would pass for one.
    steps(0, 0)
    _enter(steps)
    return steps


def _enter(steps: Steps) -> None:
    from wmr_mj import kernels

    steps.enter(kernels.entry_point(steps.fn, (0, 0, 0, *steps.arguments())))


def compile_callback(plant: Any, controller: Any, sensors: Any, ref: np.ndarray,
                     dist: np.ndarray, buf: np.ndarray, max_error: float) -> Steps | None:
    """For a controller without a kernel (compile_loop gives None): the compiled steps that
    call its step(obs, ref) back in Python once a step (wmr_mj/callback.py), every other part
    compiled; None where the Python loop must run it (the plant or the sensor model has no
    compiled kernel, the controller closes the algebraic AFC loop, WMR_MJ_NO_COMPILE=1, or the
    kernels do not load). The same bits as the Python loop."""
    found = None if algebraic(controller) else _component_kernels(plant, sensors)
    if found is None:
        return None
    pk, sense = found
    from wmr_mj import kernels
    from wmr_mj.callback import CallbackSteps

    fn = _compiled_body(pk, sense, kernels.call_controller, None, False)
    steps = CallbackSteps(fn, plant, pk, controller, sensors, ref, dist, buf, max_error)
    steps(0, 0)  # as compile_loop's
    _enter(steps)
    return steps


def _compiled_body(pk: Any, sense: Any, control: Any, resolve: Any, alg: bool,
                   one_step: bool = False) -> Any:
    """The loop body bound to these kernels, compiled (or loaded from numba's cache); with
    `one_step`, kernels.one_step around it."""
    from wmr_mj import kernels

    body, parts = bind(pk, sense, control, resolve, alg)
    key = tuple(f"{getattr(f, '__module__', '')}.{getattr(f, '__qualname__', f)}"
                for f in parts) + (alg,)
    fn = kernels.compile_body(body, parts, key)
    return kernels.compile_one_step(fn, parts, key) if one_step else fn


def compile_laser(kernel: Callable, args: tuple) -> Callable[[int], int] | None:
    """`cast(i)`: a laser's kernel (wmr_mj/laser_kernel.py) compiled, on `args` (all its
    arguments after i, a MuJoCo model and data as their addresses) held once; None where the
    compiled loop is unavailable (WMR_MJ_NO_COMPILE=1, the kernels do not load). The
    arguments' arrays are kept until `cast` is dropped."""
    if _no_compile() or not _kernels_available():
        return None
    from wmr_mj import kernels

    fn = kernels.compile_held(kernel, (f"laser.{kernel.__qualname__}",))
    address, proto, buffer = kernels.hold(args)
    fn(0, address, proto)  # compiles or loads the cache now (a scan into row 0, cast again)
    entry = kernels.entry_point(fn, (0, address, proto))

    def cast(i: int) -> int:
        return entry(i, address, proto)

    weakref.finalize(cast, kernels.release, address, proto, buffer)
    return cast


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


def compile_one_step(plant: Any, sensors: Any, ref: np.ndarray, dist: np.ndarray,
                     max_error: float) -> Callable[[int, float, float], str | None] | None:
    """For an environment handed its torques one step at a time (wmr_mj/gym_env.py): `step(k,
    tau_r, tau_l)`, step k of the loop body compiled with these torques (stepper.given_torques:
    plant step with dist[k], sensor model, health check, error bound against ref[k]), which
    leaves the observation in `plant.obs` and gives None or why the run diverged there; None
    where the plant or the sensor model has no compiled kernel, WMR_MJ_NO_COMPILE=1, or the
    kernels do not load. The same bits as stepper.Stepper, the body run as Python.

    Starts from the plant's current state; the plant's own (Python) observation array is left
    as the steps leave it at each divergence and by `step.sync()`."""
    found = _component_kernels(plant, sensors)
    if found is None:
        return None
    pk, sense = found
    from wmr_mj import kernels
    from wmr_mj.stepper import given_torques

    one = _compiled_body(pk, sense, given_torques, None, False, one_step=True)
    py = plant.kernel(False)
    pk.obs[:] = py.obs
    u = np.zeros(2)
    noise = sensors.noise
    # One log row, rewritten each step (the environment keeps no log): each call runs the
    # body's steps 0..0 with its tables offset by -k, so that its row 0 is the tables' row k.
    args = (pk.constants, pk.state, pk.obs, pk.response, sensors.constants, u, None,
            np.full(4, np.nan), np.ascontiguousarray(ref, dtype=float),
            np.ascontiguousarray(dist, dtype=float),
            np.zeros((0, 4)) if noise is None else noise, np.full(ROW, np.nan),
            float(max_error), np.zeros(1, dtype=np.int64))
    # The arguments unboxed once (kernels.hold), not at each call: converting them costs more
    # than the step's own arithmetic. Released when `step` is dropped.
    address, proto, buffer = kernels.hold(args)
    one(0, 0, address, proto)  # compiles or loads the cache now, as compile_loop
    # The compiled function's own entry point, past the dispatcher's type resolution: the
    # arguments' types are these, every call.
    call = kernels.entry_point(one, (0, 0, address, proto))
    torques, read, load = memoryview(u), pk.obs.tolist, plant.obs.load

    def sync() -> None:
        py.obs[:] = read()

    def step(k: int, tau_r: float, tau_l: float) -> str | None:
        torques[0] = tau_r
        torques[1] = tau_l
        code = call(k, 1, address, proto)
        load(read())
        if code == DONE:
            return None
        sync()  # the plant's health() reads its own observation
        if code == UNHEALTHY:
            return plant.health() or "non-finite state"
        return too_far(max_error)

    step.sync = sync  # type: ignore[attr-defined]
    weakref.finalize(step, kernels.release, address, proto, buffer)
    return step
