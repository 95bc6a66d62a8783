"""PD, AFC and PD-AFC: one cascade, three ways of switching its loops (paper Sec. 2.3).

    outer loop (PD, Eqs. 7-9)   desired acceleration of P from the reference and the errors
    kinematic inversion         -> desired wheel accelerations (P Jacobian, notes §2)
    x IN                        -> reference torque
    inner loop (AFC, Eq. 11)    estimate = IN * measured accel - measured torque (one sample
                                old, with the IN of that sample), subtracted from the reference
                                torque

`pd` has the outer loop only, `afc` the inner loop around the reference's own acceleration
(no error feedback), `pd-afc` both. docs/paper-mapping.md says why.

The step runs 360,000 times a scenario: plain scalar arithmetic, no numpy, no allocation
beyond the returned tuple.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from math import cos, sin

from controllers.base import register
from wmr_mj.errors import InputError
from wmr_mj.params import RobotParams
from wmr_mj.plants.base import Observation

FORMS = ("velocity", "position")


@dataclass(frozen=True)
class Gains:
    """PD gains for x, y and phi (the paper: Kp = 0.98, Kd = 0.005 for all three)."""

    kp: tuple[float, float, float] = (0.98, 0.98, 0.98)
    kd: tuple[float, float, float] = (0.005, 0.005, 0.005)


class TrackingController:
    """The PD / AFC cascade on the tracked point P."""

    def __init__(self, params: RobotParams, inertia, dt: float, *, feedback: bool = True,
                 afc: bool = True, form: str = "velocity", gains: Gains | None = None,
                 feedforward: bool = True, accel_filter_hz: float = 0.0,
                 name: str = "pd-afc") -> None:
        if form not in FORMS:
            raise InputError("controller.form", form, f"one of {list(FORMS)}")
        if params.d <= 0:
            raise InputError("robot.d", params.d, "> 0 for tracking: P must lie ahead of the "
                             "axle, or the P Jacobian is singular")
        if accel_filter_hz < 0:
            raise InputError("controller.accel_filter_hz", accel_filter_hz, ">= 0 (0 = off)")
        self.name = name
        self.params = params
        self.inertia = inertia
        self.dt = float(dt)
        self.feedback, self.afc, self.form = feedback, afc, form
        self.gains = gains or Gains()
        self.ff = 1.0 if feedforward else 0.0
        # First-order low-pass on the measured acceleration, discretised exactly.
        self._alpha = (1.0 - math.exp(-2 * math.pi * accel_filter_hz * dt)
                       if accel_filter_hz else 1.0)
        # The step reads these as plain floats and bools: an attribute chain such as
        # self.gains.kp[0] or a string comparison per step is a sizeable share of its cost.
        self._r, self._b, self._d = float(params.r), float(params.b), float(params.d)
        self._half_r = 0.5 * self._r  # 0.5 * r * x evaluates as (0.5 * r) * x: same bits
        self._kpx, self._kpy = float(self.gains.kp[0]), float(self.gains.kp[1])
        self._kdx, self._kdy = float(self.gains.kd[0]), float(self.gains.kd[1])
        self._velocity = form == "velocity"
        self._g = self.constants
        self.reset()

    @property
    def inertia(self):
        """The IN estimator (FuzzyInertia, ConstantInertia or any InertiaEstimator)."""
        return self._inertia

    @inertia.setter
    def inertia(self, value) -> None:
        self._inertia = value
        self._estimate_inertia = value.estimate  # bound once, called every step

    def reset(self) -> None:
        # cascade_step's state, in its order: primed, evx_prev, evy_prev, far, fal, er, el,
        # and the IN of the last step (inr_prev, inl_prev).
        self._st = [0.0, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan]
        nan = math.nan
        self.estimate_r = self.estimate_l = nan
        self.inertia_r = self.inertia_l = nan

    @property
    def constants(self) -> tuple:
        """cascade_step's constants, in its order (the compiled loop passes them as they are)."""
        return (self._r, self._b, self._d, self._half_r, self._kpx, self._kpy, self._kdx,
                self._kdy, self.dt, self.ff, self._alpha, self.feedback, self._velocity, self.afc)

    @property
    def state(self) -> list[float]:
        """cascade_step's state (a list the step updates in place)."""
        return self._st

    def step(self, o: Observation, ref: Sequence[float]) -> tuple[float, float]:
        phi = o.phi
        inr, inl = self._estimate_inertia(phi)
        self.inertia_r, self.inertia_l = inr, inl
        st = self._st
        tau = cascade_step(self._g, st, phi, o.wr, o.wl, o.px, o.py, o.ar, o.al, o.tr, o.tl,
                           ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], inr, inl)
        self.estimate_r, self.estimate_l = st[5], st[6]
        return tau


