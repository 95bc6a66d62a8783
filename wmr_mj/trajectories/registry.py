"""Named references, and the one way a scenario's trajectory table becomes a Reference.

A factory is any callable `factory(timing, **options) -> Reference` whose options are keyword
parameters with defaults (a class such as Circle qualifies). Its first parameter receives a
base.Timing (the time of one traversal, or a speed along the path): pass it on to a built-in
reference class, or call `timing.period_for(length)`. Its option names and defaults are read from
its signature, and the factory validates its own values (raising InputError on
`trajectory.<option>`). `register` also takes the path's default timing.

Every trajectory table has two more keys, `period` (seconds of one traversal) and `speed` (m/s of
P along the path, the mean over one traversal for a path that starts and ends at rest); 0, their
default, means the path's default timing (DEFAULT_TIMINGS), never the run's duration. At most one
may be > 0.

    make_reference({"name": "circle", "radius": 5.0, "center": [0, 0], "direction": 1})
    make_reference({"name": "leaf", "size": 4.0, "period": 120.0})
    make_reference({"name": "paths/lap.csv", "speed": 0.2})   # a name ending in .csv is a file
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from wmr_mj.errors import InputError
from wmr_mj.trajectories.base import PAPER_LAP, Reference, Timing, check_timing_value
from wmr_mj.trajectories.circle import Circle
from wmr_mj.trajectories.csvfile import load_csv_reference
from wmr_mj.trajectories.leaf import Leaf

Factory = Callable[..., Reference]

# The keys every trajectory table has besides its factory's options (see module doc).
TIMING_KEYS: tuple[str, ...] = ("period", "speed")

REFERENCES: dict[str, Factory] = {}
TRAJECTORY_DEFAULTS: dict[str, dict[str, Any]] = {}
# The timing of each path when its table sets neither period nor speed.
DEFAULT_TIMINGS: dict[str, Timing] = {}
# Option names each factory accepts (those without a default are required).
_OPTIONS: dict[str, tuple[str, ...]] = {}


def register(name: str, factory: Factory, timing: Timing = PAPER_LAP) -> None:
    """Make `factory` available as trajectory `name` (replacing any earlier one of that name).

    The factory's first parameter receives a Timing; its other parameters are the options a
    scenario may set, and their defaults become TRAJECTORY_DEFAULTS[name]. `timing` is the path's
    default (one traversal in the paper's 360 s unless given).
    """
    if not isinstance(name, str) or not name or name.lower().endswith(".csv"):
        raise InputError("trajectory.name", name, "a non-empty name not ending in .csv")
    params = list(inspect.signature(factory).parameters.values())
    if not params or params[0].kind not in (inspect.Parameter.POSITIONAL_ONLY,
                                            inspect.Parameter.POSITIONAL_OR_KEYWORD):
        raise TypeError(f"trajectory factory {name!r} must take the timing as first parameter")
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    options = [p for p in params[1:] if p.kind in named]
    clash = [p.name for p in options if p.name in TIMING_KEYS]
    if clash:
        raise TypeError(f"trajectory factory {name!r}: option {clash[0]!r} is a key of every "
                        "trajectory (the timing)")
    if not isinstance(timing, Timing):
        raise TypeError(f"trajectory factory {name!r}: the default timing must be a Timing")
    REFERENCES[name] = factory
    _OPTIONS[name] = tuple(p.name for p in options)
    DEFAULT_TIMINGS[name] = timing
    TRAJECTORY_DEFAULTS[name] = {p.name: _plain(p.default) for p in options
                                 if p.default is not inspect.Parameter.empty}
    TRAJECTORY_DEFAULTS[name].update({key: 0.0 for key in TIMING_KEYS})


def timing_of(spec: Mapping[str, Any]) -> Timing | None:
    """The Timing a trajectory table sets with `period` or `speed`, or None (both 0 or absent)."""
    period, speed = (check_timing_value(k, spec.get(k, 0.0)) for k in TIMING_KEYS)
    return Timing(period=period, speed=speed) if period > 0 or speed > 0 else None


def make_reference(spec: Mapping[str, Any]) -> Reference:
    """Build the reference described by a scenario's trajectory table (see module doc)."""
    if not isinstance(spec, Mapping):
        raise InputError("trajectory", spec, "a table with a 'name' key")
    name = spec.get("name")
    allowed_names = ", ".join(sorted(REFERENCES)) + " or a path ending in .csv"
    if not isinstance(name, str) or not name:
        raise InputError("trajectory.name", name, allowed_names)
    options = {k: v for k, v in spec.items() if k != "name" and k not in TIMING_KEYS}
    given = timing_of(spec)
    if name.lower().endswith(".csv"):
        if options:
            key = sorted(options)[0]
            raise InputError(f"trajectory.{key}", options[key],
                             "no options for a CSV trajectory (only period or speed)")
        return load_csv_reference(name, given)
    if name not in REFERENCES:
        raise InputError("trajectory.name", name, allowed_names + _did_you_mean(name, REFERENCES))
    accepted = _OPTIONS[name]
    for key in options:
        if key not in accepted:
            raise InputError(f"trajectory.{key}", options[key],
                             f"options of {name}: {', '.join(accepted) or 'none'}"
                             + _did_you_mean(str(key), accepted))
    missing = [k for k in accepted if k not in options and k not in TRAJECTORY_DEFAULTS[name]]
    if missing:
        raise InputError(f"trajectory.{missing[0]}", None, f"a value (required by {name})")
    return REFERENCES[name](given or DEFAULT_TIMINGS[name], **options)


def timing_summary(ref: Reference) -> dict[str, Any]:
    """How a reference is driven, for files and reports: its length (m), the period of one
    traversal (s), the mean speed along it (m/s), and what follows a period ("laps" or "rests")."""
    length, period = float(ref.length), float(ref.period)
    return {"length": length, "period": period, "speed": length / period,
            "after_period": "laps" if getattr(ref, "laps", False) else "rests"}


def _did_you_mean(word: str, choices: Any) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _plain(value: Any) -> Any:
    """Defaults as TOML/JSON data: tuples become lists, numpy scalars Python numbers."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


register("circle", Circle)
register("leaf", Leaf)
