"""What every plant shares: the observation it fills and the interface the loop drives.

The observation is one mutable object updated in place each step (no allocation in the hot
loop). It holds only what the robot's sensors give: the controller never sees a plant's
internals or the injected disturbance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from wmr_mj.schema import OBS, RESPONSE_SIZE


class Observation:
    """Sensor readings after a step. Wheel order is always (right, left).

    `ar, al` are the measured wheel angular accelerations and `tr, tl` the measured applied
    (motor) torques *of the step just taken*: in a sampled loop they are one sample old when the
    controller uses them, which is what the AFC recursion assumes.
    """

    __slots__ = OBS  # wmr_mj/schema.py: the observation array's layout

    def __init__(self) -> None:
        self.t = 0.0
        self.x = self.y = self.phi = 0.0      # pose of A (axle midpoint); phi unwrapped
        self.px = self.py = 0.0               # tracked point P
        self.wr = self.wl = 0.0               # wheel speeds, rad/s
        self.ar = self.al = 0.0               # measured wheel accelerations, rad/s^2
        self.tr = self.tl = 0.0               # measured motor torques, N m

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.__slots__}

    def is_finite(self) -> bool:
        return all(math.isfinite(getattr(self, k)) for k in self.__slots__)

    def load(self, ob) -> None:
        """Read every field from an observation array (wmr_mj/schema.py's OBS order)."""
        (self.t, self.x, self.y, self.phi, self.px, self.py, self.wr, self.wl, self.ar,
         self.al, self.tr, self.tl) = ob


class PlantKernel(NamedTuple):
    """A plant's step as plain scalar functions over arrays (docs/api.md, the kernel contract):
    what the loop body (wmr_mj/body.py) calls, compiled or not.

    - step(c, s, ob, tau_r, tau_l, dist_r, dist_l): one control step; writes the observation
      array `ob` (schema.OBS) in place;
    - health(c, s, ob) -> bool: True while the simulation is sound (the plant's `health()` then
      says why not);
    - respond(c, s, ob, dist_r, dist_l, resp), refine(c, s, tau_r, tau_l, resp) -> bool,
      step_responded(c, s, ob, tau_r, tau_l, dist_r, dist_l): the algebraic AFC loop's (see
      below), or None where the plant has none;
    - constants `c`, state `s`: what those functions read and write, live (the plant's own
      memory); `obs` the observation array, `response` the response array (RESPONSE_SIZE).

    The Python kernel's `obs` and `response` are the plant's current ones (its methods use that
    kernel); the compiled kernel's may be other memory: the loop copies the Python kernel's into
    them before a compiled run and back after it.
    """

    step: Callable[..., None]
    health: Callable[..., bool]
    constants: Any
    state: Any
    obs: Any
    response: Any
    respond: Callable[..., None] | None = None
    refine: Callable[..., bool] | None = None
    step_responded: Callable[..., None] | None = None


class Plant(Protocol):
    """A robot that can be reset to a pose and stepped with wheel torques and a disturbance."""

    name: str
    dt: float
    obs: Observation

    def reset(self, x: float, y: float, phi: float, wr: float = 0.0, wl: float = 0.0) -> None:
        """Place A at (x, y) with heading phi and the given wheel speeds; time 0, at rest
        otherwise (accelerations and torques read 0)."""
        ...

    def step(self, tau_r: float, tau_l: float, dist_r: float, dist_l: float) -> None:
        """Advance one control step with motor torques and disturbance torques held constant."""
        ...

    def health(self) -> str | None:
        """None while the simulation is sound; otherwise why it is not (NaN, a solver warning).
        Called after every step (a divergence is dated to its step): keep the common case
        cheap."""
        ...

    @property
    def env_contacts(self) -> int:
        """Contact events with the environment so far (0 for a plant without one)."""
        ...

    def kernel(self, compiled: bool) -> PlantKernel | None:
        """Its step as a PlantKernel: arguments numba can compile against where `compiled`
        (addresses, numpy arrays), fast to index in CPython otherwise (the same memory); None
        where it has none (the loop then cannot run it)."""
        ...


# A plant that can close the algebraic AFC loop also offers (the built-in ones do):
#
#   response: list of 8 floats, filled in place by respond(): the wheel accelerations
#       (a_r, a_l) = A (tau - tau0) + a0 that torques tau would give at this instant, as
#       (A11, A12, A21, A22, a0_r, a0_l, tau0_r, tau0_l);
#   respond(dist_r, dist_l): compute it at the current state with this step's disturbance;
#   step_responded(tau_r, tau_l, dist_r, dist_l): the step that completes one begun by respond.
#
# The loop hands `response` to the controller: the disturbance reaches it only through there.
# (RESPONSE_SIZE, the response's layout: wmr_mj/schema.py.)
__all__ = ["RESPONSE_SIZE", "Observation", "Plant", "PlantKernel", "wrap_angle"]


def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
