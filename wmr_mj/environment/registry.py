"""Restricted environments, and the references planned through them.

`[environment] name` is `auto`, `none`, a built-in map (`roundabout`, `factory`) or `map` (a map
described in the table itself, wmr_mj/environment/maps.py). The environment a run gets is that
Map: its shapes in the MuJoCo scene, its exact clearance for the metrics, its shapes in the
recording. `roundabout` is also a trajectory (the laser-simulator route from one arm to another)
and `planned` one on any map (from `trajectory.start` to `trajectory.goal`, by default the
map's); both are planned on the same Map the run drives in, so the planned map and the simulated
scene cannot disagree.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

import numpy as np

from wmr_mj.environment.maps import BUILTIN_MAPS, Map, map_from_environment, roundabout_map
from wmr_mj.errors import InputError
from wmr_mj.planning.laser_simulator import Plan
from wmr_mj.planning.planner import plan
from wmr_mj.trajectories.base import PAPER_ROUTE, Timing
from wmr_mj.trajectories.spline import WaypointSpline

ENVIRONMENT_NAMES = ("auto", "none", *BUILTIN_MAPS, "map")
# Trajectories planned through a map: under `auto` they get the roundabout.
_PLANNED = ("roundabout", "planned")


@functools.lru_cache(maxsize=16)
def planned(entry: str, exit: str, side: str, lane: str, margin: float) -> tuple[Map, Plan]:
    """Plan once per process and option set: the paper matrix drives it twelve times."""
    m = roundabout_map(side=side, lane=lane, entry=entry, exit=exit)
    return m, plan(m, margin=margin)


def offset_path(xy: np.ndarray, offset: float) -> np.ndarray:
    """Shift a polyline sideways by `offset` metres (positive: to its left), fading the shift in
    over the first third and out over the last, so that start and goal stay where they were."""
    if offset == 0.0:
        return xy
    tangent = np.gradient(xy, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    u = np.linspace(0.0, 1.0, len(xy))
    weight = np.sin(np.pi * np.clip(np.minimum(u, 1.0 - u) * 3.0, 0.0, 0.5)) ** 2
    return xy + offset * weight[:, None] * normal


def roundabout_reference(timing: float | Timing = PAPER_ROUTE, entry: str = "south",
                         exit: str = "north", side: str = "right", lane: str = "inner",
                         margin: float = 0.5, offset: float = 0.0) -> WaypointSpline:
    """The laser-simulator path from `entry` to `exit`, traversed rest to rest at `timing` (by
    default the paper run's mean speed, base.PAPER_ROUTE, whatever the route's length), then
    at rest on the goal.

    `offset` shifts the reference sideways (left of travel: towards the island for right-hand
    traffic), to drive a deliberately wrong path into the obstacles.
    """
    if side not in ("right", "left"):
        raise InputError("trajectory.side", side, "'right' or 'left'")
    if lane not in ("inner", "outer"):
        raise InputError("trajectory.lane", lane, "'inner' or 'outer'")
    _, p = planned(str(entry), str(exit), side, lane, float(margin))
    return WaypointSpline(offset_path(np.asarray(p.path_xy, float), float(offset)), timing)


@functools.lru_cache(maxsize=16)
def _map_of(environment_json: str) -> Map:
    table = json.loads(environment_json)
    if table.get("name", "auto") == "auto":
        return roundabout_map()
    return map_from_environment(table)


def scenario_map(environment: Mapping[str, Any] | None) -> Map:
    """The Map of a scenario's [environment] table (auto: the roundabout), built once a process
    per description."""
    table = dict(environment) if environment is not None else {"name": "auto"}
    if table.get("name") == "none":
        raise InputError("environment.name", "none",
                         f"a map for trajectory 'planned': {', '.join(ENVIRONMENT_NAMES[2:])}")
    return _map_of(json.dumps(table, sort_keys=True))


@functools.lru_cache(maxsize=16)
def _planned_on(environment_json: str, start: tuple[float, ...] | None,
                goal: tuple[float, ...] | None, margin: float) -> Plan:
    m = scenario_map(json.loads(environment_json))
    return plan(m, start, goal, margin, start_key="trajectory.start", goal_key="trajectory.goal")


def _endpoint(value: Any, key: str) -> tuple[float, ...] | None:
    if isinstance(value, (list, tuple)) and len(value) == 0:
        return None  # [] (the default): the map's own
    if not (isinstance(value, (list, tuple)) and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise InputError(key, value, "[x, y] in metres, or [] for the map's own")
    return (float(value[0]), float(value[1]))


def planned_reference(timing: float | Timing = PAPER_ROUTE, start: Any = (), goal: Any = (),
                      margin: float = 0.5,
                      environment: Mapping[str, Any] | None = None) -> WaypointSpline:
    """The laser-simulator path on the scenario's map from `start` to `goal` (empty: the map's
    own), keeping robot half-width + `margin`, traversed rest to rest at `timing` (by default
    the paper run's mean speed) and then at rest on the goal."""
    if not (isinstance(margin, (int, float)) and not isinstance(margin, bool) and margin >= 0):
        raise InputError("trajectory.margin", margin, "a number >= 0 (metres)")
    table = dict(environment) if environment is not None else {"name": "auto"}
    scenario_map(table)  # "none" refused with its own message
    p = _planned_on(json.dumps(table, sort_keys=True), _endpoint(start, "trajectory.start"),
                    _endpoint(goal, "trajectory.goal"), float(margin))
    return WaypointSpline(np.asarray(p.path_xy, float), timing)


def make_environment(scenario: dict[str, Any]) -> Map | None:
    """The scenario's environment: None, or the Map its run drives in."""
    table = scenario.get("environment", {})
    name = table.get("name", "auto")
    if name not in ENVIRONMENT_NAMES:
        raise InputError("environment.name", name, f"one of {list(ENVIRONMENT_NAMES)}")
    traj = scenario["trajectory"]
    if name == "auto":
        name = "roundabout" if traj["name"] in _PLANNED else "none"
    if name == "none":
        return None
    if name == "roundabout" and traj["name"] == "roundabout":
        # The roundabout route's own traffic side sets the curbs' scene (they are symmetric,
        # and the barrier-free map is the same either way, but its rule is the route's).
        return roundabout_map(side=traj.get("side", "right"))
    return scenario_map({**table, "name": name})


def plan_to_dict(p: Plan) -> dict[str, Any]:
    return {k: v for k, v in asdict(p).items() if k in ("start", "goal", "rule", "length",
                                                        "min_clearance")}


# A route is driven at the paper run's mean speed, not in a fixed time (the name is registered
# in wmr_mj/registry.py).
roundabout_reference.default_timing = PAPER_ROUTE  # type: ignore[attr-defined]
planned_reference.default_timing = PAPER_ROUTE  # type: ignore[attr-defined]
