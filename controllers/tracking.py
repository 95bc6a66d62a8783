"""PD, AFC and PD-AFC: one cascade, three ways of switching its loops (paper Sec. 2.3).

    outer loop (PD, Eqs. 7-9)   desired acceleration of P from the reference and the errors
    kinematic inversion         -> desired wheel accelerations (the Jacobian of P, Eqs. 1-4)
    x IN                        -> reference torque (IN per wheel, or a 2x2 matrix)
    inner loop (AFC, Eq. 11)    estimate = IN * measured accel - measured torque, subtracted
                                from the reference torque

The inner loop is closed one of two ways (`afc_loop`):

- "sampled": the measurement is the step just taken's, one sample old, paired with the IN of
  that sample (optionally extrapolated one step, `afc_predict = "linear"`). Causal; converges
  only where the eigenvalues of IN Mbar^-1 lie in (0, 2) ((0, 4/3) with the prediction):
  `afc_stability`.
- "algebraic": the delay-free loop of a block diagram with no delay in it, closed within the
  step: the torque is solved so that the AFC law holds at the instant of the measurement it
  uses. The plant answers its wheel accelerations' affine response to the torques at this
  instant (the loop hands it over as `response`); that response contains the disturbance about
  to act, so this reading is non-causal (docs/paper-mapping.md).

`pd` has the outer loop only, `afc` the inner loop around the reference's own acceleration
(no error feedback), `pd-afc` both. docs/paper-mapping.md says why.

The step runs 360,000 times a scenario: plain scalar arithmetic, no numpy, no allocation
beyond the returned tuple.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from math import cos, sin
from typing import Any

from wmr_mj.checks import choice, number, zero_or_at_least
from wmr_mj.controllers.inertia import INERTIA_TABLE, make_inertia, table_lookup
from wmr_mj.controllers.kinematics import wheel_accelerations
from wmr_mj.errors import MAX_MAGNITUDE, MIN_POSITIVE, InputError, is_number, within
from wmr_mj.jitable import jitable
from wmr_mj.params import ReducedModel, RobotParams
from wmr_mj.plants.base import Observation
from wmr_mj.schema import (
    AL,
    AR,
    ESTIMATE_L,
    ESTIMATE_R,
    INERTIA_L,
    INERTIA_R,
    PHI,
    PX,
    PY,
    TL,
    TR,
    WL,
    WR,
)

FORMS = ("velocity", "position")
AFC_LOOPS = ("sampled", "algebraic")
AFC_PREDICTS = ("none", "linear")
# Where the eigenvalues of IN Mbar^-1 must lie for the sampled AFC recursion to converge: per
# eigenvalue g it is tau_k = tau_ref + (1 - g) tau_k-1 - g D, stable for 0 < g < 2; with the
# linear prediction its characteristic polynomial is z^2 + 2 h z - h (h = g - 1), stable by
# Jury's test for 0 < g < 4/3.
STABLE_UPPER = {"none": 2.0, "linear": 4.0 / 3.0}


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
                 afc_loop: str = "sampled", afc_predict: str = "none",
                 name: str = "pd-afc") -> None:
        if form not in FORMS:
            raise InputError("controller.form", form, f"one of {list(FORMS)}")
        if afc_loop not in AFC_LOOPS:
            raise InputError("controller.afc_loop", afc_loop, f"one of {list(AFC_LOOPS)}")
        if afc_predict not in AFC_PREDICTS:
            raise InputError("controller.afc_predict", afc_predict,
                             f"one of {list(AFC_PREDICTS)}")
        if params.d <= 0:
            raise InputError("robot.d", params.d, "> 0 for tracking: P must lie ahead of the "
                             "axle, or the P Jacobian is singular")
        if accel_filter_hz < 0:
            raise InputError("controller.accel_filter_hz", accel_filter_hz, ">= 0 (0 = off)")
        if afc and afc_loop == "algebraic":
            if accel_filter_hz:
                raise InputError("controller.accel_filter_hz", accel_filter_hz,
                                 "0 with controller.afc_loop = 'algebraic' (a filter has no "
                                 "direct feedthrough: it would break the algebraic loop)")
            if afc_predict != "none":
                raise InputError("controller.afc_predict", afc_predict,
                                 "'none' with controller.afc_loop = 'algebraic' (its estimate "
                                 "is of the same instant: there is nothing to predict)")
        self.name = name
        self.params = params
        self.dt = float(dt)
        self.feedback, self.afc, self.form = feedback, afc, form
        self.afc_loop, self.afc_predict = afc_loop, afc_predict
        # The algebraic loop asks the plant for its acceleration response each step (the loop
        # wires `response` to the plant's, see wmr_mj/loop.py); its estimate is of the step it
        # is made at, as the predicted one is, where the sampled one's is of the step before.
        self.needs_response = afc and afc_loop == "algebraic"
        self.estimate_lag = 0 if afc and (self.needs_response or afc_predict == "linear") else 1
        self.response: Sequence[float] | None = None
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
        self.inertia = inertia  # sets the constants too
        self.reset()

    @property
    def inertia(self):
        """The IN estimator (FuzzyInertia, ConstantInertia, ModelInertia or any
        InertiaEstimator). One with a `coupling` (kg m^2) is a symmetric matrix
        [[INR, coupling], [coupling, INL]]."""
        return self._inertia

    @inertia.setter
    def inertia(self, value) -> None:
        self._inertia = value
        self._estimate_inertia = value.estimate  # bound once, called every step
        self._inx = float(getattr(value, "coupling", 0.0))
        self._g = self._cascade_constants()

    def reset(self) -> None:
        # cascade_step's state, in its order: primed, evx_prev, evy_prev, far, fal, er, el,
        # the IN of the last step (inr_prev, inl_prev); the prediction's: the last unpredicted
        # estimate (r, l) and whether there is one; the algebraic loop's target: wheel
        # accelerations (r, l) and reference torques (r, l).
        nan = math.nan
        self._st = [0.0, 0.0, 0.0, 0.0, 0.0, nan, nan, nan, nan, 0.0, 0.0, 0.0, nan, nan, nan,
                    nan]
        self.estimate_r = self.estimate_l = nan
        self.inertia_r = self.inertia_l = nan

    def _cascade_constants(self) -> tuple:
        """cascade_step's constants, in its order."""
        return (self._r, self._b, self._d, self._half_r, self._kpx, self._kpy, self._kdx,
                self._kdy, self.dt, self.ff, self._alpha, self.feedback, self._velocity, self.afc,
                self.needs_response, self.afc_predict == "linear", self._inx)

    @property
    def constants(self) -> tuple:
        """The kernel's constants: cascade_step's, then table_lookup's arguments after phi (the
        IN estimator's `table`)."""
        return (self._g, *self._inertia.table)

    @property
    def state(self) -> list[float]:
        """cascade_step's state (a list the step updates in place)."""
        return self._st

    def kernel(self):
        """The cascade's step as a kernel (docs/api.md, the kernel contract): `tracking_step`,
        or None where the IN estimator offers no table for table_lookup (one of one's own: the
        run then takes the Python loop). The table must come from the class whose `estimate`
        it tabulates: a subclass overriding estimate alone is not tabulated by it."""
        cls = type(self._inertia)
        owner = next((k for k in cls.__mro__ if "table" in k.__dict__), None)
        if owner is None or owner is not next(k for k in cls.__mro__ if "estimate" in k.__dict__):
            return None
        return tracking_step

    def resolve_kernel(self):
        """The algebraic AFC loop's solve again, as a kernel: `tracking_resolve`."""
        return tracking_resolve

    def step(self, o: Observation, ref: Sequence[float]) -> tuple[float, float]:
        phi = o.phi
        inr, inl = self._estimate_inertia(phi)
        self.inertia_r, self.inertia_l = inr, inl
        st = self._st
        tau = cascade_step(self._g, st, phi, o.wr, o.wl, o.px, o.py, o.ar, o.al, o.tr, o.tl,
                           ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], inr, inl)
        if self.needs_response:
            tau = algebraic_solve(st, self.response)
        self.estimate_r, self.estimate_l = st[5], st[6]
        return tau

    def resolve(self) -> tuple[float, float]:
        """The algebraic loop's torques solved again, for this step's target, against a
        response the plant has just re-linearised (wmr_mj/loop.py)."""
        st = self._st
        tau = algebraic_solve(st, self.response)
        self.estimate_r, self.estimate_l = st[5], st[6]
        return tau

    def afc_stability(self, response: Sequence[float] | None = None,
                      source: str = "Mbar^-1, the nominal reduced model's") -> str | None:
        """None where the AFC loop has no stability condition or meets it; otherwise a line
        saying which eigenvalues of IN A leave the bound the sampled recursion needs, over the
        headings IN is given at. A: the wheel accelerations' response to the held torques,
        (A11, A12, A21, A22), as the plant measures them (`response`, described by `source`), or
        Mbar^-1 of the robot's nominal parameters."""
        if not self.afc or self.needs_response:
            return None  # no AFC, or the algebraic loop: converged within the step, any IN > 0
        if response is None:
            (a, c), _ = ReducedModel(self.params).M
            det = a * a - c * c
            response = (a / det, -c / det, -c / det, a / det)
        lo, hi = in_eigenvalue_range(response, self._inertia, self._inx)
        upper = STABLE_UPPER[self.afc_predict]
        if 0.0 < lo and hi < upper:
            return None
        return (f"controller.inertia: the eigenvalues of IN A span [{lo:.4g}, {hi:.4g}] (A = "
                f"{source} wheel acceleration response to torque), outside (0, {upper:.4g}), "
                f"where the sampled AFC recursion (afc_predict = {self.afc_predict!r}) "
                "converges")


