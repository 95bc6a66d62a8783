"""The compiled loop's kernels: one numba function per plant that runs a chunk of control steps
(IN table, cascade, log row, plant step, sensor noise, health check) without returning to
Python.

Nothing here is a second copy of the physics or the control. A kernel calls the very functions
the Python loop calls (`table_lookup`, `cascade_step`, `algebraic_solve`, `observe`,
`ode3_step`, `acceleration_response`, `linear_response`, `response_holds`), compiled as they are,
and MuJoCo's own `mj_step` (or `mj_step1`, `mj_forwardSkip`, `mj_step2` for the algebraic AFC
loop) through its C entry points on the same MjModel and MjData. What a kernel adds is the glue
the Python loop and the plants do with attributes, in the same order: that of `_PythonSteps` in
wmr_mj/loop.py and of MujocoPlant.respond / refine. Change one, change the other
(tests/test_compiled_loop.py compares them to the bit).

Importing this module imports numba and compiles nothing; the first call compiles, or loads
numba's cache beside this file.
"""

from __future__ import annotations

import math
from pathlib import Path

import llvmlite.binding as llvm
import mujoco
import numba

from wmr_mj.compiled_loop import (
    CONTACT_STEPS,
    DONE,
    EVENTS,
    IN_CONTACT,
    TOO_FAR,
    UNHEALTHY,
    UNSOLVED,
    K,
)
from wmr_mj.controllers.inertia import table_lookup
from wmr_mj.controllers.tracking import algebraic_solve, cascade_step
from wmr_mj.kernel_cache import kernel_cache_dir
from wmr_mj.loop import ALGEBRAIC_SOLVES
from wmr_mj.plants.analytic import acceleration_response, compiled_ode3_step
from wmr_mj.plants.mujoco_plant import (
    PERTURBATION,
    STAGE_VEL,
    linear_response,
    observe,
    response_holds,
)


def _mujoco_library() -> Path:
    """The libmujoco the mujoco package loaded (libmujoco.so.X.Y.Z on Linux, .dylib on macOS,
    mujoco.dll on Windows)."""
    here = Path(mujoco.__file__).parent
    found = sorted(p for pat in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
                   for p in here.glob(pat))
    if not found:
        raise ImportError(f"no MuJoCo shared library beside {here}")
    return found[0]


# The JIT resolves mj_step by name in that library: the compiled call is the one the bindings
# make, with the same process-wide state (warning handler, plugins).
llvm.load_library_permanently(str(_mujoco_library()))
# mj_step(const mjModel* m, mjData* d), the pointers passed as integers (MjModel._address).
_mj_step = numba.types.ExternalFunction(
    "mj_step", numba.types.void(numba.types.intp, numba.types.intp))
# The algebraic AFC loop's step: mj_step1, the acceleration stage again (mj_forwardSkip(m, d,
# int skipstage, int skipsensor)), mj_step2.
_mj_step1 = numba.types.ExternalFunction(
    "mj_step1", numba.types.void(numba.types.intp, numba.types.intp))
_mj_step2 = numba.types.ExternalFunction(
    "mj_step2", numba.types.void(numba.types.intp, numba.types.intp))
_mj_forward_skip = numba.types.ExternalFunction(
    "mj_forwardSkip", numba.types.void(numba.types.intp, numba.types.intp, numba.types.intc,
                                       numba.types.intc))

# numba's cache is keyed on each function's own file only: the folder is keyed on every source
# compiled here (wmr_mj/kernel_cache.py). Set for this module's compilations, restored at its end.
_saved_cache_dir = numba.config.CACHE_DIR
numba.config.CACHE_DIR = kernel_cache_dir(numba.__version__, mujoco.__version__)
_jit = numba.njit(cache=True)
_lookup = _jit(table_lookup)
_cascade = _jit(cascade_step)
_algebraic_solve = _jit(algebraic_solve)
_observe = _jit(observe)
_ode3 = compiled_ode3_step()
_analytic_response = _jit(acceleration_response)
_linear_response = _jit(linear_response)
_response_holds = _jit(response_holds)


