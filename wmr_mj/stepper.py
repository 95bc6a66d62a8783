"""One step of the loop body at a time, with the wheel torques given: what an environment that
is handed its actions (a Gymnasium environment's `step`) runs, the very body a run does
(wmr_mj/body.py), so that the same torques give the same bits as `run_loop`.

    stepper = Stepper(parts.plant, parts.sensors, parts.ref, parts.dist)
    stepper.plant.obs                     # the observation before step 0
    why = stepper.step(tau_r, tau_l)      # None, or why the run diverged at that step
    stepper.k, stepper.log                # steps taken; their rows (schema.LOG_COLUMNS)
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np

from wmr_mj.body import Steps, bind
from wmr_mj.jitable import jitable
from wmr_mj.schema import LOG_COLUMNS, ROW


@jitable
def given_torques(c, s, ob, ref, resp, x) -> tuple[float, float]:
    """The controller kernel of a Stepper: the torques it was handed, c = [tau_r, tau_l]."""
    return c[0], c[1]


class _Given:
    """The controller of a Stepper, to the kernel contract: no state, the torques as constants."""

    needs_response = False

    def __init__(self) -> None:
        self.constants = np.zeros(2)
        self.state = np.zeros(0)

    def kernel(self):
        return given_torques


class Stepper:
    """Steps a plant one control step at a time through the loop body: the given torques, the
    step's disturbance `dist[k]`, the sensor model, the health check and the error bound against
    `ref[k]`, and the step's log row. `compiled` runs the body compiled (worth its compilation
    for long episodes only: each step is one call into it); by default it runs as Python."""

    def __init__(self, plant: Any, sensors: Any, ref: np.ndarray, dist: np.ndarray,
                 max_error: float = math.inf, compiled: bool = False) -> None:
        self.plant, self.n = plant, len(ref)
        self._given = _Given()
        self._buf = np.full((self.n, ROW), np.nan)
        pk = None
        fn = None
        if compiled:
            pk = plant.kernel(True)
            from wmr_mj import kernels

            body, parts = bind(pk, sensors.kernel(), given_torques, None, False)
            fn = kernels.compile_body(body, parts, tuple(
                f"{f.__module__}.{f.__qualname__}" for f in parts) + (False,))
        else:
            pk = plant.kernel(False)
            fn, _ = bind(pk, sensors.kernel(), given_torques, None, False)
        self._steps = Steps(fn, plant, pk, self._given, (given_torques, None), sensors, ref,
                            dist, self._buf, max_error, compiled)
        self.k = 0
        self._stepping = getattr(plant, "stepping", contextlib.nullcontext)

    def step(self, tau_r: float, tau_l: float) -> str | None:
        """Step k with these torques: None, or why the run diverged there (the plant's
        observation is then as the step left it). Refused past the tables' end."""
        if self.k >= self.n:
            raise IndexError(f"step {self.k}: the reference and disturbance tables have "
                             f"{self.n} steps")
        u = self._given.constants
        u[0], u[1] = tau_r, tau_l
        k = self.k
        with self._stepping():
            why = self._steps(k, k + 1)
        self._steps.sync()
        self.k = k + 1
        return why

    @property
    def log(self) -> np.ndarray:
        """The rows of the steps taken, LOG_COLUMNS (the estimate columns are not the
        Stepper's)."""
        return self._buf[:self.k, :len(LOG_COLUMNS)]
