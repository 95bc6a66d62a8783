"""The Gymnasium environment `wmr_mj/Tracking-v0`: one scenario, with the agent as its controller.

    env = gymnasium.make("wmr_mj/Tracking-v0", plant="analytic", duration=20.0,
                         disturbance="feasible")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The scenario is built as a run builds it (wmr_mj.build: plant, reference table, disturbance
table, sensor model) and stepped as a run steps it (wmr_mj/loop.py), one control step per
`step`: the action's torques and the step's disturbance to the plant, the sensor model, the
plant's health check and the tracking-error bound, as one compiled call of the loop body where
the plant and sensors have compiled kernels (compiled_loop.compile_one_step), through their
Python methods otherwise (the same bits). So a controller driven through `step` from the
observation and reference in `info` makes the same run, to the bit, as `wmr-mj run` with that
controller (tests/test_gym_env.py). docs/api.md ("Gymnasium") documents the arguments, spaces,
reward and episode ends.
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Mapping
from math import cos, sin
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # the extra is not installed
    raise ImportError(f"wmr_mj.gym_env needs gymnasium: pip install 'wmr-mj[gym]' ({e})") from e

from wmr_mj.build import build, initial_state
from wmr_mj.compiled_loop import compile_one_step
from wmr_mj.divergence import explained, friction_note, plant_friction_bound
from wmr_mj.errors import MAX_MAGNITUDE, MAX_SEED, InputError, is_number
from wmr_mj.loop import step_time, too_far
from wmr_mj.params import friction_torque_limit
from wmr_mj.plants.base import Observation
from wmr_mj.scenario import resolve
from wmr_mj.sensors import Sensors

# The observation vector, in order (docs/api.md: units and frames).
OBSERVATION = ("error_x", "error_y", "error_rate_x", "error_rate_y",
               "wheel_speed_r", "wheel_speed_l", "wheel_accel_r", "wheel_accel_l")
# Scenario keys the environment takes as arguments (None: the scenario's or the default's).
SCENARIO_KEYS = ("plant", "trajectory", "disturbance", "duration", "dt", "seed", "sensors",
                 "robot", "divergence", "environment")
# A key given as a string names its table's entry (trajectory = "leaf").
_NAMING = {"trajectory": "name", "disturbance": "name", "environment": "name",
           "robot": "preset"}
# What `step` reads of the reference, disturbance and sensor noise, converted to Python floats
# this many rows at a time: element-wise numpy indexing costs more than the step's arithmetic.
_CHUNK = 4096
EFFORT_WEIGHT = 1e-3

# The sensor readings a controller gets (Observation's fields), as an immutable record: each
# `info` holds its own, so that a stored info does not change with the next step.
Reading = namedtuple("Reading", Observation.__slots__)
_read = attrgetter(*Observation.__slots__)
_new_reading = tuple.__new__  # Reading._make without its length check (the getter gives 12)


class _Agent:
    """What build() is given as the run's controller: the agent, outside the environment, is
    the controller, so nothing of the scenario's `[controller]` is built or stepped here."""

    name = "agent"