def in_eigenvalue_range(response: Sequence[float], inertia, coupling: float = 0.0
                        ) -> tuple[float, float]:
    """The least and greatest eigenvalue (real part) of IN A over the headings IN is given at
    (the estimator's table nodes, or 1025 headings over one turn), IN = [[INR, coupling],
    [coupling, INL]], A = [[A11, A12], [A21, A22]] from `response`. Real where IN and A are
    symmetric positive definite (IN A is then similar to A^1/2 IN A^1/2)."""
    import numpy as np

    a11, a12, a21, a22 = (float(v) for v in response[:4])
    inr, inl = _estimates(inertia)
    with np.errstate(all="ignore"):  # a non-finite response is the caller's to judge, silently
        g11, g12 = inr * a11 + coupling * a21, inr * a12 + coupling * a22
        g21, g22 = coupling * a11 + inl * a21, coupling * a12 + inl * a22
        half_tr, det = 0.5 * (g11 + g22), g11 * g22 - g12 * g21
        root = np.sqrt(np.maximum(half_tr * half_tr - det, 0.0))
        low, high = half_tr - root, half_tr + root
    # As a loop of min() and max() from +-inf would: a NaN eigenvalue is passed over.
    low, high = low[~np.isnan(low)], high[~np.isnan(high)]
    return (float(low.min()) if low.size else math.inf,
            float(high.max()) if high.size else -math.inf)