@_jit
def _control(k, ob, g, st, tab, ref, dist, buf, resp):
    """The controller's half of step k: IN, torques and the log row. Returns the motor and the
    disturbance torques for the plant. resp: the plant's acceleration response (the algebraic
    AFC loop's)."""
    phi = ob[3]
    inr, inl = _lookup(phi, tab[0], tab[1], tab[2], tab[3], tab[4], tab[5])
    rk = ref[k]
    tau_r, tau_l = _cascade(g, st, phi, ob[6], ob[7], ob[4], ob[5], ob[8], ob[9], ob[10],
                            ob[11], rk[0], rk[1], rk[2], rk[3], rk[4], rk[5], inr, inl)
    if g[14]:
        tau_r, tau_l = _algebraic_solve(st, resp)
    dr, dl = dist[k, 0], dist[k, 1]
    row = buf[k]
    # LOG_COLUMNS, then the estimate made at this step (wmr_mj/loop.py).
    row[0], row[1], row[2], row[3], row[4], row[5] = ob[0], ob[4], ob[5], ob[1], ob[2], ob[3]
    row[6], row[7], row[8], row[9], row[10], row[11] = ob[6], ob[7], tau_r, tau_l, dr, dl
    row[12], row[13], row[14], row[15] = inr, inl, st[5], st[6]
    return tau_r, tau_l, dr, dl


@_jit
def _sense(k, ob, noise, noisy, ba, bt):
    """Sensors.apply: the noise of step k, then the biases."""
    if noisy:
        if noise.shape[0]:
            ob[8] += noise[k, 0]
            ob[9] += noise[k, 1]
            ob[10] += noise[k, 2]
            ob[11] += noise[k, 3]
        ob[8] += ba
        ob[9] += ba
        ob[10] += bt
        ob[11] += bt


@_jit
def _mujoco_linearise(ma, da, ctrl, qacc, ix, tr, tl, a0r, a0l, hr, hl, resp):
    """MujocoPlant._linearise."""
    ctrl[ix[0]] = tr + hr
    _mj_forward_skip(ma, da, STAGE_VEL, 1)
    a1r, a1l = qacc[ix[2]], qacc[ix[3]]
    ctrl[ix[0]] = tr
    ctrl[ix[1]] = tl + hl
    _mj_forward_skip(ma, da, STAGE_VEL, 1)
    a2r, a2l = qacc[ix[2]], qacc[ix[3]]
    ctrl[ix[1]] = tl
    (resp[0], resp[1], resp[2], resp[3], resp[4], resp[5], resp[6], resp[7]) = _linear_response(
        tr, tl, a0r, a0l, a1r, a1l, a2r, a2l, hr, hl)


@_jit
def _mujoco_respond(ma, da, ctrl, qfrc, qacc, ix, dr, dl, resp):
    """MujocoPlant.respond."""
    qfrc[ix[2]] = dr
    qfrc[ix[3]] = dl
    _mj_step1(ma, da)
    tr, tl = ctrl[ix[0]], ctrl[ix[1]]
    _mj_forward_skip(ma, da, STAGE_VEL, 1)
    a0r, a0l = qacc[ix[2]], qacc[ix[3]]
    _mujoco_linearise(ma, da, ctrl, qacc, ix, tr, tl, a0r, a0l, PERTURBATION, PERTURBATION,
                      resp)


@_jit
def _mujoco_refine(ma, da, ctrl, qacc, ix, tr, tl, resp):
    """MujocoPlant.refine."""
    ctrl[ix[0]] = tr
    ctrl[ix[1]] = tl
    _mj_forward_skip(ma, da, STAGE_VEL, 1)
    a0r, a0l = qacc[ix[2]], qacc[ix[3]]
    if _response_holds(resp, tr, tl, a0r, a0l):
        return True
    hr = PERTURBATION if tr >= resp[6] else -PERTURBATION
    hl = PERTURBATION if tl >= resp[7] else -PERTURBATION
    _mujoco_linearise(ma, da, ctrl, qacc, ix, tr, tl, a0r, a0l, hr, hl, resp)
    return False


@_jit
def _too_far(ref, k, ob, max_error):
    # ref[k, i], not a row view ref[k]: this runs every step, and a view's reference counting
    # costs more than the test.
    return not (abs(ref[k, 0] - ob[4]) <= max_error and abs(ref[k, 1] - ob[5]) <= max_error)


