"""The sensor model between plant and controller: optional seeded Gaussian noise and a bias on
the measured wheel accelerations and torques (the AFC's two sensors). Off by default.

The noise is drawn once per run for every step (no random-number call in the hot loop), from a
generator seeded by the scenario, so a run repeats exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from wmr_mj.jitable import jitable
from wmr_mj.schema import AL, AR, OBS, TL, TR

SENSOR_DEFAULTS: dict[str, Any] = {
    "accel_noise_std": 0.0,   # rad/s^2
    "accel_bias": 0.0,        # rad/s^2
    "torque_noise_std": 0.0,  # N m
    "torque_bias": 0.0,       # N m
    # The laser range finder (wmr_mj/laser.py): { rays, fov, range, rate }; empty: none.
    "laser": {},
}


class Sensors:
    def __init__(self, spec: dict[str, Any], n_steps: int, seed: int) -> None:
        self.spec = dict(spec)
        sa, st = float(spec["accel_noise_std"]), float(spec["torque_noise_std"])
        self.ba, self.bt = float(spec["accel_bias"]), float(spec["torque_bias"])
        self.active = bool(sa or st or self.ba or self.bt)
        if sa or st:
            rng = np.random.default_rng(seed)
            noise = rng.standard_normal((n_steps, 4)) * np.array([sa, sa, st, st])
            self._noise = noise
        else:
            self._noise = None

    @property
    def noise(self) -> np.ndarray | None:
        """The noise of every step, (n, 4): accel r, l, torque r, l (None without noise)."""
        return self._noise

    def release(self) -> None:
        """Drop the noise table once the run is over (it is as long as the run)."""
        self._noise = None

    def chunk(self, k0: int, k1: int) -> list[list[float]] | None:
        """Noise rows for steps k0..k1-1 as Python floats (None without noise)."""
        return None if self._noise is None else self._noise[k0:k1].tolist()

    def apply(self, o: Any, row: list[float] | None) -> None:
        """The sensor model on an Observation `o` after a step, with its noise row (None: no
        noise that step): apply_sensors on its fields."""
        ob = [getattr(o, f) for f in OBS]
        apply_sensors((self.active, row is not None, self.ba, self.bt), (row,), 0, ob)
        o.load(ob)

    def kernel(self) -> Callable[..., None]:
        """The sensor model's step, `apply_sensors` (docs/api.md, the kernel contract)."""
        return apply_sensors

    @property
    def constants(self) -> tuple[bool, bool, float, float]:
        """apply_sensors' constants: whether the model acts at all, whether it has noise, and
        the biases (accelerations, torques)."""
        return (self.active, self._noise is not None, self.ba, self.bt)


@jitable
def apply_sensors(c, noise, i: int, ob) -> None:
    """The sensor model on the observation array `ob` (wmr_mj/schema.py) after a step: the noise
    row `noise[i]` (accel r, l, torque r, l), then the biases. c = Sensors.constants."""
    if c[0]:
        if c[1]:
            nz = noise[i]
            ob[AR] += nz[0]
            ob[AL] += nz[1]
            ob[TR] += nz[2]
            ob[TL] += nz[3]
        ob[AR] += c[2]
        ob[AL] += c[2]
        ob[TR] += c[3]
        ob[TL] += c[3]
