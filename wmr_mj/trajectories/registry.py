"""Named references, and the one way a scenario's trajectory table becomes a Reference.

A factory is any callable `factory(timing, **options) -> Reference` whose options are keyword
parameters with defaults (a class such as Circle qualifies). Its first parameter receives a
base.Timing (the time of one traversal, or a speed along the path): pass it on to a built-in
reference class, or call `timing.period_for(length)`. Its option names and defaults are read from
its signature, and the factory validates its own values (raising InputError on
`trajectory.<option>`). `register` also takes the path's default timing (else the factory's
`default_timing` attribute, else one traversal in the paper's 360 s). The names live in
wmr_mj.registry.TRAJECTORIES, with the built-in ones and those of installed packages (the
entry-point group `wmr_mj.trajectories`).

Every trajectory table has two more keys, `period` (seconds of one traversal) and `speed` (m/s of
P along the path, the mean over one traversal for a path that starts and ends at rest); 0, their
default, means the path's default timing (default_timing), never the run's duration. At most one
may be > 0.

    make_reference({"name": "circle", "radius": 5.0, "center": [0, 0], "direction": 1})
    make_reference({"name": "leaf", "size": 4.0, "period": 120.0})
    make_reference({"name": "paths/lap.csv", "speed": 0.2})   # a name ending in .csv is a file
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Mapping
from typing import Any

from wmr_mj.errors import InputError
from wmr_mj.registry import TIMING_KEYS, TRAJECTORIES, Entry, register_trajectory
from wmr_mj.trajectories.base import PAPER_LAP, Reference, Timing, check_timing_value

Factory = Callable[..., Reference]


def register(name: str, factory: Factory, timing: Timing | None = None, *,
             tags: tuple[str, ...] = ()) -> None:
    """Make `factory` available as trajectory `name` (replacing any earlier one of that name).

    The factory's first parameter receives a Timing; its other parameters are the options a
    scenario may set, and their defaults become trajectory_defaults(name). `timing` is the
    path's default (the factory's `default_timing`, else one traversal in the paper's 360 s,
    unless given).
    """
    if not isinstance(name, str) or not name or name.lower().endswith(".csv"):
        raise InputError("trajectory.name", name, "a non-empty name not ending in .csv")
    register_trajectory(name, factory, timing=timing, tags=tags)


def _entry(name: str) -> Entry:
    """The registered entry of `name`, its factory imported and its signature checked."""
    entry = TRAJECTORIES.get(name, "trajectory.name")
    from wmr_mj.registry import check_trajectory_factory

    check_trajectory_factory(name, entry.factory)
    return entry


def default_timing(name: str) -> Timing:
    """The timing of path `name` when its table sets neither period nor speed."""
    entry = _entry(name)
    timing = entry.meta.get("timing") or getattr(entry.factory, "default_timing", None)
    return timing if isinstance(timing, Timing) else PAPER_LAP


def trajectory_defaults(name: str) -> dict[str, Any]:
    """The table a scenario naming trajectory `name` starts from (without `name`): its
    factory's options with their defaults, then `period` and `speed` at 0 (the path's own
    timing); {} for a name ending in .csv (a waypoint file takes only period or speed)."""
    if name.lower().endswith(".csv"):
        return {}
    return {**_entry(name).defaults(), **{key: 0.0 for key in TIMING_KEYS}}


def timing_of(spec: Mapping[str, Any]) -> Timing | None:
    """The Timing a trajectory table sets with `period` or `speed`, or None (both 0 or absent)."""
    period, speed = (check_timing_value(k, spec.get(k, 0.0)) for k in TIMING_KEYS)
    return Timing(period=period, speed=speed) if period > 0 or speed > 0 else None


def make_reference(spec: Mapping[str, Any],
                   environment: Mapping[str, Any] | None = None) -> Reference:
    """Build the reference described by a scenario's trajectory table (see module doc).

    `environment`, the scenario's [environment] table, goes to a factory that takes it (the
    planned path)."""
    if not isinstance(spec, Mapping):
        raise InputError("trajectory", spec, "a table with a 'name' key")
    name = spec.get("name")
    allowed_names = ", ".join(TRAJECTORIES.names()) + " or a path ending in .csv"
    if not isinstance(name, str) or not name:
        raise InputError("trajectory.name", name, allowed_names)
    options = {k: v for k, v in spec.items() if k != "name" and k not in TIMING_KEYS}
    given = timing_of(spec)
    if name.lower().endswith(".csv"):
        if options:
            key = sorted(options)[0]
            raise InputError(f"trajectory.{key}", options[key],
                             "no options for a CSV trajectory (only period or speed)")
        from wmr_mj.trajectories.csvfile import load_csv_reference

        return load_csv_reference(name, given)
    if name not in TRAJECTORIES:
        raise InputError("trajectory.name", name,
                         allowed_names + _did_you_mean(name, TRAJECTORIES.names()))
    entry = _entry(name)
    accepted = entry.options
    if not entry.open:
        for key in options:
            if key not in accepted:
                raise InputError(f"trajectory.{key}", options[key],
                                 f"options of {name}: {', '.join(accepted) or 'none'}"
                                 + _did_you_mean(str(key), accepted))
    missing = [k for k in entry.required if k not in options]
    if missing:
        raise InputError(f"trajectory.{missing[0]}", None, f"a value (required by {name})")
    if entry.accepts("environment"):
        options["environment"] = environment
    return entry.factory(given or default_timing(name), **options)


def timing_summary(ref: Reference) -> dict[str, Any]:
    """How a reference is driven, for files and reports: its length (m), the period of one
    traversal (s), the mean speed along it (m/s), and what follows a period ("laps" or "rests")."""
    length, period = float(ref.length), float(ref.period)
    return {"length": length, "period": period, "speed": length / period,
            "after_period": "laps" if getattr(ref, "laps", False) else "rests"}


def _did_you_mean(word: str, choices: Any) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
