"""The axes of `wmr-mj paper`'s matrix from its flags and its `--config` file, and the check that
every key of that file is honoured: none is silently overridden by the matrix.

- `--trajectories` takes registered names and CSV files (a path ending in .csv; checked before
  anything runs, as `run --trajectory` checks one).
- A `[trajectory]`, `[controller]` or `[disturbance]` table with a `name`, a top-level `plant` or
  `duration`: that value (with the table's options) is the matrix's only value on its axis. Given
  beside the axis' flag (`--trajectories`, `--controllers`, `--disturbances`, `--plants`,
  `--duration` or `--quick`) it is refused unless the flag asks for that very value: the axis is
  given in one place.
- Every other key (a `[robot]` table, `dt`, `seed`, options without a `name`, ...) is the base of
  every run; a key that some run of the matrix would not keep (options of one trajectory in a
  matrix of several, say) is refused in one line naming it and the run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmr_mj.errors import InputError

# Axis: (flag, the config's key that names its value)
_AXES = {"trajectories": ("--trajectories", "trajectory.name"),
         "controllers": ("--controllers", "controller.name"),
         "disturbances": ("--disturbances", "disturbance.name"),
         "plants": ("--plants", "plant")}


@dataclass
class PaperAxes:
    trajectories: list[str]
    controllers: list[str]
    disturbances: list[str]
    plants: list[str]
    duration: float


def _leaves(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_leaves(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_leaves(config: str | Path | None) -> dict[str, Any]:
    """The dotted keys the file sets, with their values ({} without a file)."""
    if config is None:
        return {}
    from wmr_mj.scenario import load_toml, nested

    return _leaves(nested(_leaves(load_toml(config))))


def _subset(flag: str, text: str, allowed: Sequence[str], csv: bool = False) -> list[str]:
    # a repeated item is the same runs asked twice: kept once, in the order first given
    items = list(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
    ok = [s for s in items if s in allowed or (csv and s.lower().endswith(".csv"))]
    if len(ok) != len(items) or not items:
        more = " and trajectory CSV files (PATH.csv)" if csv else ""
        raise InputError(flag, text, f"a comma-separated subset of {','.join(allowed)}{more}")
    return items


def paper_axes(config: str | Path | None, flags: dict[str, str | None],
               duration: float | None, quick: bool, quick_duration: float,
               plants_allowed: Sequence[str]) -> PaperAxes:
    """The matrix's axes. `flags`: the text of --trajectories, --controllers, --disturbances and
    --plants (None: not given); `duration`: --duration (None: not given)."""
    from wmr_mj.registry import CONTROLLERS, DISTURBANCES, TRAJECTORIES

    given = config_leaves(config)
    registries = {"trajectories": TRAJECTORIES, "controllers": CONTROLLERS,
                  "disturbances": DISTURBANCES}
    axes: dict[str, list[str]] = {}
    for axis, (flag, key) in _AXES.items():
        text = flags.get(axis)
        reg = registries.get(axis)
        allowed = reg.names() if reg is not None else tuple(plants_allowed)
        asked = None if text is None else _subset(flag, text, allowed, csv=axis == "trajectories")
        if key in given:
            named = str(given[key])
            if asked is not None and asked != [named]:
                raise InputError(flag, text, f"{named!r} alone, as the --config file's {key} "
                                 "says (or drop the one or the other: the axis is given in one "
                                 "place)")
            axes[axis] = [named]
        elif asked is not None:
            axes[axis] = asked
        elif reg is not None:
            axes[axis] = list(reg.names(tag="paper"))
        else:
            axes[axis] = list(plants_allowed)
    if "duration" in given:
        d = given["duration"]
        if quick or (duration is not None and duration != d):
            flag = "--quick" if quick else "--duration"
            raise InputError(flag, True if quick else duration,
                             f"not beside a --config file whose duration is {d!r} (the "
                             "duration is given in one place)")
        run_duration = float(d)
    else:
        run_duration = duration or (quick_duration if quick else 360.0)
    stems = [Path(t).stem for t in axes["trajectories"]]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise InputError("--trajectories", flags.get("trajectories"),
                         f"trajectories of distinct names (two are named {twice[0]!r}: their "
                         "runs would share a folder)")
    return PaperAxes(axes["trajectories"], axes["controllers"], axes["disturbances"],
                     axes["plants"], run_duration)


def check_honoured(config: str | Path | None, scenarios: Sequence[dict[str, Any]]) -> None:
    """Refuse (InputError) a key of the --config file that some run of the matrix does not keep.
    CSV trajectories are built here, so that a bad file is refused before anything runs."""
    from wmr_mj.scenario import label
    from wmr_mj.trajectories.registry import make_reference

    seen: set[str] = set()
    for sc in scenarios:
        name = sc["trajectory"]["name"]
        if name.lower().endswith(".csv") and name not in seen:
            seen.add(name)
            make_reference(sc["trajectory"])
    given = config_leaves(config)
    for sc in scenarios:
        have = _leaves(sc)
        for key, value in given.items():
            if json.dumps(have.get(key), sort_keys=True) != json.dumps(value, sort_keys=True) \
                    and not _same_number(have.get(key), value):
                raise InputError("--config", f"{key} = {value!r}",
                                 f"keys that every run of the matrix keeps (run {label(sc)} "
                                 f"has {key} = {have.get(key)!r}: its table names another "
                                 "entry; name the entry in the file, or leave the key out)")


def _same_number(a: Any, b: Any) -> bool:
    from wmr_mj.errors import is_number

    return is_number(a) and is_number(b) and float(a) == float(b)
