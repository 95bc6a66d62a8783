"""Planning a sweep: every run of the grid resolved and validated before the first one starts, so
that a typo costs nothing."""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmr_mj.errors import MAX_SEED, InputError
from wmr_mj.sweep.grid import Axis, run_name


@dataclass
class Task:
    """One run of the grid: the swept values, the repeat index and the resolved scenario."""

    index: int
    values: dict[str, Any]
    repeat: int
    scenario: dict[str, Any]
    name: str = ""

    @property
    def seed(self) -> int:
        return int(self.scenario["seed"])


def plan_grid(axes: Sequence[Axis], config: str | Path | None = None,
              base: dict[str, Any] | None = None, repeats: int = 1) -> list[Task]:
    """Resolve and validate every run of the grid (axes in order, repeats innermost).

    Raises InputError for the first combination that is not a valid scenario, before anything
    runs: unknown keys, wrong types, and what only the trajectory and environment builders check
    (a CSV path, a trajectory option) are all caught here.
    """
    from wmr_mj.scenario import resolve

    if repeats < 1:
        raise InputError("--repeats", repeats, "an integer >= 1")
    base = dict(base or {})
    keys = [a.key for a in axes]
    for k in keys:
        base.pop(k, None)
    tasks: list[Task] = []
    for combo in itertools.product(*(a.values for a in axes)):
        values = dict(zip(keys, combo, strict=True))
        sc0 = resolve(config, {**base, **values})
        seed = int(sc0["seed"])
        if seed + repeats - 1 > MAX_SEED:
            raise InputError("--repeats", repeats, f"at most {MAX_SEED - seed + 1} from base seed "
                             f"{seed} (the seeds base + 0 ... K-1 stay <= {MAX_SEED})")
        for r in range(repeats):
            sc = json.loads(json.dumps(sc0))  # a private copy, as plain JSON data
            sc["seed"] = int(sc0["seed"]) + r
            tasks.append(Task(len(tasks), values, r, sc))
    _check_builders(tasks)
    names = [run_name(t.values, t.repeat) for t in tasks]
    if len(set(names)) != len(names):  # e.g. 1 and 1.0 on one axis
        raise InputError("--param", ", ".join(keys), "values that differ once written out")
    for t, n in zip(tasks, names, strict=True):
        t.name = n
    return tasks


def _check_builders(tasks: Sequence[Task]) -> None:
    """Build each distinct reference and environment once: their options are checked there."""
    from wmr_mj.environment.registry import make_environment
    from wmr_mj.trajectories.registry import make_reference

    seen: set[str] = set()
    for t in tasks:
        sc = t.scenario
        key = json.dumps([sc["trajectory"], sc["duration"], sc["environment"]], sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        make_reference(sc["trajectory"], sc["environment"])
        make_environment(sc)
