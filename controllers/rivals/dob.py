"""A disturbance-observer controller (DOB): nominal inverse dynamics, a disturbance estimate
from the measured wheel accelerations through a first-order Q-filter, and an outer PD on P.

Written against the public controller contract only (reset, step(obs, ref)); it reads the
sensors and the reference, never the plant or the disturbance. On the reduced model
M̄ η̇ + V̄ η = τ + D (wheel space, controllers/rivals/wheelspace.py), the disturbance is what the
nominal model cannot explain of the step just taken:

    D_raw = M̄ θ̈_measured + V̄ η - τ_measured        (the same two sensors AFC uses)
    D̂_k   = D̂_k-1 + α (D_raw - D̂_k-1),  α = 1 - exp(-ω_q dt)   (Q: first order, exact hold)
    u     = a_ref + k_d ė + k_p e                     (outer PD on P, world x, y)
    τ     = M̄ J⁻¹ (u - J̇ η) + V̄ η - D̂

D̂ has the sign of the injected disturbance (it is logged as `estimate_r`, `estimate_l`; the
textbook writes the observer's output as τ - M̄ θ̈ - V̄ η = -D). Where AFC multiplies the
measured acceleration by a scalar IN per wheel, the DOB uses the whole nominal M̄: its
turning eigen-inertia (225 kg m² for the paper robot) is 600 times any IN in 0.12-0.36 kg m²,
which is why the AFC's turning loop is slow and the DOB's is not. Per mode of M̄ with plant
inertia M, the estimate's recursion has the factor 1 - α M̄/M: the Q-filter keeps it
convergent for any M̄/M below 2/α (41 at the defaults), and monotone below 1/α.

Gains (docs/api.md, "Writing a controller: two worked examples"):

- ω_q = 50 rad/s: α = 0.049 at dt = 1 ms. On contact physics the turning mode answers a torque
  within a step about 12 times more than M̄ says (the MuJoCo plant's soft contact lets the
  wheels turn against the floor; docs/api.md): the recursion's factor there is 1 - 12 α = 0.41,
  monotone (the DOB diverges there from ω_q near 130 rad/s). The filter also averages the
  sampled acceleration's step-to-step scatter, and follows the 1 rad/s disturbance with a lag of
  about ω (1/ω_q + dt) = 2.1 %: 0.09 N m of the feasible disturbance's 4.2 N m per mode.
- ω_n = 10 rad/s, ζ = 1 (k_p = ω_n², k_d = 2 ζ ω_n): the outer loop five times below ω_q, so
  it sees the plant the observer makes (the nominal model), and ten times above the
  disturbance. The residual 0.09 N m is 0.047 m/s² along P's heading: an error of about
  0.5 mm.

Under the paper's 10 kN m the same 2.1 % residual is about 150 N m, an error of decimetres;
on the analytic plant (MuJoCo's floor cannot carry it anyway) ω_q = 1000 rad/s (α = 0.63) and
ω_n = 30 rad/s shrink it to the step's own delay.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from math import cos, sin
from typing import TYPE_CHECKING

from wmr_mj.controllers.rivals.options import check_gain, check_step, checked_on_resolve
from wmr_mj.controllers.rivals.wheelspace import (
    body_speeds,
    inverse_dynamics,
    wheel_space,
)
from wmr_mj.jitable import jitable
from wmr_mj.params import RobotParams
from wmr_mj.schema import AL, AR, ESTIMATE_L, ESTIMATE_R, PHI, PX, PY, TL, TR, WL, WR

if TYPE_CHECKING:
    from wmr_mj.plants.base import Observation


class DisturbanceObserverController:
    """Outer PD on P, nominal inverse dynamics, disturbance observer (module docstring)."""

    inertia_r = inertia_l = math.nan  # no IN: the observer uses the whole nominal M̄
    # The estimate made at a step is of the disturbance of the step before (the measurements
    # are of the step just taken): the loop aligns it so.
    estimate_lag = 1

    def __init__(self, params: RobotParams, dt: float, *, omega_n: float = 10.0,
                 zeta: float = 1.0, omega_q: float = 50.0, name: str = "dob") -> None:
        self.name = name
        self.dt = check_step(dt)
        self.omega_n = check_gain("omega_n", omega_n, "rad/s: the outer PD's natural frequency")
        self.zeta = check_gain("zeta", zeta, "the outer PD's damping ratio")
        self.omega_q = check_gain("omega_q", omega_q, "rad/s: the Q-filter's bandwidth")
        ws = wheel_space(params)
        self.kp = self.omega_n**2
        self.kd = 2.0 * self.zeta * self.omega_n
        self.alpha = 1.0 - math.exp(-self.omega_q * self.dt)
        self._g = ws.constants + (self.kp, self.kd, self.alpha)
        self.reset()

    @property
    def constants(self) -> tuple[float, ...]:
        """dob_step's constants, in its order."""
        return self._g

    @property
    def state(self) -> list[float]:
        """dob_step's state: whether a step has been measured, D̂ (right, left)."""
        return self._st

    def reset(self) -> None:
        self._st = [0.0, 0.0, 0.0]
        self.estimate_r = self.estimate_l = math.nan

    def kernel(self):
        """dob_step as a kernel (docs/api.md, the kernel contract): the run is compiled."""
        return dob_kernel

    def step(self, o: Observation, ref: Sequence[float]) -> tuple[float, float]:
        st = self._st
        tau = dob_step(self._g, st, o.phi, o.wr, o.wl, o.px, o.py, o.ar, o.al, o.tr, o.tl,
                       ref[0], ref[1], ref[2], ref[3], ref[4], ref[5])
        self.estimate_r, self.estimate_l = st[1], st[2]
        return tau