class TrackingEnv(gymnasium.Env):
    """A scenario of wmr-mj as a Gymnasium environment: track the reference of P with the two
    wheel torques (docs/api.md, "Gymnasium").

    Arguments: `scenario`, a table shaped like a scenario TOML file or the path of one, merged
    over the defaults; then any of SCENARIO_KEYS, which take precedence (`trajectory`,
    `disturbance`, `environment` and `robot` may be a name or a table); `max_torque` (N m, the
    action bound; default: the friction-torque bound plus the scenario's largest disturbance
    torque) and `effort_weight` (the reward's effort term). Bad input raises
    wmr_mj.errors.InputError, naming the key.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, scenario: Mapping[str, Any] | str | Path | None = None, *,
                 plant: str | None = None, trajectory: str | Mapping[str, Any] | None = None,
                 disturbance: str | Mapping[str, Any] | None = None,
                 duration: float | None = None, dt: float | None = None,
                 seed: int | None = None, sensors: Mapping[str, Any] | None = None,
                 robot: str | Mapping[str, Any] | None = None,
                 divergence: Mapping[str, Any] | None = None,
                 environment: str | Mapping[str, Any] | None = None,
                 max_torque: float | None = None, effort_weight: float = EFFORT_WEIGHT,
                 render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise InputError("render_mode", render_mode, "None (the environment does not render)")
        given = {"plant": plant, "trajectory": trajectory, "disturbance": disturbance,
                 "duration": duration, "dt": dt, "seed": seed, "sensors": sensors,
                 "robot": robot, "divergence": divergence, "environment": environment}
        overrides: dict[str, Any] = {}
        for key in SCENARIO_KEYS:
            value = given[key]
            if value is None:
                continue
            if key in _NAMING and isinstance(value, str):
                value = {_NAMING[key]: value}
            overrides[key] = dict(value) if isinstance(value, Mapping) else value
        sc = resolve(scenario, overrides)
        parts = build(sc, controller=_Agent())
        self.scenario: dict[str, Any] = sc
        self.params = parts.params
        self.plant = parts.plant
        self.reference = parts.reference
        self._parts = parts
        self._n = parts.n
        self._dt = float(sc["dt"])
        self._max_error = float(sc["divergence"]["max_error"])
        self._ref, self._dist = parts.ref, parts.dist
        # The reference at the end of the last step, for the episode's last observation.
        self._last_ref = self.reference.tabulate(np.array([self._n * self._dt]))[0].tolist()
        peak = float(np.abs(parts.dist).max()) if parts.dist.size else 0.0
        self.friction_torque = friction_torque_limit(parts.params)
        if max_torque is None:
            max_torque = self.friction_torque + peak
        elif not (is_number(max_torque) and 0.0 < max_torque < math.inf):
            # Finite, the Box bounded; as large as a controller's own torques may be (PD-AFC's
            # under the paper's disturbance on MuJoCo reach 1e10 N m before the run diverges).
            raise InputError("max_torque", max_torque, "a finite number > 0 (N m)")
        if not (is_number(effort_weight) and 0.0 <= effort_weight <= MAX_MAGNITUDE):
            raise InputError("effort_weight", effort_weight,
                             f"a number in [0, {MAX_MAGNITUDE:g}]")
        self.max_torque = float(max_torque)
        self.effort_weight = float(effort_weight)
        self.action_space = spaces.Box(-self.max_torque, self.max_torque, shape=(2,),
                                       dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(len(OBSERVATION),),
                                            dtype=np.float64)
        p = parts.params
        self._half_r, self._r2b, self._d = 0.5 * p.r, p.r / (2.0 * p.b), float(p.d)
        self._stepping: Any = None  # the plant's stepping block, while an episode runs
        self._sensors: Sensors = parts.sensors
        self._sensors_seed = int(sc["seed"])
        self._seeded = False
        self.episode_seed: int | None = None
        self._step: Any = _outside  # the episode's stepper (_episode), made by reset
        self._sync: Any = None  # the compiled stepper's sync, while an episode runs on one

    # --- episodes ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Back to the scenario's initial state (A on the path behind P, as a run starts).

        The episode's sensor noise is drawn from `seed` as a run's is from the scenario's seed:
        `seed` if given; else, at the first reset, the scenario's `seed`; else a seed drawn from
        the environment's generator (itself seeded by the last seed given). `info["seed"]` says
        which: a run with that seed is the same episode.
        """
        if options:
            key = next(iter(options))
            raise InputError(f"options.{key}", options[key], "no options (reset takes none)")
        if seed is not None:
            if not (isinstance(seed, (int, np.integer)) and 0 <= seed <= MAX_SEED):
                raise InputError("seed", seed, f"an integer in [0, {MAX_SEED}]")
            episode = int(seed)
            super().reset(seed=episode)
        elif not self._seeded:
            episode = int(self.scenario["seed"])
            super().reset(seed=episode)
        else:
            super().reset()
            episode = int(self.np_random.integers(0, MAX_SEED, endpoint=True))
        self._seeded = True
        self.episode_seed = episode
        if episode != self._sensors_seed:
            self._sensors = Sensors(self.scenario["sensors"], self._n, episode)
            self._sensors_seed = episode
        self._end_episode()
        self.plant.reset(*initial_state(self._ref[0], self.params))
        # The plant's set-up while it steps (MuJoCo's: its warnings kept for the health check,
        # not printed or logged to a file), for the whole episode: entered and left per step it
        # would cost a tenth of a step.
        make = getattr(self.plant, "stepping", None)
        if make is not None:
            self._stepping = make()
            self._stepping.__enter__()
        self._step, obs, reading, ref = _episode(self)
        return obs, {"obs": reading, "ref": ref, "seed": episode}

    def _end_episode(self) -> None:
        """Leave the plant's stepping block (the process's own MuJoCo warning handler is back)
        and refuse steps until the next reset."""
        self._step = _outside
        if self._sync is not None:  # the plant's own observation array, as the episode left it
            self._sync()
            self._sync = None
        stepping, self._stepping = self._stepping, None
        if stepping is not None:
            stepping.__exit__(None, None, None)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control step with the action's wheel torques (N m; clipped to the action
        space), in the order of the Python loop: plant step with the step's disturbance, the
        sensor model, the plant's health check, the tracking-error bound."""
        return self._step(action)

    def _ended(self, why: str | None, k: int) -> dict[str, Any]:
        """The episode is over after step k - 1: what `info` says of it."""
        self._end_episode()
        if why is None:
            return {"status": "ok"}
        return {"status": "diverged", "diverged_at": step_time(k - 1, self._dt),
                "reason": explained(why, friction_note(plant_friction_bound(self.plant),
                                                       self._dist, k - 1))}

    def close(self) -> None:
        """End the episode under way, if any (see reset); nothing else to release."""
        self._end_episode()


