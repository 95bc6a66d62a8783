"""The control loop's body, written once: `chunk` runs steps k0..k1-1 of a run by calling the
components' kernels (docs/api.md, "Fast controllers: the kernel contract"). The compiled loop is
numba's compilation of it (wmr_mj/compiled_loop.py, wmr_mj/kernels.py); the Python loop runs it
as it is, with the components' arguments in their Python form and, for a controller that offers
only reset() and step(obs, ref), a kernel that calls its step.

Per step: the plant's acceleration response (the algebraic AFC loop only), one controller
call, the algebraic loop's Newton iterations, one log row, one plant step, the sensor model,
one health check (so that a divergence is dated to the control step it happened in) and the
error bound.

`chunk`'s globals name the components' functions (`bind` gives it those of one run): numba
freezes globals when it compiles, so each combination of components is its own compiled body.
"""

from __future__ import annotations

import math
import struct
import types
from collections.abc import Callable
from typing import Any

import numpy as np

from wmr_mj.jitable import jitable
from wmr_mj.schema import (
    ALGEBRAIC_SOLVES,
    DONE,
    EXTRAS,
    OBS,
    PX,
    PY,
    ROW,
    TOO_FAR,
    UNHEALTHY,
    UNSOLVED,
    K,
    log_row,
)


def chunk(k0, k1, off, pc, ps, ob, resp, sc, cc, cs, x, ref, dist, noise, buf, max_error,
          pos):
    """Steps k0..k1-1; returns schema.DONE or why it stopped at step pos[K].

    pc, ps: the plant kernel's constants and state, ob its observation array, resp its
    response; sc the sensor model's constants; cc, cs the controller kernel's constants and
    state, x its logged extras (schema.EXTRAS); ref, dist, noise the per-step tables, row
    k - off for step k; buf the log (write_row)."""
    for k in range(k0, k1):
        pos[K] = k
        i = k - off
        d_row = dist[i]
        dr = d_row[0]
        dl = d_row[1]
        if ALGEBRAIC:
            plant_respond(pc, ps, ob, dr, dl, resp)  # noqa: F821 (bound by `bind`)
        rk = ref[i]
        tr, tl = control(cc, cs, ob, rk, resp, x)  # noqa: F821
        if ALGEBRAIC:
            solves = 1
            while not plant_refine(pc, ps, tr, tl, resp):  # noqa: F821
                if solves == ALGEBRAIC_SOLVES:
                    return UNSOLVED
                tr, tl = resolve(cc, cs, resp, x)  # noqa: F821
                solves += 1
        write_row(buf, k, log_row(ob, tr, tl, dr, dl, x))
        if ALGEBRAIC:
            plant_step_responded(pc, ps, ob, tr, tl, dr, dl)  # noqa: F821
        else:
            plant_step(pc, ps, ob, tr, tl, dr, dl)  # noqa: F821
        sense(sc, noise, i, ob)  # noqa: F821
        if not plant_health(pc, ps, ob):  # noqa: F821
            return UNHEALTHY
        if not (abs(rk[0] - ob[PX]) <= max_error and abs(rk[1] - ob[PY]) <= max_error):
            return TOO_FAR
    return DONE


ALGEBRAIC = False
_ROW = struct.Struct(f"={ROW}d")


def write_row(buf, k: int, row: tuple) -> None:
    """Row k of the log: `buf` is its bytes (a memoryview) where the body runs as Python, where a
    row written with struct.pack_into costs a third of its values stored one by one; compiled,
    the flat float64 log, stored value by value (wmr_mj/kernels.py)."""
    _ROW.pack_into(buf, k * _ROW.size, *row)


@jitable
def no_respond(c, s, ob, dist_r, dist_l, resp) -> None:
    """Where the algebraic AFC loop is not closed: never called."""


@jitable
def no_refine(c, s, tau_r, tau_l, resp) -> bool:
    """Where the algebraic AFC loop is not closed: never called."""
    return True


@jitable
def no_resolve(c, s, resp, x) -> tuple[float, float]:
    """Where the algebraic AFC loop is not closed: never called."""
    return 0.0, 0.0