# The project's own estimators, whose `table` determines every estimate: (INR, INL) at their
# headings kept per table (every AFC run of a batch checks its loop against the same few).
_ESTIMATES: dict[tuple, tuple[Any, Any]] = {}


def _estimates(inertia) -> tuple[Any, Any]:
    """INR and INL (arrays) at the headings in_eigenvalue_range looks at, from `estimate`."""
    import numpy as np

    from wmr_mj.controllers.inertia import ConstantInertia, FuzzyInertia, ModelInertia

    headings = getattr(inertia, "table_phi", None)
    if headings is None:
        headings = [-math.pi + 2.0 * math.pi * k / 1024 for k in range(1025)]
    key = None
    if type(inertia) in (FuzzyInertia, ConstantInertia, ModelInertia):  # not a subclass's
        *scalars, segments = inertia.table
        key = (type(inertia).__qualname__, *scalars, segments.tobytes(),
               np.asarray(headings, dtype=float).tobytes())
        kept = _ESTIMATES.get(key)
        if kept is not None:
            return kept
    pairs = np.array([inertia.estimate(float(phi)) for phi in list(headings)], dtype=float)
    out = (pairs[:, 0], pairs[:, 1])
    if key is not None:
        if len(_ESTIMATES) >= 64:
            _ESTIMATES.clear()
        _ESTIMATES[key] = out
    return out


