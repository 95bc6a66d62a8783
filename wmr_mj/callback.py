"""A controller that offers only reset() and step(obs, ref), called from the compiled loop body:
the plant's, the sensor model's, the log's and the health check's kernels run compiled, and the
body's controller kernel (kernels.call_controller) calls back into Python once a step for the
controller's torques, through a C function pointer (ctypes).

Per step the Python side does only what the controller needs: the observation read from the
array the compiled plant kernel writes, the step's reference row, the controller's own step and
its logged extras. An exception in the controller (KeyboardInterrupt included) cannot cross the
C frames: it is kept here, the compiled body stops at that step before the plant steps, and
`CallbackSteps` raises it again, so a run ends as it would in the Python loop.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import numpy as np

from wmr_mj.body import Steps
from wmr_mj.schema import EXTRAS

# int64 callback(void): 0 when the torques are in place, 1 when the controller raised.
_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int64)


class CallbackSteps(Steps):
    """The compiled steps of a run whose controller has no kernel: `fn` is the loop body
    compiled with kernels.call_controller, whose constants are the callback's address and whose
    state holds the torques the callback leaves."""

    def __init__(self, fn: Any, plant: Any, pk: Any, controller: Any, sensors: Any,
                 ref: np.ndarray, dist: np.ndarray, buf: np.ndarray, max_error: float) -> None:
        super().__init__(fn, plant, pk, controller, None, sensors, ref, dist, buf, max_error,
                         True)
        self.cs = np.zeros(2)  # the torques of the step, as the callback leaves them
        self._error: list[BaseException] = []
        self._start, call = _callback(controller, plant.obs, pk.obs, self.cs, self.x,
                                      self._error)
        self._call = _CALLBACK(call)  # kept alive while the compiled body may call it
        self.cc = (ctypes.cast(self._call, ctypes.c_void_p).value,)

    def __call__(self, k0: int, k1: int) -> str | None:
        # Rows as Python floats a chunk at a time (the Python loop's), from the table the
        # compiled body reads: a scan's rewrite of rows k0 on is seen by both.
        self._start(self.tables[0][k0:k1].tolist())
        try:
            return super().__call__(k0, k1)
        except RuntimeError:
            if not self._error:
                raise
            e = self._error.pop()
            raise e from None


def _callback(controller: Any, obs: Any, ob: np.ndarray, tau: np.ndarray, x: np.ndarray,
              error: list[BaseException]) -> tuple[Any, Any]:
    """`start(rows)`, which hands the callback the reference rows of a chunk, and the callback:
    the observation array into `obs`, the controller's step on it and the next row, its torques
    into `tau` and its logged extras into `x` (NaN where it has none, as body.python_control).
    Everything it reads per step is a local of this closure."""
    have = [hasattr(controller, a) for a in EXTRAS]
    every, some = all(have), any(have) and not all(have)
    step, load, read, c, nan = controller.step, obs.load, ob.tolist, controller, math.nan
    out, ext = memoryview(tau), memoryview(x)
    rows: Any = iter(()).__next__

    def start(chunk: list[list[float]]) -> None:
        nonlocal rows
        rows = iter(chunk).__next__

    def call() -> int:
        try:
            load(read())
            out[0], out[1] = step(obs, rows())
            if every:
                ext[0], ext[1], ext[2], ext[3] = (c.inertia_r, c.inertia_l, c.estimate_r,
                                                  c.estimate_l)
            elif some:
                ext[0], ext[1], ext[2], ext[3] = (getattr(c, a, nan) for a in EXTRAS)
            return 0
        except BaseException as e:  # noqa: BLE001 (raised again by CallbackSteps)
            error.append(e)
            return 1

    return start, call
