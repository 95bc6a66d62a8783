"""The controller contract, and the named schemes (wmr_mj/registry.py, docs/api.md).

A controller turns one observation (what the sensors give) and one reference sample of P into
two wheel torques. It never sees the plant or the injected disturbance. It needs only
`reset()` (called at the start of every run) and `step(obs, ref) -> (tau_r, tau_l)`.

Any object with this interface runs: `run_loop` steps it in the Python loop. One that also
offers its step as a kernel (`kernel()`, `constants`, `state`: docs/api.md, "Fast controllers:
the kernel contract") runs compiled (wmr_mj/compiled_loop.py), with the same results to the bit,
as the built-in cascade (controllers/tracking.py) and the rivals (controllers/rivals/) do.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from wmr_mj.plants.base import Observation
from wmr_mj.registry import CONTROLLERS


class Controller(Protocol):
    """What the loop needs. Optional attributes, read once per run where they are read per step
    (the built-in cascade has them all):

    - `estimate_r`, `estimate_l` (N m): the controller's estimate of the disturbance torque on
      each wheel, as of its last step (logged as `estimate`; NaN where absent);
    - `inertia_r`, `inertia_l` (kg m^2): the IN of its last step (logged as `inertia`; NaN where
      absent);
    - `estimate_lag`: 1 (the default) where the estimate is of the step before, 0 where it is of
      the step it is made at;
    - `needs_response`: True for a controller that solves against the plant's acceleration
      response each step (the algebraic AFC loop): the loop then sets its `response` to the
      plant's, calls plant.respond before step, and `resolve()` after a plant.refine that
      re-linearised (wmr_mj/loop.py);
    - `afc`: whether `disturbance_estimate_rms` is reported (by default: where the estimate has
      a finite value);
    - `kernel()`, `constants`, `state` (and `resolve_kernel()` with `needs_response`): the step
      as a kernel, for the compiled loop (docs/api.md, "Fast controllers: the kernel contract").
    """

    def reset(self) -> None: ...

    def step(self, obs: Observation, ref: Sequence[float]) -> tuple[float, float]:
        """ref: x, y, vx, vy, ax, ay, psi, psi_dot of P (trajectories.base.COLUMNS)."""
        ...


def register(name: str, **kwargs: Any) -> Callable[[Callable[..., Controller]],
                                                    Callable[..., Controller]]:
    """As a decorator: `@register("mine")` on a factory (wmr_mj.register_controller)."""
    def deco(factory: Callable[..., Controller]) -> Callable[..., Controller]:
        CONTROLLERS.register(name, factory, **kwargs)
        return factory

    return deco


def make_controller(name: str, **kwargs: Any) -> Controller:
    """The controller `name` from its factory, called with `kwargs` (params, dt, options)."""
    return CONTROLLERS.get(name).factory(**kwargs)
