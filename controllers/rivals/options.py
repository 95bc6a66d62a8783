"""The rivals' options checked as bad input: one line naming the key, the value and what is
allowed, when the factory is called, and already when a scenario naming them is resolved (the
factory's `check`, wmr_mj/registry.py), so that a sweep over a bad gain is refused before any
run."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from wmr_mj.errors import MAX_MAGNITUDE, InputError
from wmr_mj.params import robot_params


def check_gain(key: str, value: object, unit: str) -> float:
    """`controller.<key>` as a float > 0, or an InputError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and 0 < value <= MAX_MAGNITUDE):
        raise InputError(f"controller.{key}", value,
                         f"a number > 0 and <= {MAX_MAGNITUDE:g} ({unit})")
    return float(value)


def check_step(dt: object) -> float:
    """The control step `dt` as a float > 0, s, or an InputError."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (
            math.isfinite(dt) and dt > 0):
        raise InputError("dt", dt, "a number of seconds > 0")
    return float(dt)


def checked_on_resolve(factory: Callable[..., Any]) -> Callable[..., Any]:
    """Give `factory` a `check(scenario)` that builds the controller the scenario's
    `[controller]` table describes, for the scenario's robot and control step, and drops it:
    building checks every option and costs microseconds."""
    def check(scenario: dict[str, Any]) -> None:
        options = {k: v for k, v in scenario["controller"].items() if k != "name"}
        factory(params=robot_params(scenario["robot"]), dt=scenario["dt"], **options)

    factory.check = check  # type: ignore[attr-defined]
    return factory