@jitable
def dob_kernel(c, s, ob, ref, resp, x) -> tuple[float, float]:
    """The kernel: dob_step on the observation array and the reference row; logs D̂."""
    tau = dob_step(c, s, ob[PHI], ob[WR], ob[WL], ob[PX], ob[PY], ob[AR], ob[AL], ob[TR],
                   ob[TL], ref[0], ref[1], ref[2], ref[3], ref[4], ref[5])
    x[ESTIMATE_R] = s[1]
    x[ESTIMATE_L] = s[2]
    return tau


@jitable
def dob_step(g: tuple[float, ...], st: list[float], phi: float, wr: float, wl: float,
             px: float, py: float, ar: float, al: float, tr: float, tl: float, x: float,
             y: float, vx: float, vy: float, ax: float, ay: float) -> tuple[float, float]:
    """The wheel torques (right, left) from the sensors and the reference row's position,
    velocity and acceleration of P; updates the estimate in `st` in place. g = constants."""
    b, d, half_r, m11, m12, kc = g[1], g[2], g[3], g[4], g[5], g[6]
    kp, kd, alpha = g[7], g[8], g[9]
    c, s = cos(phi), sin(phi)
    v, w = body_speeds(half_r, b, wr, wl)
    if st[0] != 0.0:
        raw_r = m11 * ar + m12 * al + kc * w * wl - tr
        raw_l = m12 * ar + m11 * al - kc * w * wr - tl
        st[1] += alpha * (raw_r - st[1])
        st[2] += alpha * (raw_l - st[2])
    else:
        st[0] = 1.0  # the first step has nothing measured yet: the plant was at rest before it
    dw = d * w
    evx, evy = vx - (v * c - dw * s), vy - (v * s + dw * c)
    ux = ax + kd * evx + kp * (x - px)
    uy = ay + kd * evy + kp * (y - py)
    tau_r, tau_l = inverse_dynamics(g, c, s, v, w, wr, wl, ux, uy)
    return tau_r - st[1], tau_l - st[2]


@checked_on_resolve
def dob(*, params: RobotParams, dt: float, omega_n: float = 10.0, zeta: float = 1.0,
        omega_q: float = 50.0) -> DisturbanceObserverController:
    """The `dob` controller: the factory the registry calls with the robot's parameters, the
    control step and the `[controller]` keys other than `name` (omega_n, zeta, omega_q)."""
    return DisturbanceObserverController(params, dt, omega_n=omega_n, zeta=zeta,
                                         omega_q=omega_q)
