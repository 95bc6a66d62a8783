"""Which runs take the compiled loop, and the glue between it and the plant and controller
objects.

For the built-in cascade (`TrackingController` with the fuzzy, a constant or the model IN,
either AFC loop) on the built-in plants, run_loop hands chunks of steps to a compiled kernel
(wmr_mj/kernels.py) instead of stepping in Python. While a run is in a kernel its state lives
in arrays here (the observation as `OBS`, the controller's state, the acceleration response,
the contact counters); `sync` puts it back on the objects, so that after run_loop they read as
the Python loop leaves them.

Any other controller, plant, sensor model or IN estimator (a user's), kernels that cannot load
(numba missing, say), or WMR_MJ_NO_COMPILE=1: `compile_loop` gives None and the Python loop
runs. Both paths give the same bits (tests/test_compiled_loop.py).

One difference in kind: a MuJoCo *fatal* error inside a kernel (mju_error, such as an arena
overflow) ends the process with MuJoCo's own one-line message and exit status 1, where the
bindings would raise mujoco.FatalError. This robot never comes near it: a run into the
roundabout's island uses 20 kB of its 14 MB arena (10 contacts at most).
"""

from __future__ import annotations

import os

import numpy as np

# The observation as an array, in Observation.__slots__ order.
OBS = ("t", "x", "y", "phi", "px", "py", "wr", "wl", "ar", "al", "tr", "tl")
# What a kernel returns: it ran to the chunk's end, the plant's health check failed (the caller
# asks the plant why), the tracking error passed divergence.max_error, or the algebraic AFC
# loop found no torques.
DONE, UNHEALTHY, TOO_FAR, UNSOLVED = 0, 1, 2, 3
# Slots of the integer array `pos`, which outlives an exception raised inside a kernel.
K, IN_CONTACT, EVENTS, CONTACT_STEPS = range(4)


def _mujoco_args(plant) -> tuple:
    """What kernels.mujoco_chunk reads and writes of a MujocoPlant, before the common part."""
    from wmr_mj.plants.mujoco_plant import _BAD_WARNINGS

    m, d = plant.model, plant.data
    ix = np.array([plant._ar, plant._al, plant._vr, plant._vl, plant._str, plant._stl,
                   plant._touch_all, plant._touch_floor, int(plant._has_env)], dtype=np.int64)
    bad = np.array([int(w) for w in _BAD_WARNINGS], dtype=np.int64)
    # d.warning.number is a live view of MuJoCo's warning counters (not a copy).
    return (m._address, d._address, float(m.opt.timestep), plant._qpos, plant._qvel,
            plant._qacc,
            plant._sens, plant._ctrl, plant._qfrc, d.warning.number, bad, ix, float(plant._d))


def _analytic_args(plant) -> tuple:
    """What kernels.analytic_chunk reads and writes of an AnalyticPlant (its ode3 state, in
    place), before the common part."""
    from wmr_mj.plants.analytic import _LIMIT

    return (plant._s, plant._k, float(plant.dt), _LIMIT)


