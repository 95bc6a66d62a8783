"""Sliding-mode control of the tracked point P, with a boundary layer.

Written against the public controller contract only (reset, step(obs, ref)); it reads the
sensors and the reference, never the plant or the disturbance. Design, on the reduced model
M̄ η̇ + V̄ η = τ + D (wheel space, controllers/rivals/wheelspace.py):

    e = p_ref - p,   ė = v_ref - J(φ) η      (P's position and velocity error, world x, y;
                                              ė from the wheel speeds, not differentiated)
    s = ė + λ e                              (the sliding surface: on s = 0, e decays at λ)
    u = a_ref + λ ė + R(φ) [K_ℓ sat(s_ℓ / Φ_ℓ), K_t sat(s_t / Φ_t)]
    τ = M̄ J⁻¹ (u - J̇ η) + V̄ η               (equivalent control + switching term, through the
                                              inverse dynamics)

(s_ℓ, s_t) are s along P's heading and across it. With the disturbance, ṡ = -[switching term]
- J M̄⁻¹ D, and J M̄⁻¹ D is, in those two directions, the common part of D over `torque_long`
and its differential part over `torque_lat` (the torques one m/s² of P costs). The switching
gains are therefore given as one torque, `k` N m per wheel: K_ℓ = k / torque_long and
K_t = k / torque_lat. Outside the layer s_i ṡ_i < 0 whenever each mode of D, (Dr ± Dl) / 2,
stays below k: any disturbance bounded by k on each wheel. Inside the layer, Φ_i = K_i / ω_s,
the loop is linear, ṡ = -ω_s s - J M̄⁻¹ D, and a slow disturbance leaves |e_i| ≈ |d_i| / (λ ω_s).

Gains (docs/api.md, "Writing a controller: two worked examples"):

- k = 6 N m: the feasible disturbance's amplitude (half the 12 N m a drive wheel passes to the
  floor). It covers every disturbance of at most 6 N m per wheel; the sinusoids' modes are
  6/√2 = 4.2 N m, so their margin is 40 %. Both directions saturated ask 2k = 12 N m of a
  wheel, what the floor passes: a larger k buys nothing on contact physics.
- ω_s = 50 rad/s: the layer's bandwidth. On the nominal model the sampled layer loop,
  s_k+1 = (1 - ω_s dt) s_k, is monotone up to ω_s dt = 1 (refused beyond it: chattering is what
  the layer is there to prevent). On contact physics the turning mode answers a torque within a
  step G times more than M̄ says (G about 12 on the MuJoCo plant, whose soft contact lets the
  wheels turn against the floor; docs/api.md), so its loop gain is G ω_s dt, and the layer
  chatters from ω_s near 2 / (G dt). 50 rad/s keeps G ω_s dt = 0.6: monotone there too.
- λ = 10 1/s: five times below ω_s, so the surface's dynamics and the layer's stay apart, and ten
  times the disturbance's 1 rad/s. Under the feasible disturbance the along-heading error is
  then about 4.2 / 1.88 / (λ ω_s) = 4.5 mm in amplitude.

The paper's 10 kN m needs k >= 10^4 N m (only the analytic plant can apply 2 10^4 N m), and
with these bandwidths leaves an error of metres (7071 / 1.88 / 500 m): rejecting it takes
λ ω_s near its limit at this dt, on the analytic plant only (ω_s = 500, λ = 50).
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
from wmr_mj.errors import InputError
from wmr_mj.jitable import jitable
from wmr_mj.params import RobotParams
from wmr_mj.schema import PHI, PX, PY, WL, WR

if TYPE_CHECKING:
    from wmr_mj.plants.base import Observation


class SlidingModeController:
    """Sliding-mode control of P with a boundary layer (module docstring)."""

    # No disturbance estimate and no IN: the loop logs NaN for both.
    estimate_r = estimate_l = inertia_r = inertia_l = math.nan

    def __init__(self, params: RobotParams, dt: float, *, lam: float = 10.0, k: float = 6.0,
                 omega_s: float = 50.0, name: str = "smc") -> None:
        self.name = name
        self.dt = check_step(dt)
        self.lam = check_gain("lam", lam, "1/s: the sliding surface's slope")
        self.k = check_gain("k", k, "N m per wheel: the disturbance bound it dominates")
        self.omega_s = check_gain("omega_s", omega_s, "rad/s: the boundary layer's bandwidth")
        if self.omega_s * self.dt > 1.0:
            raise InputError("controller.omega_s", omega_s,
                             f"<= 1/dt = {1.0 / self.dt:g} rad/s (beyond it the sampled layer "
                             "loop changes sign every step: it chatters)")
        ws = wheel_space(params)
        k_long, k_lat = self.k / ws.torque_long, self.k / ws.torque_lat  # m/s^2
        # The inverse layer thicknesses 1/Φ = ω_s / K, so that the step multiplies.
        self._g = ws.constants + (self.lam, k_long, k_lat, self.omega_s / k_long,
                                  self.omega_s / k_lat)

    @property
    def constants(self) -> tuple[float, ...]:
        """smc_step's constants, in its order."""
        return self._g

    @property
    def state(self) -> list[float]:
        """None to keep: the control law has no memory (an empty state)."""
        return []

    def reset(self) -> None:
        """Nothing to forget: the control law has no memory."""

    def kernel(self):
        """smc_step as a kernel (docs/api.md, the kernel contract): the run is compiled."""
        return smc_kernel

    def step(self, o: Observation, ref: Sequence[float]) -> tuple[float, float]:
        return smc_step(self._g, o.phi, o.wr, o.wl, o.px, o.py,
                        ref[0], ref[1], ref[2], ref[3], ref[4], ref[5])


