"""Disturbance torques on the wheels, tabulated once per run on the control grid.

The loop hands them to the plant only: no controller ever receives them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wmr_mj.errors import InputError
from wmr_mj.params import RobotParams

NAMES = ("none", "paper", "feasible")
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


def disturbance_table(spec: dict[str, Any], t: np.ndarray, params: RobotParams | None = None
                      ) -> np.ndarray:
    """(len(t), 2) torques [right, left], N m.

    `paper`: [A sin(w t + phase), A cos(w t + phase)] (Sec. 4: A = 10 kN m, w = 1 rad/s),
    held for each control step (zero-order hold, as the loop applies it). `feasible`: the same
    with A from `amplitude(spec, params)`.

    `mode` keeps the part of [Dr, Dl] that drives one mode of the reduced model, whose mass
    matrix has the eigenvectors [1, 1] (straight motion) and [1, -1] (turning): `common` gives
    both wheels the mean (Dr + Dl) / 2, `differential` gives them +/- half the difference
    (Dr - Dl) / 2; the two add up to `both`, the disturbance as it is.
    """
    name = spec.get("name", "paper")
    if name not in NAMES:
        raise InputError("disturbance.name", name, f"one of {list(NAMES)}")
    mode = spec.get("mode", "both")
    if mode not in MODES:
        raise InputError("disturbance.mode", mode, f"one of {list(MODES)}")
    out = np.zeros((len(t), 2))
    if name in ("paper", "feasible"):
        arg = float(spec["frequency"]) * t + float(spec["phase"])
        a = amplitude(spec, params)
        out[:, 0] = a * np.sin(arg)
        out[:, 1] = a * np.cos(arg)
    if mode == "common":
        out[:, 0] = out[:, 1] = 0.5 * (out[:, 0] + out[:, 1])
    elif mode == "differential":
        half = 0.5 * (out[:, 0] - out[:, 1])
        out[:, 0], out[:, 1] = half, -half
    return out