class CompiledSteps:
    """Steps k0..k1-1 of one run through a kernel; the state lives in arrays here while it
    runs, and `sync` puts it back on the plant and controller objects."""

    def __init__(self, plant, controller, sensors, ref: np.ndarray, dist: np.ndarray,
                 buf: np.ndarray, max_error: float) -> None:
        from wmr_mj import kernels
        from wmr_mj.plants.mujoco_plant import MujocoPlant

        self.plant, self.controller = plant, controller
        self._max_error = float(max_error)
        self._buf = buf
        self.ob = np.array([getattr(plant.obs, f) for f in OBS], dtype=float)
        self.st = np.array(controller.state, dtype=float)
        self.pos = np.zeros(4, dtype=np.int64)
        # The plant's acceleration response, which the algebraic AFC loop fills and reads.
        self.resp = np.array(plant.response, dtype=float)
        noise = sensors.noise
        common = (self.ob, controller.constants, self.st, controller.inertia.table,
                  np.ascontiguousarray(ref, dtype=float), np.ascontiguousarray(dist, dtype=float),
                  np.zeros((0, 4)) if noise is None else noise, bool(sensors.active),
                  float(sensors.ba), float(sensors.bt), buf, float(max_error), self.pos,
                  self.resp)
        if isinstance(plant, MujocoPlant):
            self.pos[IN_CONTACT] = int(plant._in_contact)
            self.pos[EVENTS] = plant._contact_events
            self.pos[CONTACT_STEPS] = plant.contact_steps
            self._fn, self._args = kernels.mujoco_chunk, _mujoco_args(plant) + common
        else:
            self._fn, self._args = kernels.analytic_chunk, _analytic_args(plant) + common
        # Compile (or load the cache) now with a zero-step chunk: inside run_loop, whose handler
        # takes ValueError for a diverged run, a compile error would pass for one.
        self._fn(0, 0, *self._args)

    def __call__(self, k0: int, k1: int) -> str | None:
        """None if steps k0..k1-1 all ran; otherwise why the run diverged at step self.k
        (as wmr_mj/loop.py's Python steps)."""
        from wmr_mj.loop import too_far, unsolved

        code = self._fn(k0, k1, *self._args)
        if code == UNHEALTHY:
            self.sync()  # the plant's health() reads its observation
            return self.plant.health() or "non-finite state"
        if code == TOO_FAR:
            return too_far(self._max_error)
        if code == UNSOLVED:
            return unsolved()
        return None

    @property
    def k(self) -> int:
        """The step being run when the chunk returned (or raised)."""
        return int(self.pos[K])

    def sync(self) -> None:
        """Put the state back on the plant's observation and the controller (as the Python loop
        leaves them)."""
        from wmr_mj.plants.mujoco_plant import MujocoPlant

        o, ob = self.plant.obs, self.ob.tolist()
        for f, v in zip(OBS, ob, strict=True):
            setattr(o, f, v)
        c = self.controller
        c.state[:] = self.st.tolist()
        c.estimate_r, c.estimate_l = c.state[5], c.state[6]
        # The IN of the last step whose controller ran: the row of step k, or of k - 1 where
        # step k stopped in the IN table (a non-finite heading) before writing it.
        k = int(self.pos[K])
        row = self._buf[k] if k == 0 or not np.isnan(self._buf[k, 12]) else self._buf[k - 1]
        if not np.isnan(row[12]):
            c.inertia_r, c.inertia_l = float(row[12]), float(row[13])
        p = self.plant
        p.response[:] = self.resp.tolist()
        if isinstance(p, MujocoPlant):
            o.t = p.data.time
            p._in_contact = bool(self.pos[IN_CONTACT])
            p._contact_events = int(self.pos[EVENTS])
            p.contact_steps = int(self.pos[CONTACT_STEPS])


def compile_loop(plant, controller, sensors, ref: np.ndarray, dist: np.ndarray,
                 buf: np.ndarray, max_error: float) -> CompiledSteps | None:
    """The compiled steps for this run, or None where the Python loop must run it."""
    from wmr_mj.controllers.inertia import ConstantInertia, FuzzyInertia, ModelInertia
    from wmr_mj.controllers.tracking import TrackingController
    from wmr_mj.plants.analytic import AnalyticPlant
    from wmr_mj.plants.mujoco_plant import MujocoPlant
    from wmr_mj.sensors import Sensors

    if os.environ.get("WMR_MJ_NO_COMPILE", "") not in ("", "0"):
        return None
    # Exact types: a subclass may override a step the compiled chunk would bypass.
    if type(controller) is not TrackingController or type(sensors) is not Sensors:
        return None
    if type(controller.inertia) not in (FuzzyInertia, ConstantInertia, ModelInertia):
        return None
    if type(plant) is AnalyticPlant:
        if not plant.compiled:
            return None
    elif type(plant) is not MujocoPlant:
        return None
    if not _kernels_available():
        return None
    return CompiledSteps(plant, controller, sensors, ref, dist, buf, max_error)


_AVAILABLE: list[bool] = []


def _kernels_available() -> bool:
    """Whether wmr_mj.kernels loads here; if not, say why once and run the Python loop (same
    results, slower) rather than fail the run."""
    if not _AVAILABLE:
        try:
            import wmr_mj.kernels  # noqa: F401
        except (ImportError, OSError, RuntimeError) as e:
            import sys

            print(f"wmr-mj: the compiled loop is unavailable ({e}); running the Python loop",
                  file=sys.stderr)
            _AVAILABLE.append(False)
        else:
            _AVAILABLE.append(True)
    return _AVAILABLE[0]