@jitable
def cascade_step(g, st, phi: float, wr: float, wl: float, px: float, py: float, ar: float,
                 al: float, tr: float, tl: float, x: float, y: float, vx: float, vy: float,
                 ax: float, ay: float, inr: float, inl: float) -> tuple[float, float]:
    """One step of the cascade: the wheel torques (right, left) from the sensors, the reference
    row (position, velocity, acceleration of P) and the IN of this step.

    g = TrackingController.constants; st = its state, updated in place (the velocity error of
    the last step, the filtered accelerations, the AFC estimates, the last step's IN). With the
    algebraic AFC loop it returns the reference torque and leaves the target to
    `algebraic_solve`. Plain scalar code, marked jitable: CPython runs it for any plant, and the
    compiled loop (wmr_mj/compiled_loop.py) compiles this very function with numba. The
    operation order is that of the equations as written: both give the same bits.
    """
    r, b, d, half_r = g[0], g[1], g[2], g[3]
    kpx, kpy, kdx, kdy, dt, ff, alpha = g[4], g[5], g[6], g[7], g[8], g[9], g[10]
    feedback, velocity, afc = g[11], g[12], g[13]
    algebraic, predict, inx = g[14], g[15], g[16]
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
    acc_r, acc_l = wheel_accelerations(ux, uy, c, s, v, w, d, b, r)
    if inx == 0.0:
        tau_r, tau_l = inr * acc_r, inl * acc_l
    else:  # a matrix IN
        tau_r = inr * acc_r + inx * acc_l
        tau_l = inx * acc_r + inl * acc_l
    if afc and algebraic:
        # Solved by algebraic_solve, against the plant's response at this instant.
        st[12], st[13], st[14], st[15] = acc_r, acc_l, tau_r, tau_l
        return tau_r, tau_l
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
        if inx == 0.0:
            er = pr * far - tr
            el = pl * fal - tl
        else:  # the coupling of a matrix IN is constant
            er = pr * far + inx * fal - tr
            el = inx * far + pl * fal - tl
        if predict:
            # One step ahead, D_k = 2 D_k-1 - D_k-2, from the second estimate on. The first
            # (step 0, from the observation of a plant at rest) says no disturbance acted before
            # the run: a disturbance that starts with a step is then over-corrected once, which
            # takes back the kick of the step it acted alone (docs/paper-mapping.md).
            nr, nl = er, el
            if st[11] != 0.0:
                nr, nl = 2.0 * er - st[9], 2.0 * el - st[10]
            st[9], st[10], st[11] = er, el, 1.0
            er, el = nr, nl
        st[5], st[6] = er, el
        tau_r -= er
        tau_l -= el
    return tau_r, tau_l


@jitable
def algebraic_solve(st, resp) -> tuple[float, float]:
    """The algebraic AFC loop's torques: the AFC law tau = tau_ref - (IN a(tau) - tau) at the
    instant of the response, which for a nonsingular IN holds exactly where a(tau) = acc, the
    wheel accelerations the outer loop asks. resp: the plant's response there, (a_r, a_l) =
    A (tau - tau0) + a0 as (A11, A12, A21, A22, a0_r, a0_l, tau0_r, tau0_l) (plants/base.py);
    st: the controller's state, holding cascade_step's target. Solves A (tau - tau0) = acc - a0
    and stores the estimate the law makes there, IN a - tau = tau_ref - tau. Plain scalar code,
    compiled as it is by the compiled loop."""
    ur, ul = st[12] - resp[4], st[13] - resp[5]
    det = resp[0] * resp[3] - resp[1] * resp[2]
    tau_r = resp[6] + (resp[3] * ur - resp[1] * ul) / det
    tau_l = resp[7] + (resp[0] * ul - resp[2] * ur) / det
    st[5], st[6] = st[14] - tau_r, st[15] - tau_l
    return tau_r, tau_l


@jitable
def tracking_step(c, s, ob, ref, resp, x) -> tuple[float, float]:
    """TrackingController.step as a kernel: c = its constants, s = its state, ob the
    observation array, ref the reference row, resp the plant's acceleration response, x the
    logged extras (wmr_mj/schema.py)."""
    g = c[0]
    phi = ob[PHI]
    inr, inl = table_lookup(phi, c[1], c[2], c[3], c[4], c[5], c[6])
    x[INERTIA_R] = inr
    x[INERTIA_L] = inl
    tau_r, tau_l = cascade_step(g, s, phi, ob[WR], ob[WL], ob[PX], ob[PY], ob[AR], ob[AL],
                                ob[TR], ob[TL], ref[0], ref[1], ref[2], ref[3], ref[4], ref[5],
                                inr, inl)
    if g[14]:
        tau_r, tau_l = algebraic_solve(s, resp)
    x[ESTIMATE_R] = s[5]
    x[ESTIMATE_L] = s[6]
    return tau_r, tau_l


@jitable
def tracking_resolve(c, s, resp, x) -> tuple[float, float]:
    """TrackingController.resolve as a kernel."""
    tau_r, tau_l = algebraic_solve(s, resp)
    x[ESTIMATE_R] = s[5]
    x[ESTIMATE_L] = s[6]
    return tau_r, tau_l


# The paper's gains (Sec. 4), for x, y and phi.
KP: tuple[float, float, float] = (0.98, 0.98, 0.98)
KD: tuple[float, float, float] = (0.005, 0.005, 0.005)