def _outside(action: Any) -> Any:
    # Gymnasium's own error for it (OrderEnforcing's, which `make` does not add here).
    raise gymnasium.error.ResetNeeded("step() outside an episode: call reset() first (the "
                                      "episode ended or never began)")


def _episode(env: TrackingEnv) -> tuple[Any, np.ndarray, Reading, list[float]]:
    """A stepper for the episode that begins at the plant's current (reset) state, with the
    first observation, reading and reference row.

    The stepper is a closure: everything it reads per step is a local of this call (an
    attribute lookup per use would be a sizeable share of the step).
    """
    plant, sensors = env.plant, env._sensors
    o = plant.obs
    step_plant, health = plant.step, plant.health
    apply = sensors.apply if sensors.active else None
    n, ref_table, dist_table, last_ref = env._n, env._ref, env._dist, env._last_ref
    bound, effort = env.max_torque, env.effort_weight
    max_error = env._max_error
    half_r, r2b, d = env._half_r, env._r2b, env._d
    ended = env._ended
    read, new, array, ndarray = _read, _new_reading, np.array, np.ndarray
    # The plant step, sensor model, health check and error bound as one compiled call of the
    # loop body where the plant and sensors have compiled kernels (the same bits); else the
    # plant's and the sensors' own Python methods below.
    fast = compile_one_step(plant, sensors, ref_table, dist_table, max_error)
    env._sync = fast.sync if fast is not None else None
    k = c0 = 0
    refs: list[list[float]] = []
    dists: list[list[float]] = []
    noise: list[Any] = []

    def chunk(k0: int) -> None:
        """The rows of steps k0 .. k0 + _CHUNK - 1 as Python floats."""
        nonlocal c0, refs, dists, noise
        k1 = min(n, k0 + _CHUNK)
        c0 = k0
        refs = ref_table[k0:k1].tolist()
        dists = dist_table[k0:k1].tolist()
        if apply is not None and fast is None:
            noise = sensors.chunk(k0, k1) or [None] * (k1 - k0)

    def observe(ref: list[float]) -> tuple[np.ndarray, float]:
        """The observation vector (OBSERVATION) at the plant's reading against the reference
        row `ref`, and the squared tracking error."""
        phi = o.phi
        c, s = cos(phi), sin(phi)
        dx, dy = ref[0] - o.px, ref[1] - o.py
        ex, ey = c * dx + s * dy, c * dy - s * dx
        wr, wl = o.wr, o.wl
        w = r2b * (wr - wl)
        # d/dt of R(phi)^T (ref - P): the reference's velocity minus P's (from the wheel
        # speeds, rolling without slip), in the body frame, plus the frame's own turn.
        exd = w * ey + (c * ref[2] + s * ref[3]) - half_r * (wr + wl)
        eyd = -w * ex + (c * ref[3] - s * ref[2]) - d * w
        return array((ex, ey, exd, eyd, wr, wl, o.ar, o.al)), ex * ex + ey * ey

    def step(action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        nonlocal k
        if type(action) is ndarray:
            tr, tl = action.tolist()
        else:
            tr, tl = float(action[0]), float(action[1])
        # Clipped to the Box; NaN passes (every comparison with it is false) and meets the
        # plant's health check.
        if tr > bound:
            tr = bound
        elif tr < -bound:
            tr = -bound
        if tl > bound:
            tl = bound
        elif tl < -bound:
            tl = -bound
        i = k - c0
        if i == _CHUNK:
            chunk(k)
            i = 0
        rk = refs[i]
        dr, dl = dists[i]
        if fast is not None:
            why = fast(k, tr, tl)
        else:
            try:
                step_plant(tr, tl, dr, dl)
                if apply is not None:
                    apply(o, noise[i])
                why = health()
                if why is None and not (abs(rk[0] - o.px) <= max_error
                                        and abs(rk[1] - o.py) <= max_error):
                    why = too_far(max_error)
            except (ArithmeticError, ValueError) as e:  # as run_loop: a state gone non-finite
                why = f"non-finite state ({e})"
        k += 1
        if i + 1 < len(refs):
            ref = refs[i + 1]
        elif k < n:
            chunk(k)
            ref = refs[0]
        else:
            ref = list(last_ref)
        obs, e2 = observe(ref)
        fr, fl = tr / bound, tl / bound
        info = {"obs": new(Reading, read(o)), "ref": list(ref), "torque": (tr, tl),
                "disturbance": (dr, dl)}
        if why is None and k < n:
            return obs, -e2 - effort * (fr * fr + fl * fl), False, False, info
        info.update(ended(why, k))
        return obs, -e2 - effort * (fr * fr + fl * fl), why is not None, why is None, info

    chunk(0)
    obs, _ = observe(refs[0])
    return step, obs, new(Reading, read(o)), list(refs[0])