@_jit
def mujoco_chunk(k0, k1, ma, da, dt, qpos, qvel, qacc, sens, ctrl, qfrc, warn, bad, ix, d, ob,
                 g, st, tab, ref, dist, noise, noisy, ba, bt, buf, max_error, pos, resp):
    """Steps k0..k1-1 on MuJoCo (MujocoPlant.step, or respond and step_responded for the
    algebraic AFC loop, g[14]). ix: actuator r, l; wheel dof r, l; sensordata of torque r, l,
    touch_all, touch_floor; 1 with an environment. warn is a live view of MuJoCo's warning
    counters, bad the ones that end a run."""
    algebraic = g[14]
    for k in range(k0, k1):
        pos[K] = k
        if algebraic:
            _mujoco_respond(ma, da, ctrl, qfrc, qacc, ix, dist[k, 0], dist[k, 1], resp)
        tau_r, tau_l, dr, dl = _control(k, ob, g, st, tab, ref, dist, buf, resp)
        if algebraic:  # the loop's Newton iterations (wmr_mj/loop.py)
            solves = 1
            while not _mujoco_refine(ma, da, ctrl, qacc, ix, tau_r, tau_l, resp):
                if solves == ALGEBRAIC_SOLVES:
                    return UNSOLVED
                tau_r, tau_l = _algebraic_solve(st, resp)
                solves += 1
            row = buf[k]
            row[8], row[9], row[14], row[15] = tau_r, tau_l, st[5], st[6]
        ctrl[ix[0]] = tau_r
        ctrl[ix[1]] = tau_l
        qfrc[ix[2]] = dr
        qfrc[ix[3]] = dl
        if algebraic:
            _mj_step2(ma, da)
        else:
            _mj_step(ma, da)
        ob[8] = qacc[ix[2]]
        ob[9] = qacc[ix[3]]
        # MuJoCo's clock is time += timestep; a reset on a bad acceleration is caught below and
        # sync() reads the real clock back.
        ob[0] += dt
        (ob[1], ob[2], ob[3], ob[4], ob[5], ob[6], ob[7], ob[10], ob[11]) = _observe(
            qpos, qvel, sens, ob[3], d, ix[2], ix[3], ix[4], ix[5])
        if ix[8]:  # MujocoPlant._count_contact
            if sens[ix[6]] > sens[ix[7]]:
                pos[CONTACT_STEPS] += 1
                if not pos[IN_CONTACT]:
                    pos[EVENTS] += 1
                pos[IN_CONTACT] = 1
            else:
                pos[IN_CONTACT] = 0
        _sense(k, ob, noise, noisy, ba, bt)
        # MujocoPlant.health, then the error bound, every step (wmr_mj/loop.py)
        for w in bad:
            if warn[w] > 0:
                return UNHEALTHY
        if not (math.isfinite(ob[1]) and math.isfinite(ob[2])
                and math.isfinite(ob[6]) and math.isfinite(ob[7])):
            return UNHEALTHY
        if _too_far(ref, k, ob, max_error):
            return TOO_FAR
    return DONE


@_jit
def analytic_chunk(k0, k1, s, kc, dt, limit, ob, g, st, tab, ref, dist, noise, noisy, ba, bt,
                   buf, max_error, pos, resp):
    """Steps k0..k1-1 on the analytic plant (AnalyticPlant.step, after respond for the
    algebraic AFC loop, g[14]); s its state, kc its constants."""
    algebraic = g[14]
    for k in range(k0, k1):
        pos[K] = k
        if algebraic:
            (resp[0], resp[1], resp[2], resp[3], resp[4], resp[5], resp[6],
             resp[7]) = _analytic_response(s, kc, dist[k, 0], dist[k, 1])
        tau_r, tau_l, dr, dl = _control(k, ob, g, st, tab, ref, dist, buf, resp)
        (ob[1], ob[2], ob[3], ob[6], ob[7], ob[8], ob[9], ob[4], ob[5]) = _ode3(
            s, kc, tau_r + dr, tau_l + dl)
        ob[0] += dt
        ob[10], ob[11] = tau_r, tau_l
        _sense(k, ob, noise, noisy, ba, bt)
        # AnalyticPlant.health, then the error bound, every step. One comparison a value
        # (false for NaN and infinity as for anything beyond the bound), written out: cheaper
        # than a loop over s.
        if not (abs(s[0]) <= limit and abs(s[1]) <= limit and abs(s[2]) <= limit
                and abs(s[3]) <= limit and abs(s[4]) <= limit and abs(s[5]) <= limit
                and abs(s[6]) <= limit):
            return UNHEALTHY
        if _too_far(ref, k, ob, max_error):
            return TOO_FAR
    return DONE


numba.config.CACHE_DIR = _saved_cache_dir
