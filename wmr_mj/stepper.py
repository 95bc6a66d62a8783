"""One step of the loop body at a time, with the wheel torques given: what an environment that
is handed its actions (a Gymnasium environment's `step`) runs, the very body a run does
(wmr_mj/body.py, as Python), so that the same torques give the same bits as `run_loop`.

    stepper = Stepper(parts.plant, parts.sensors, parts.ref, parts.dist)
    with parts.plant.stepping():          # MuJoCo's warnings kept for the health check
        why = stepper.step(tau_r, tau_l)  # None, or why the run diverged at that step
    parts.plant.obs                       # the observation after it
    stepper.k, stepper.log                # steps taken; their rows (schema.LOG_COLUMNS)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wmr_mj.body import bind, too_far, unsolved
from wmr_mj.jitable import jitable
from wmr_mj.schema import DONE, LOG_COLUMNS, ROW, TOO_FAR, UNHEALTHY

_CHUNK = 4096


@jitable
def given_torques(c, s, ob, ref, resp, x) -> tuple[float, float]:
    """The controller kernel of a Stepper: the torques it was handed, c = [tau_r, tau_l]."""
    return c[0], c[1]


class Stepper:
    """Steps a plant one control step at a time through the loop body: the given torques, the
    step's disturbance `dist[k]`, the sensor model, the health check and the error bound against
    `ref[k]`, and the step's log row. Step within the plant's `stepping()` block where it has
    one, as run_loop does (MuJoCo's warnings are then kept for the health check, not
    printed)."""

    def __init__(self, plant: Any, sensors: Any, ref: np.ndarray, dist: np.ndarray,
                 max_error: float = math.inf) -> None:
        self.plant, self.sensors, self.n = plant, sensors, len(ref)
        self._ref, self._dist, self.max_error = ref, dist, float(max_error)
        self._buf = np.full((self.n, ROW), np.nan)
        self._mem = memoryview(self._buf).cast("B")
        self._pk = pk = plant.kernel(False)
        self._fn, _ = bind(pk, sensors.kernel(), given_torques, None, False)
        self._u = [0.0, 0.0]
        self._x = [math.nan] * 4
        self._pos = [0]
        self._c0 = -_CHUNK  # the first step of the tables' chunk below
        self._tables: tuple[Any, Any, Any] = ([], [], None)
        self.k = 0

    def step(self, tau_r: float, tau_l: float) -> str | None:
        """Step k with these torques: None, or why the run diverged there (the plant's
        observation is then as the step left it). Refused past the tables' end."""
        k = self.k
        if k >= self.n:
            raise IndexError(f"step {k}: the reference and disturbance tables have {self.n} "
                             "steps")
        if k - self._c0 >= _CHUNK:
            # Rows as Python floats a chunk at a time, as the Python loop reads them.
            k1 = min(self.n, k + _CHUNK)
            self._c0 = k
            self._tables = (self._ref[k:k1].tolist(), self._dist[k:k1].tolist(),
                            self.sensors.chunk(k, k1))
        u = self._u
        u[0], u[1] = tau_r, tau_l
        pk = self._pk
        ref, dist, noise = self._tables
        code = self._fn(k, k + 1, self._c0, pk.constants, pk.state, pk.obs, pk.response,
                        self.sensors.constants, u, None, self._x, ref, dist, noise, self._mem,
                        self.max_error, self._pos)
        self.plant.obs.load(pk.obs)
        self.k = k + 1
        if code == DONE:
            return None
        if code == UNHEALTHY:
            return self.plant.health() or "non-finite state"
        return too_far(self.max_error) if code == TOO_FAR else unsolved()

    @property
    def log(self) -> np.ndarray:
        """The rows of the steps taken, LOG_COLUMNS (the estimate columns are not the
        Stepper's)."""
        return self._buf[:self.k, :len(LOG_COLUMNS)]