def cascade_step(g, st, phi: float, wr: float, wl: float, px: float, py: float, ar: float,
                 al: float, tr: float, tl: float, x: float, y: float, vx: float, vy: float,
                 ax: float, ay: float, inr: float, inl: float) -> tuple[float, float]:
    """One step of the cascade: the wheel torques (right, left) from the sensors, the reference
    row (position, velocity, acceleration of P) and the IN of this step.

    g = TrackingController.constants; st = its state, updated in place (the velocity error of
    the last step, the filtered accelerations, the AFC estimates, the last step's IN). Plain
    scalar code: CPython runs it for any plant, and the compiled loop (wmr_mj/compiled_loop.py)
    compiles this very function with numba. The operation order is that of the equations as
    written: both give the same bits.
    """
    r, b, d, half_r = g[0], g[1], g[2], g[3]
    kpx, kpy, kdx, kdy, dt, ff, alpha = g[4], g[5], g[6], g[7], g[8], g[9], g[10]
    feedback, velocity, afc = g[11], g[12], g[13]
    c, s = cos(phi), sin(phi)
    v = half_r * (wr + wl)
    w = half_r * (wr - wl) / b
    # Velocity of P from the wheel speeds (Eq. 4).
    dw = d * w
    pvx = v * c - dw * s
    pvy = v * s + dw * c
    evx, evy = vx - pvx, vy - pvy
    ux, uy = ff * ax, ff * ay
    if feedback:
        if velocity:
            # As printed (Eqs. 7-8): P on the velocity error, D on its time derivative.
            if st[0] == 0.0:
                st[0], st[1], st[2] = 1.0, evx, evy
            dex = (evx - st[1]) / dt
            dey = (evy - st[2]) / dt
            st[1], st[2] = evx, evy
            ux += kpx * evx + kdx * dex
            uy += kpy * evy + kdy * dey
        else:
            ux += kpx * (x - px) + kdx * evx
            uy += kpy * (y - py) + kdy * evy
    # Invert P's acceleration  = R(phi) [vdot - d w^2, v w + d wdot]  for (vdot, wdot).
    vw, dww = v * w, dw * w
    bx = ux + vw * s + dww * c
    by = uy - vw * c + dww * s
    vdot = c * bx + s * by
    wdot = (c * by - s * bx) / d
    acc_r = (vdot + b * wdot) / r
    acc_l = (vdot - b * wdot) / r
    tau_r, tau_l = inr * acc_r, inl * acc_l
    if afc:
        far = st[3] = st[3] + alpha * (ar - st[3])
        fal = st[4] = st[4] + alpha * (al - st[4])
        # The measurements are of the step just taken: pair them with the IN in force then, not
        # this step's (the fuzzy IN jumps at phi = +-pi). Before the first step there is none,
        # and nothing has been measured yet either.
        pr, pl = st[7], st[8]
        if pr != pr:  # NaN
            pr, pl = inr, inl
        st[7], st[8] = inr, inl
        # Eq. 11 with the sign of the injected disturbance: estimate = -tau_d*.
        er = pr * far - tr
        el = pl * fal - tl
        st[5], st[6] = er, el
        tau_r -= er
        tau_l -= el
    return tau_r, tau_l


def _factory(feedback: bool, afc: bool, name: str):
    def make(params: RobotParams, inertia, dt: float, **kw) -> TrackingController:
        return TrackingController(params, inertia, dt, feedback=feedback, afc=afc, name=name, **kw)

    return make


register("pd")(_factory(True, False, "pd"))
register("afc")(_factory(False, True, "afc"))
register("pd-afc")(_factory(True, True, "pd-afc"))
