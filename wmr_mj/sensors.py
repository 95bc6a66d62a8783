"""The sensor model between plant and controller: optional seeded Gaussian noise and a bias on
the measured wheel accelerations and torques (the AFC's two sensors). Off by default.

The noise is drawn once per run for every step (no random-number call in the hot loop), from a
generator seeded by the scenario, so a run repeats exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wmr_mj.plants.base import Observation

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

    def apply(self, o: Observation, row: list[float] | None) -> None:
        if row is not None:
            o.ar += row[0]
            o.al += row[1]
            o.tr += row[2]
            o.tl += row[3]
        o.ar += self.ba
        o.al += self.ba
        o.tr += self.bt
        o.tl += self.bt