def bind(plant_kernel: Any, sense: Callable, control: Callable, resolve: Callable | None,
         algebraic: bool) -> tuple[types.FunctionType, tuple[Callable, ...]]:
    """`chunk` with its globals bound to these components' functions, and those functions."""
    pk = plant_kernel
    names = {
        "plant_step": pk.step, "plant_health": pk.health, "sense": sense, "control": control,
        "plant_respond": pk.respond if algebraic else no_respond,
        "plant_refine": pk.refine if algebraic else no_refine,
        "plant_step_responded": pk.step_responded if algebraic else pk.step,
        "resolve": resolve if algebraic else no_resolve,
        "ALGEBRAIC": bool(algebraic),
    }
    fn = types.FunctionType(chunk.__code__, {**globals(), **names}, "chunk")
    fn.__module__, fn.__qualname__, fn.__doc__ = __name__, "chunk", chunk.__doc__
    return fn, tuple(v for k, v in names.items() if k != "ALGEBRAIC")


def unsolved() -> str:
    """The reason of a run whose algebraic AFC loop found no torques within the step."""
    return (f"the algebraic AFC loop did not converge in {ALGEBRAIC_SOLVES} Newton iterations "
            "(the wheels' response to their torques changes at each: a contact slips)")


def too_far(max_error: float) -> str:
    """The reason of a run stopped by divergence.max_error."""
    return f"tracking error beyond divergence.max_error={max_error:g} m"


def algebraic(controller: Any) -> bool:
    """Whether the controller closes its AFC loop algebraically (it reads the plant's
    acceleration response: controllers/tracking.py)."""
    return bool(getattr(controller, "needs_response", False))


def controller_kernel(controller: Any) -> tuple[Callable, Callable | None] | None:
    """The controller's kernel and, for the algebraic AFC loop, its resolve kernel; None where
    it has none. A kernel must be declared by the controller's own class: a subclass inherits
    its parent's kernel, which may no longer match a step it overrides."""
    if "kernel" not in type(controller).__dict__:
        return None
    step = controller.kernel()
    if step is None:
        return None
    resolve = controller.resolve_kernel() if algebraic(controller) else None
    if algebraic(controller) and resolve is None:
        return None
    return step, resolve


_ALL, _NONE, _SOME = "all", "none", "some"


def python_control(controller: Any, obs: Any) -> tuple[Callable, Callable]:
    """A kernel for a controller that offers only step(obs, ref) (and resolve()): it reads the
    observation array into `obs` and calls the controller's own methods; its logged extras are
    read from its attributes, NaN where it has none (controllers/base.py)."""
    have = [hasattr(controller, a) for a in EXTRAS]
    extras = _ALL if all(have) else _NONE if not any(have) else _SOME
    step, load, nan, c = controller.step, obs.load, math.nan, controller

    def control(cc, cs, ob, rk, resp, x):
        load(ob)
        tau = step(obs, rk)
        if extras is _ALL:
            x[0], x[1], x[2], x[3] = c.inertia_r, c.inertia_l, c.estimate_r, c.estimate_l
        elif extras is _SOME:
            x[0], x[1], x[2], x[3] = (getattr(c, a, nan) for a in EXTRAS)
        return tau

    def resolve(cc, cs, resp, x):
        tau = c.resolve()
        if extras is not _NONE:
            x[2], x[3] = getattr(c, "estimate_r", nan), getattr(c, "estimate_l", nan)
        return tau

    return control, resolve


