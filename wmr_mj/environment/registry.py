"""Restricted environments, and the roundabout trajectory planned through one.

`roundabout` is both a trajectory (the laser-simulator path, smoothed into a C² reference) and an
environment (island and curbs in the MuJoCo scene, the clearance function for the metrics). Both
come from the same `Roundabout` data, so the planned map and the simulated scene cannot disagree.
"""

from __future__ import annotations

import functools
from dataclasses import asdict
from typing import Any

import numpy as np

from wmr_mj.environment.roundabout import Box, Cylinder, Roundabout
from wmr_mj.errors import InputError
from wmr_mj.planning.laser_simulator import Plan, PlannerConfig, plan
from wmr_mj.trajectories.base import PAPER_ROUTE, Timing
from wmr_mj.trajectories.spline import WaypointSpline

ENVIRONMENT_NAMES = ("auto", "none", "roundabout")


class Environment:
    """What a run needs of an environment: scene geoms, clearance, and shapes to record."""

    def __init__(self, roundabout: Roundabout) -> None:
        self.roundabout = roundabout
        self.distance = roundabout.distance
        self.add_to_spec = roundabout.add_to_spec

    def obstacle_dicts(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for ob in self.roundabout.obstacles():
            if isinstance(ob, Cylinder):
                out.append({"type": "cylinder", "center": list(ob.center), "radius": ob.radius,
                            "height": ob.height, "name": ob.name})
            elif isinstance(ob, Box):
                out.append({"type": "box", "center": list(ob.center),
                            "half_size": list(ob.half_size), "yaw": ob.yaw,
                            "height": ob.height, "name": ob.name})
        return out


@functools.lru_cache(maxsize=16)
def planned(entry: str, exit: str, side: str, lane: str, margin: float) -> tuple[Roundabout, Plan]:
    """Plan once per process and option set: the paper matrix drives it twelve times."""
    env = Roundabout(side=side)
    cfg = PlannerConfig(lane=lane, margin=margin)
    return env, plan(env, entry, exit, cfg)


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


def make_environment(scenario: dict[str, Any]) -> Environment | None:
    name = scenario.get("environment", {}).get("name", "auto")
    if name not in ENVIRONMENT_NAMES:
        raise InputError("environment.name", name, f"one of {list(ENVIRONMENT_NAMES)}")
    traj = scenario["trajectory"]
    if name == "auto":
        name = "roundabout" if traj["name"] == "roundabout" else "none"
    if name == "none":
        return None
    side = traj.get("side", "right") if traj["name"] == "roundabout" else "right"
    return Environment(Roundabout(side=side))


def plan_to_dict(p: Plan) -> dict[str, Any]:
    return {k: v for k, v in asdict(p).items() if k in ("start", "goal", "rule", "length",
                                                        "min_clearance")}


# A route is driven at the paper run's mean speed, not in a fixed time (the name is registered
# in wmr_mj/registry.py).
roundabout_reference.default_timing = PAPER_ROUTE  # type: ignore[attr-defined]
