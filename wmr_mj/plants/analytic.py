"""The paper's ideal model: Eqs. 1-6 reduced to wheel speeds (docs/paper-mapping.md, "Model"),
integrated with ode3.

State: pose of A (x, y, phi), wheel angles and wheel speeds. No slip, no friction, no castor:
the model the paper simulated in Simulink.

The step is one scalar function, `ode3_step`, run once per control step inside the plant's
kernel (`analytic_step`, plants/base.py's PlantKernel). The compiled loop compiles it; the
plant's methods and the Python loop run the very same function as Python. Both give the same
bits: numba compiles without fast-math (no fused multiply-add, no reordering) and calls the same
libm (tests/test_bench.py checks it).
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence
from importlib.util import find_spec
from math import cos, isinf, sin

import numpy as np

from wmr_mj.jitable import jitable
from wmr_mj.params import ReducedModel, RobotParams
from wmr_mj.plants.base import Observation, PlantKernel
from wmr_mj.plants.ode3 import A21, A32, B1, B2, B3
from wmr_mj.schema import AL, AR, OBS, PHI, PX, PY, RESPONSE_SIZE, TL, TR, WL, WR, T, X, Y

# Beyond this the numbers mean nothing physically, and float overflow is near.
_LIMIT = 1e150


@jitable
def ode3_step(s: MutableSequence[float], k: Sequence[float], fr: float, fl: float
              ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """One Bogacki-Shampine step of the reduced model, in place on the state.

    s = [x, y, phi, theta_r, theta_l, omega_r, omega_l]; k = (h, r/2, r/(2b), the Vbar
    coefficient, Mbar^-1 [0,0], Mbar^-1 [0,1], d); fr, fl the total wheel torques (motor +
    disturbance), held over the step. Returns what the sensors see after it: x, y, phi,
    omega_r, omega_l, the step's mean wheel accelerations and P (px, py).

    The state derivative f(phi, omega_r, omega_l) is written out three times (the stages); only
    phi and the wheel speeds enter it.
    """
    h, r2, r2b, cor, m11, m12, d = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    x, y, phi, thr, thl, wr, wl = s[0], s[1], s[2], s[3], s[4], s[5], s[6]
    # Stage 1 at the state.
    v1 = r2 * (wr + wl)
    w1 = r2b * (wr - wl)
    c = cor * w1
    gr, gl = fr - c * wl, fl + c * wr
    ar1, al1 = m11 * gr + m12 * gl, m12 * gr + m11 * gl
    # Stage 2 at state + h A21 k1.
    p2, wr2, wl2 = phi + h * A21 * w1, wr + h * A21 * ar1, wl + h * A21 * al1
    v2 = r2 * (wr2 + wl2)
    w2 = r2b * (wr2 - wl2)
    c = cor * w2
    gr, gl = fr - c * wl2, fl + c * wr2
    ar2, al2 = m11 * gr + m12 * gl, m12 * gr + m11 * gl
    # Stage 3 at state + h A32 k2.
    p3, wr3, wl3 = phi + h * A32 * w2, wr + h * A32 * ar2, wl + h * A32 * al2
    v3 = r2 * (wr3 + wl3)
    w3 = r2b * (wr3 - wl3)
    c = cor * w3
    gr, gl = fr - c * wl3, fl + c * wr3
    ar3, al3 = m11 * gr + m12 * gl, m12 * gr + m11 * gl
    if isinf(phi) or isinf(p2) or isinf(p3):
        # What math.cos raises in CPython; compiled code would return NaN instead.
        raise ValueError("math domain error")
    # The Bogacki-Shampine weights.
    x += h * (B1 * (v1 * cos(phi)) + B2 * (v2 * cos(p2)) + B3 * (v3 * cos(p3)))
    y += h * (B1 * (v1 * sin(phi)) + B2 * (v2 * sin(p2)) + B3 * (v3 * sin(p3)))
    phi += h * (B1 * w1 + B2 * w2 + B3 * w3)
    thr += h * (B1 * wr + B2 * wr2 + B3 * wr3)
    thl += h * (B1 * wl + B2 * wl2 + B3 * wl3)
    wr_new = wr + h * (B1 * ar1 + B2 * ar2 + B3 * ar3)
    wl_new = wl + h * (B1 * al1 + B2 * al2 + B3 * al3)
    s[0], s[1], s[2], s[3], s[4], s[5], s[6] = x, y, phi, thr, thl, wr_new, wl_new
    if isinf(phi):
        raise ValueError("math domain error")
    # The accelerometer reports the step's mean acceleration: what the wheels actually did.
    return (x, y, phi, wr_new, wl_new, (wr_new - wr) / h, (wl_new - wl) / h,
            x + d * cos(phi), y + d * sin(phi))


@jitable
def acceleration_response(s: Sequence[float], k: Sequence[float], dist_r: float, dist_l: float
                          ) -> tuple[float, float, float, float, float, float, float, float]:
    """The wheel accelerations' response to the motor torques at state s with this
    disturbance: Mbar^-1 (tau + dist - Vbar eta), affine in tau, as (A11, A12, A21, A22, a0_r,
    a0_l, tau0_r, tau0_l) about tau0 = 0 (plants/base.py). Exactly ode3_step's first stage:
    the acceleration at the start of the step."""
    r2b, cor, m11, m12 = k[2], k[3], k[4], k[5]
    wr, wl = s[5], s[6]
    c = cor * (r2b * (wr - wl))
    gr, gl = dist_r - c * wl, dist_l + c * wr
    return m11, m12, m12, m11, m11 * gr + m12 * gl, m12 * gr + m11 * gl, 0.0, 0.0


# The plant's kernel (plants/base.py, PlantKernel), run as Python by the methods below and
# compiled by the loop. c = (dt, ode3_step's constants, the state's bound); s = ode3_step's state.


@jitable
def analytic_step(c, s, ob, tau_r: float, tau_l: float, dist_r: float, dist_l: float) -> None:
    """One control step of the reduced model; an ideal torque sensor reads the motor torque,
    not the disturbance."""
    (ob[X], ob[Y], ob[PHI], ob[WR], ob[WL], ob[AR], ob[AL], ob[PX], ob[PY]) = ode3_step(
        s, c[1], tau_r + dist_r, tau_l + dist_l)
    ob[T] += c[0]
    ob[TR] = tau_r
    ob[TL] = tau_l


@jitable
def analytic_health(c, s, ob) -> bool:
    """Seven comparisons, each false for NaN and infinity as for anything beyond the bound."""
    lim = c[2]
    return (abs(s[0]) <= lim and abs(s[1]) <= lim and abs(s[2]) <= lim and abs(s[3]) <= lim
            and abs(s[4]) <= lim and abs(s[5]) <= lim and abs(s[6]) <= lim)


@jitable
def analytic_respond(c, s, ob, dist_r: float, dist_l: float, resp) -> None:
    """The acceleration response at the current state, into `resp`."""
    (resp[0], resp[1], resp[2], resp[3], resp[4], resp[5], resp[6],
     resp[7]) = acceleration_response(s, c[1], dist_r, dist_l)


@jitable
def analytic_refine(c, s, tau_r: float, tau_l: float, resp) -> bool:
    """The reduced model is affine in tau: the response holds at any torques."""
    return True


class AnalyticPlant:
    """Mbar eta_dot + Vbar(eta) eta = tau + tau_d, with the kinematics of Eq. 4 for the pose."""

    name = "analytic"

    def __init__(self, params: RobotParams, dt: float = 0.001, *, compiled: bool = True
                 ) -> None:
        """`compiled=False` keeps its runs in the Python loop even where numba is installed."""
        self.params = params
        self.dt = float(dt)
        (a, c), _ = ReducedModel(params).M
        det = a * a - c * c
        p = params
        self._d = float(p.d)
        cor = p.r**2 / (2.0 * p.b) * p.mc * p.d  # Vbar's coefficient, times phi_dot
        # ode3_step's constants, in its order (plain floats: see ode3_step's docstring).
        self._k = tuple(float(v) for v in (self.dt, p.r / 2.0, p.r / (2.0 * p.b), cor,
                                           a / det, -c / det, p.d))
        # Offered to the compiled loop where asked for and numba is there to compile it.
        self.compiled = bool(compiled) and find_spec("numba") is not None
        self._s = np.zeros(7)  # ode3_step's state, updated in place
        # The observation and the response as lists for the kernel run as Python, as arrays for
        # compiled code (the loop copies one into the other: PlantKernel); the state's memory as
        # a memoryview there (Python floats).
        self._ob = np.zeros(len(OBS))
        self._resp = np.full(RESPONSE_SIZE, math.nan)
        self.response = self._resp.tolist()
        self._c = (self.dt, self._k, _LIMIT)
        self._py = self._kernel(memoryview(self._s), self._ob.tolist(), self.response)
        self.obs = Observation()
        self.reset(0.0, 0.0, 0.0)

    def _kernel(self, s, ob, resp) -> PlantKernel:
        return PlantKernel(analytic_step, analytic_health, self._c, s, ob, resp,
                           analytic_respond, analytic_refine, analytic_step)

    def kernel(self, compiled: bool) -> PlantKernel | None:
        """The plant's step as a PlantKernel (plants/base.py); for compiled code only where the
        plant was built `compiled`."""
        if not compiled:
            return self._py
        return self._kernel(self._s, self._ob, self._resp) if self.compiled else None

    def reset(self, x: float, y: float, phi: float, wr: float = 0.0, wl: float = 0.0) -> None:
        self._s[:] = (float(x), float(y), float(phi), 0.0, 0.0, float(wr), float(wl))
        s = self._s.tolist()
        ob = self._py.obs
        ob[T] = ob[AR] = ob[AL] = ob[TR] = ob[TL] = 0.0
        ob[X], ob[Y], ob[PHI] = s[0], s[1], s[2]
        ob[PX] = s[0] + self._d * math.cos(s[2])
        ob[PY] = s[1] + self._d * math.sin(s[2])
        ob[WR], ob[WL] = s[5], s[6]
        self.obs.load(ob)

    def step(self, tau_r: float, tau_l: float, dist_r: float, dist_l: float) -> None:
        k = self._py
        analytic_step(k.constants, k.state, k.obs, tau_r, tau_l, dist_r, dist_l)
        self.obs.load(k.obs)

    def respond(self, dist_r: float, dist_l: float) -> None:
        """The acceleration response at the current state (plants/base.py)."""
        k = self._py
        analytic_respond(k.constants, k.state, k.obs, dist_r, dist_l, k.response)

    # The reduced model is affine in tau: respond leaves nothing half done.
    step_responded = step

    def response_matrix(self) -> tuple[float, float, float, float]:
        """A of the acceleration response, (A11, A12, A21, A22): Mbar^-1 at any state."""
        k = self._k
        return k[4], k[5], k[5], k[4]

    @property
    def state(self) -> tuple[float, ...]:
        """(x, y, phi, theta_r, theta_l, omega_r, omega_l)."""
        return tuple(float(v) for v in self._s)

    def health(self) -> str | None:
        """Called after every step: the common case is analytic_health's seven comparisons."""
        k = self._py
        if analytic_health(k.constants, k.state, k.obs):
            return None
        for v in self._s.tolist():
            if not math.isfinite(v):
                return "non-finite state"
            if abs(v) > _LIMIT:
                return "state beyond 1e150"
        return None

    @property
    def env_contacts(self) -> int:
        return 0