class Steps:
    """Steps k0..k1-1 of one run through the body, compiled (`fn` numba's) or as Python; the
    components' state lives in their own memory, and `sync` leaves the plant's observation and
    the controller's state and extras as the run left them."""

    def __init__(self, fn: Callable, plant: Any, pk: Any, controller: Any,
                 ck: tuple[Callable, Callable | None] | None, sensors: Any, ref: np.ndarray,
                 dist: np.ndarray, buf: np.ndarray, max_error: float, compiled: bool) -> None:
        self.fn, self.plant, self.pk, self.controller = fn, plant, pk, controller
        # The plant's current observation and response: its Python kernel's (PlantKernel).
        self.py = plant.kernel(False) if compiled else pk
        if self.py is not pk:
            pk.obs[:] = self.py.obs
            pk.response[:] = self.py.response
        self.sensors, self.compiled = sensors, compiled
        self.max_error = float(max_error)
        extras = [float(getattr(controller, a, math.nan)) for a in EXTRAS]
        state = controller.state if ck is not None else None
        if compiled:
            self.x = np.array(extras)
            self.pos = np.zeros(1, dtype=np.int64)
            # A state already a float64 array is updated in place; any other is copied in
            # and, by sync, back.
            self.cs = (state if isinstance(state, np.ndarray) and state.dtype == np.float64
                       else np.array(state, dtype=float))
            noise = sensors.noise
            self.tables = (np.ascontiguousarray(ref, dtype=float),
                           np.ascontiguousarray(dist, dtype=float),
                           np.zeros((0, 4)) if noise is None else noise)
            self.buf = buf.reshape(-1)
        else:
            self.x, self.pos, self.cs = extras, [0], state
            self.ref, self.dist = ref, dist
            self.buf = memoryview(buf).cast("B")
        self.cc = controller.constants if ck is not None else None
        self.sc = sensors.constants
        self.contract = ck is not None
        self._entry: Callable | None = None  # set by `enter`

    def arguments(self) -> tuple:
        """The compiled body's arguments after k0, k1 and the tables' offset (0)."""
        pk = self.pk
        ref, dist, noise = self.tables
        return (pk.constants, pk.state, pk.obs, pk.response, self.sc, self.cc, self.cs, self.x,
                ref, dist, noise, self.buf, self.max_error, self.pos)

    def enter(self, entry: Callable) -> None:
        """Call the compiled body through `entry`, its entry point for `arguments()`' types
        (wmr_mj/compiled_loop.py): a run that returns to Python often (a laser's scans) pays
        for each chunk's call, which past the dispatcher and on arguments gathered once is a
        fraction of a call through it."""
        self._args, self._entry = self.arguments(), entry

    def __call__(self, k0: int, k1: int) -> str | None:
        """None if steps k0..k1-1 all ran; otherwise why the run diverged at step self.k."""
        if self._entry is not None:
            code = self._entry(k0, k1, 0, *self._args)
        else:
            pk = self.pk
            if self.compiled:
                ref, dist, noise = self.tables
                off = 0
            else:
                # Rows as Python floats a chunk at a time: indexing numpy element by element
                # costs more than the arithmetic.
                ref, dist = self.ref[k0:k1].tolist(), self.dist[k0:k1].tolist()
                noise, off = self.sensors.chunk(k0, k1), k0
            code = self.fn(k0, k1, off, pk.constants, pk.state, pk.obs, pk.response, self.sc,
                           self.cc, self.cs, self.x, ref, dist, noise, self.buf,
                           self.max_error, self.pos)
        if code == DONE:
            return None
        if code == UNHEALTHY:
            self.sync()  # the plant's health() reads its observation
            return self.plant.health() or "non-finite state"
        if code == TOO_FAR:
            return too_far(self.max_error)
        return unsolved()

    @property
    def k(self) -> int:
        """The step being run when the chunk returned (or raised)."""
        return int(self.pos[K])

    def sync(self) -> None:
        """The plant's observation, the controller's state (where a compiled run held a copy)
        and its logged extras, as the run left them."""
        if self.py is not self.pk:
            self.py.obs[:] = self.pk.obs.tolist()
            self.py.response[:] = self.pk.response.tolist()
        self.plant.obs.load(self.py.obs)
        if not self.contract:
            return  # a controller run by its own step() holds its own state
        c = self.controller
        if self.compiled and self.cs is not c.state:
            c.state[:] = self.cs.tolist()
        for a, v in zip(EXTRAS, list(self.x), strict=True):
            if hasattr(c, a):
                setattr(c, a, float(v))


__all__ = ["OBS", "Steps", "bind", "chunk", "controller_kernel", "python_control"]
