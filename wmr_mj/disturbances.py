"""Disturbance torques on the wheels, tabulated once per run on the control grid.

The loop hands them to the plant only: no controller ever receives them. The built-in ones
(`none`, `paper`, `feasible`) are registered like any other (wmr_mj/registry.py,
`wmr_mj.register_disturbance`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wmr_mj.errors import InputError
from wmr_mj.params import RobotParams

MODES = ("both", "common", "differential")
DISTURBANCE_DEFAULTS: dict[str, Any] = {
    "name": "paper", "amplitude": 10000.0, "frequency": 1.0, "phase": 0.0, "fraction": 0.5,
    "mode": "both",
}


def amplitude(spec: dict[str, Any], params: RobotParams | None = None) -> float:
    """The sinusoids' amplitude A, N m: `amplitude` for `paper`; for `feasible`, `fraction` of the
    torque a drive wheel can pass to MuJoCo's floor before it slips (wmr_mj.model.friction_bound
    of the robot `params`), whatever `amplitude` says."""
    if spec.get("name", "paper") != "feasible":
        return float(spec["amplitude"])
    if params is None:
        raise ValueError("the feasible disturbance needs the robot's parameters")
    from wmr_mj.model import friction_bound

    return float(spec["fraction"]) * friction_bound(params)


def disturbance_table(spec: dict[str, Any], t: np.ndarray, params: RobotParams | None = None,
                      dt: float | None = None) -> np.ndarray:
    """(len(t), 2) torques [right, left], N m, of the disturbance `spec` (a scenario's
    `[disturbance]` table) at the control steps t, from its registered factory
    (wmr_mj/registry.py), called as factory(t, params=..., dt=..., **options) with the table's
    keys other than `name`. `dt` defaults to the spacing of t; `params` (the robot's) may be None
for a disturbance that does not need them (the feasible one does: ValueError)."""
    from wmr_mj.registry import DISTURBANCES

    entry = DISTURBANCES.get(spec.get("name", "paper"))
    if dt is None:
        dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    options = {k: v for k, v in spec.items() if k != "name"}
    out = np.asarray(entry.factory(t, params=params, dt=float(dt), **options), dtype=float)
    if out.shape != (len(t), 2):
        raise InputError("disturbance.name", entry.name,
                         f"a disturbance whose table has shape ({len(t)}, 2), not {out.shape}")
    return out


def _sinusoids(name: str, t: np.ndarray, params: RobotParams, amp: float, frequency: float,
               phase: float, fraction: float, mode: str) -> np.ndarray:
    """The built-in disturbances (see `paper`)."""
    if mode not in MODES:
        raise InputError("disturbance.mode", mode, f"one of {list(MODES)}")
    out = np.zeros((len(t), 2))
    if name in ("paper", "feasible"):
        arg = float(frequency) * t + float(phase)
        a = amplitude({"name": name, "amplitude": amp, "fraction": fraction}, params)
        out[:, 0] = a * np.sin(arg)
        out[:, 1] = a * np.cos(arg)
    if mode == "common":
        out[:, 0] = out[:, 1] = 0.5 * (out[:, 0] + out[:, 1])
    elif mode == "differential":
        half = 0.5 * (out[:, 0] - out[:, 1])
        out[:, 0], out[:, 1] = half, -half
    return out


_D = DISTURBANCE_DEFAULTS


def paper(t: np.ndarray, *, params: RobotParams, dt: float, amplitude: float = _D["amplitude"],
          frequency: float = _D["frequency"], phase: float = _D["phase"],
          fraction: float = _D["fraction"], mode: str = _D["mode"]) -> np.ndarray:
    """`paper`: [A sin(w t + phase), A cos(w t + phase)] (Sec. 4: A = 10 kN m, w = 1 rad/s),
    held for each control step (zero-order hold, as the loop applies it).

    `mode` keeps the part of [Dr, Dl] that drives one mode of the reduced model, whose mass
    matrix has the eigenvectors [1, 1] (straight motion) and [1, -1] (turning): `common` gives
    both wheels the mean (Dr + Dl) / 2, `differential` gives them +/- half the difference
    (Dr - Dl) / 2; the two add up to `both`, the disturbance as it is.

    The three built-ins take the same options (a scenario switching between them keeps its
    table); `fraction` is the feasible one's, `amplitude` the paper one's.
    """
    return _sinusoids("paper", t, params, amplitude, frequency, phase, fraction, mode)


def feasible(t: np.ndarray, *, params: RobotParams, dt: float,
             amplitude: float = _D["amplitude"], frequency: float = _D["frequency"],
             phase: float = _D["phase"], fraction: float = _D["fraction"],
             mode: str = _D["mode"]) -> np.ndarray:
    """`feasible`: the paper's sinusoids with A = `fraction` of the robot's friction-torque
    bound (`amplitude(spec, params)`), whatever `amplitude` says."""
    return _sinusoids("feasible", t, params, amplitude, frequency, phase, fraction, mode)


def none(t: np.ndarray, *, params: RobotParams, dt: float, amplitude: float = _D["amplitude"],
         frequency: float = _D["frequency"], phase: float = _D["phase"],
         fraction: float = _D["fraction"], mode: str = _D["mode"]) -> np.ndarray:
    """`none`: no disturbance (its options are the others', unused)."""
    return _sinusoids("none", t, params, amplitude, frequency, phase, fraction, mode)


def check_scenario(sc: dict[str, Any]) -> None:
    """The built-ins' `[disturbance]` table, checked when the scenario is resolved."""
    from wmr_mj.checks import choice, number

    dt = sc["dt"]
    choice(sc["disturbance"]["mode"], "disturbance.mode", MODES)
    for k in ("amplitude", "phase"):
        number(sc, f"disturbance.{k}")
    # Faster than the Nyquist rate the sampled disturbance is another, slower one.
    number(sc, "disturbance.frequency", hi=math.pi / dt, note=" (rad/s: the Nyquist rate pi/dt)")
    number(sc, "disturbance.fraction", 0.0, lo_open=False,
           note=" (of the wheels' friction-torque bound, for the feasible disturbance)")


for _f in (paper, feasible, none):
    _f.check = check_scenario  # type: ignore[attr-defined]
    # The amplitude as applied, for metrics.json (runner.applied_disturbance).
    _f.amplitude = amplitude  # type: ignore[attr-defined]
none.amplitude = lambda spec, params=None: 0.0  # type: ignore[attr-defined]
