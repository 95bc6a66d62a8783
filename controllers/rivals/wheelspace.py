"""The reduced model in wheel space, as a controller designer uses it: P's kinematics and the
inverse dynamics that turn a desired acceleration of P into wheel torques.

    M̄ η̇ + V̄(η) η = τ + D,     η = (θ̇r, θ̇l),   ṗ = J(φ) η   (p: the tracked point P)

M̄ comes from `wmr_mj.params.ReducedModel`; V̄ = (r² m_c d / 2b) φ̇ [[0, 1], [-1, 0]]. In P's body
frame (along the heading, and to its left) the model decouples: P's longitudinal acceleration
is driven by the common torque of the two wheels, its lateral one by their difference. The
torque per wheel that one m/s² of P's acceleration costs in each direction, `torque_long` and
`torque_lat` below, is what lets a gain in m/s² be compared with a disturbance in N m.

Plain scalar arithmetic on floats, marked `jitable` so that a compiled kernel can call it: the
step of a controller runs 360,000 times a scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

from wmr_mj.controllers.kinematics import wheel_accelerations
from wmr_mj.errors import InputError
from wmr_mj.jitable import jitable
from wmr_mj.params import ReducedModel, RobotParams


@dataclass(frozen=True)
class WheelSpace:
    """The constants of the reduced model a controller needs, SI units."""

    r: float            # wheel radius, m
    b: float            # half the track, m
    d: float            # axle midpoint A -> tracked point P, m
    m11: float          # M̄'s diagonal, kg m^2
    m12: float          # M̄'s off-diagonal, kg m^2
    coriolis: float     # r² m_c d / (2b), kg m^2: V̄ = coriolis φ̇ [[0, 1], [-1, 0]]
    torque_long: float  # N m on each wheel per m/s² of P's acceleration along the heading
    torque_lat: float   # N m, ± on the wheels, per m/s² of P's acceleration across it

    @property
    def constants(self) -> tuple[float, ...]:
        """(r, b, d, r/2, m11, m12, coriolis): what `inverse_dynamics` reads."""
        return (self.r, self.b, self.d, 0.5 * self.r, self.m11, self.m12, self.coriolis)


def wheel_space(params: RobotParams) -> WheelSpace:
    """The reduced model of the robot `params`; refuses d = 0 (P on the axle: J is singular)."""
    if not params.d > 0:
        raise InputError("robot.d", params.d, "> 0 for tracking P: on the axle the P Jacobian "
                         "is singular")
    p = params
    (m11, m12), _ = ReducedModel(p).M
    straight, turning = m11 + m12, m11 - m12  # M̄'s eigen-inertias, eigenvectors [1, 1], [1, -1]
    return WheelSpace(
        r=float(p.r), b=float(p.b), d=float(p.d), m11=float(m11), m12=float(m12),
        coriolis=float(p.r**2 * p.mc * p.d / (2.0 * p.b)),
        # A common torque T on both wheels accelerates A (and P) along the heading by
        # 2T / (r m_eff) with m_eff = 2 M_straight / r²; a torque ±T turns the robot, moving P
        # sideways by d ω̇ = T r d / (M_turning b).
        torque_long=float(straight / p.r), torque_lat=float(turning * p.b / (p.r * p.d)))


@jitable
def body_speeds(half_r: float, b: float, wr: float, wl: float) -> tuple[float, float]:
    """(v, ω): A's forward speed, m/s, and the yaw rate, rad/s, from the wheel speeds."""
    return half_r * (wr + wl), half_r * (wr - wl) / b


@jitable
def inverse_dynamics(g: tuple[float, ...], c: float, s: float, v: float, w: float, wr: float,
                     wl: float, ux: float, uy: float) -> tuple[float, float]:
    """The torques (right, left) that give P the acceleration (ux, uy), world frame, m/s², on
    the nominal reduced model without disturbance: τ = M̄ J⁻¹(u − J̇ η) + V̄ η.

    g = WheelSpace.constants; c, s = cos φ, sin φ; (v, ω) from `body_speeds`.
    """
    r, b, d, m11, m12, kc = g[0], g[1], g[2], g[4], g[5], g[6]
    acc_r, acc_l = wheel_accelerations(ux, uy, c, s, v, w, d, b, r)
    return (m11 * acc_r + m12 * acc_l + kc * w * wl,
            m12 * acc_r + m11 * acc_l - kc * w * wr)

