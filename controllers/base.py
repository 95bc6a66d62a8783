"""The controller interface and the registry of named schemes.

A controller turns one observation (what the sensors give) and one reference sample of P into
two wheel torques. It never sees the plant or the injected disturbance.

Any object with this interface runs: `run_loop` steps it in Python. The built-in cascade
(controllers/tracking.py) on the built-in plants also runs compiled (wmr_mj/compiled_loop.py),
with the same results to the bit; a controller of your own, or a subclass of the cascade, takes
the Python loop (about 1.7x a bare mj_step loop instead of 1.1x, bench/run.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from wmr_mj.plants.base import Observation


class Controller(Protocol):
    name: str
    # What the loop logs each step besides the torques: the AFC's disturbance estimate (NaN
    # without AFC; it estimates the disturbance of the step before) and IN.
    estimate_r: float
    estimate_l: float
    inertia_r: float
    inertia_l: float
    # Optional (read with getattr; the built-in cascade has them): `estimate_lag`, 1 (the
    # default) where the estimate is of the step before, 0 where it is of this step; and
    # `needs_response`, True for a controller that solves against the plant's acceleration
    # response each step (the algebraic AFC loop): the loop then sets its `response` to the
    # plant's, calls plant.respond before step, and `resolve()` after a plant.refine that
    # re-linearised (wmr_mj/loop.py).

    def reset(self) -> None: ...

    def step(self, obs: Observation, ref: Sequence[float]) -> tuple[float, float]:
        """ref: x, y, vx, vy, ax, ay, psi, psi_dot of P (trajectories.base.COLUMNS)."""
        ...


CONTROLLERS: dict[str, Callable[..., Controller]] = {}


def register(name: str) -> Callable[[Callable[..., Controller]], Callable[..., Controller]]:
    def deco(factory: Callable[..., Controller]) -> Callable[..., Controller]:
        CONTROLLERS[name] = factory
        return factory

    return deco


def make_controller(name: str, **kwargs: Any) -> Controller:
    from wmr_mj.errors import InputError

    if name not in CONTROLLERS:
        raise InputError("controller.name", name, f"one of {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](**kwargs)