@jitable
def smc_kernel(c, s, ob, ref, resp, x) -> tuple[float, float]:
    """The kernel: smc_step on the observation array and the reference row."""
    return smc_step(c, ob[PHI], ob[WR], ob[WL], ob[PX], ob[PY], ref[0], ref[1], ref[2], ref[3],
                    ref[4], ref[5])


@jitable
def smc_step(g: tuple[float, ...], phi: float, wr: float, wl: float, px: float, py: float,
             x: float, y: float, vx: float, vy: float, ax: float, ay: float
             ) -> tuple[float, float]:
    """The wheel torques (right, left) from the heading, wheel speeds and position of P, and
    the reference row's position, velocity and acceleration of P. g = constants."""
    b, d, half_r = g[1], g[2], g[3]
    lam, k_long, k_lat, inv_long, inv_lat = g[7], g[8], g[9], g[10], g[11]
    c, s = cos(phi), sin(phi)
    v, w = body_speeds(half_r, b, wr, wl)
    dw = d * w
    evx, evy = vx - (v * c - dw * s), vy - (v * s + dw * c)
    sx, sy = evx + lam * (x - px), evy + lam * (y - py)
    # Saturate along P's heading and across it, each against its own layer.
    z_long = (c * sx + s * sy) * inv_long
    z_lat = (c * sy - s * sx) * inv_lat
    z_long = 1.0 if z_long > 1.0 else (-1.0 if z_long < -1.0 else z_long)
    z_lat = 1.0 if z_lat > 1.0 else (-1.0 if z_lat < -1.0 else z_lat)
    u_long, u_lat = k_long * z_long, k_lat * z_lat
    ux = ax + lam * evx + c * u_long - s * u_lat
    uy = ay + lam * evy + s * u_long + c * u_lat
    return inverse_dynamics(g, c, s, v, w, wr, wl, ux, uy)


@checked_on_resolve
def smc(*, params: RobotParams, dt: float, lam: float = 10.0, k: float = 6.0,
        omega_s: float = 50.0) -> SlidingModeController:
    """The `smc` controller: the factory the registry calls with the robot's parameters, the
    control step and the `[controller]` keys other than `name` (lam, k, omega_s)."""
    return SlidingModeController(params, dt, lam=lam, k=k, omega_s=omega_s)