class CascadeFactory:
    """The registered factory of one of the three schemes (wmr_mj/registry.py): its keyword
    options, with their defaults, are the `[controller]` table of a scenario."""

    def __init__(self, name: str, feedback: bool, afc: bool) -> None:
        self.name, self.feedback, self.afc = name, feedback, afc

    def __call__(self, *, params: RobotParams, dt: float, form: str = "velocity",
                 kp: Sequence[float] | float = KP, kd: Sequence[float] | float = KD,
                 feedforward: bool = True, accel_filter_hz: float = 0.0,
                 afc_loop: str = "sampled", afc_predict: str = "none",
                 inertia: Mapping[str, Any] | Any = INERTIA_TABLE) -> TrackingController:
        """`inertia`: the `[controller.inertia]` table (controllers/inertia.py), or an IN
        estimator object."""
        if isinstance(inertia, Mapping):
            inertia = make_inertia(inertia, params=params)
        kp3, kd3 = (tuple([float(g)] * 3) if isinstance(g, int | float) else tuple(g)
                    for g in (kp, kd))
        return TrackingController(params, inertia, dt, feedback=self.feedback, afc=self.afc,
                                  name=self.name, form=form, gains=Gains(kp3, kd3),
                                  feedforward=feedforward, accel_filter_hz=accel_filter_hz,
                                  afc_loop=afc_loop, afc_predict=afc_predict)

    def __repr__(self) -> str:
        return f"CascadeFactory({self.name!r})"

    @staticmethod
    def check(sc: dict[str, Any]) -> None:
        """The scenario's `[controller]` table for the cascade, checked (and kp, kd given as one
        number made three) when it is resolved; the IN table is built once to check it."""
        check_scenario(sc)


PD = CascadeFactory("pd", True, False)
AFC = CascadeFactory("afc", False, True)
PD_AFC = CascadeFactory("pd-afc", True, True)


def check_scenario(sc: dict[str, Any]) -> None:
    """Refuse, in one line naming the key, a `[controller]` table the cascade cannot run."""
    from wmr_mj.params import robot_params

    c = sc["controller"]
    choice(c["form"], "controller.form", FORMS)
    for g in ("kp", "kd"):
        v = c[g]
        if is_number(v):
            c[g] = v = [float(v)] * 3
        if not (isinstance(v, list) and len(v) == 3 and all(within(x) for x in v)):
            raise InputError(f"controller.{g}", v,
                             f"a number or 3 numbers [x, y, phi] within ±{MAX_MAGNITUDE:g}")
    if not isinstance(c["feedforward"], bool):
        raise InputError("controller.feedforward", c["feedforward"], "true or false")
    number(sc, "controller.accel_filter_hz", 0.0, lo_open=False)
    zero_or_at_least(c["accel_filter_hz"], "controller.accel_filter_hz", MIN_POSITIVE,
                     " Hz (0 = off)")
    _check_afc_loop(sc)
    make_inertia(c["inertia"], params=robot_params(sc["robot"]))


def _check_afc_loop(sc: dict[str, Any]) -> None:
    """The AFC loop's options, and what the algebraic loop cannot take: it reads the plant's
    acceleration response at the instant, not the sensors, so their noise and bias would not
    enter it (refused rather than silently left out)."""
    c = sc["controller"]
    choice(c["afc_loop"], "controller.afc_loop", AFC_LOOPS)
    choice(c["afc_predict"], "controller.afc_predict", AFC_PREDICTS)
    if c["afc_loop"] != "algebraic" or c["name"] == "pd":
        return
    # As TrackingController refuses them, here too: a sweep refuses before any run.
    if c["accel_filter_hz"]:
        raise InputError("controller.accel_filter_hz", c["accel_filter_hz"],
                         "0 with controller.afc_loop = 'algebraic' (a filter has no direct "
                         "feedthrough: it would break the algebraic loop)")
    if c["afc_predict"] != "none":
        raise InputError("controller.afc_predict", c["afc_predict"],
                         "'none' with controller.afc_loop = 'algebraic' (its estimate is of the "
                         "same instant: there is nothing to predict)")
    for k, v in sc["sensors"].items():
        # (The laser's table feeds the reference, never the controller.)
        if not isinstance(v, dict) and v != 0:
            raise InputError(f"sensors.{k}", v, "0 with controller.afc_loop = 'algebraic' (it "
                             "reads the plant's acceleration response, not the sensors)")
