"""Scenario -> the parts of a run: plant, reference table, controller, disturbance, sensors.

The one place that knows both the plants and the controllers (the latter through their
registry, wmr_mj/registry.py); nothing below it imports either.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import threading
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from wmr_mj.disturbances import disturbance_table
from wmr_mj.environment.registry import make_environment
from wmr_mj.errors import InputError
from wmr_mj.laser import laser_spec
from wmr_mj.params import RobotParams, robot_params
from wmr_mj.registry import CONTROLLERS
from wmr_mj.sensors import Sensors
from wmr_mj.trajectories.base import PSI, VX, VY, X, Y
from wmr_mj.trajectories.registry import make_reference


@dataclass
class RunParts:
    scenario: dict[str, Any]
    params: RobotParams
    plant: Any
    controller: Any
    reference: Any
    t: np.ndarray
    ref: np.ndarray
    dist: np.ndarray
    sensors: Sensors
    environment: Any | None
    n: int
    laser: Any | None = None  # a LaserSpec (wmr_mj/laser.py) where sensors.laser is on


def initial_state(ref_row: np.ndarray, p: RobotParams) -> tuple[float, float, float, float, float]:
    """A on the path behind P, heading along P's tangent, wheels at the reference speed."""
    phi = float(ref_row[PSI])
    c, s = math.cos(phi), math.sin(phi)
    vx, vy = float(ref_row[VX]), float(ref_row[VY])
    v = c * vx + s * vy
    w = (c * vy - s * vx) / p.d if p.d > 0 else 0.0
    x = float(ref_row[X]) - p.d * c
    y = float(ref_row[Y]) - p.d * s
    return x, y, phi, (v + p.b * w) / p.r, (v - p.b * w) / p.r


def _warn_afc_stability(controller: Any, plant: Any) -> None:
    """Say, in one line on stderr, where the controller's AFC loop is built outside its
    stability bound, against the plant's own wheel acceleration response where it has one: the
    run goes ahead (a study of the bound needs such runs) and its divergence is reported as any
    other."""
    check = getattr(controller, "afc_stability", None)
    if check is None:
        return
    measure = getattr(plant, "response_matrix", None)
    why = (check(measure(), f"the {plant.name} plant's") if measure is not None else check())
    if why is not None:
        print(f"wmr-mj: warning: {why}", file=sys.stderr)


def make_controller(sc: dict[str, Any], params: RobotParams) -> Any:
    """The scenario's controller from its registered factory: factory(params=..., dt=...,
    **options), the options being the `[controller]` keys other than `name`."""
    c = sc["controller"]
    options = {k: v for k, v in c.items() if k != "name"}
    return CONTROLLERS.get(c["name"]).factory(params=params, dt=float(sc["dt"]), **options)


def build(sc: dict[str, Any], controller: Any = None) -> RunParts:
    """The parts of a run of the resolved scenario `sc`; `controller`, an object, replaces the
    one its `[controller]` table names."""
    params = robot_params(sc["robot"])
    dt, duration = float(sc["dt"]), float(sc["duration"])
    n = int(round(duration / dt))
    t = np.arange(n) * dt
    env = make_environment(sc)
    reference, ref = _reference(sc, t)
    dist = disturbance_table(sc["disturbance"], t, params, dt)
    # The bounds on input (wmr_mj.errors) keep these finite; this makes sure no NaN or
    # infinity enters a run from its input whatever a trajectory's own options allow.
    for table, key in ((ref, "trajectory"), (dist, "disturbance")):
        if np.isfinite(table).all():  # the whole table at once: row by row costs 10x more
            continue
        bad = ~np.isfinite(table).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise InputError(key, sc[key], f"options whose table is finite at every step "
                             f"(it is not at t = {k * dt:g} s)")
    laser = laser_spec(sc["sensors"], dt)
    if sc["plant"] == "mujoco":
        from wmr_mj.plants.mujoco_plant import MujocoPlant

        plant = MujocoPlant(params, dt=dt, decorate=_decorate(env, None, params))
    else:
        from wmr_mj.plants.analytic import AnalyticPlant

        plant = AnalyticPlant(params, dt=dt)
    if controller is None:
        controller = make_controller(sc, params)
    plant.reset(*initial_state(ref[0], params))
    _warn_afc_stability(controller, plant)
    sensors = Sensors(sc["sensors"], n, sc["seed"])
    return RunParts(sc, params, plant, controller, reference, t, ref, dist, sensors, env, n,
                    laser)


# Tables kept by a process that runs many scenarios (the engine's workers: keep_references):
# a paper matrix runs each path a dozen times, and tabulating one costs more than some runs.
_KEPT: OrderedDict[tuple[Any, ...], np.ndarray] = OrderedDict()
_KEEP = 0
_KEPT_LOCK = threading.Lock()


def keep_references(count: int = 3) -> None:
    """Keep the last `count` tabulated references of this process (0: keep none) for the runs
    that follow; each run gets its own copy, so a run that re-plans edits only its own."""
    global _KEEP
    with _KEPT_LOCK:
        _KEEP = max(0, int(count))
        while len(_KEPT) > _KEEP:
            _KEPT.popitem(last=False)


@contextlib.contextmanager
def references_kept(count: int = 3) -> Iterator[None]:
    """keep_references(count) for the runs of a `with` block, then as before."""
    before = _KEEP
    keep_references(count)
    try:
        yield
    finally:
        keep_references(before)


def _reference(sc: dict[str, Any], t: np.ndarray) -> tuple[Any, np.ndarray]:
    """The scenario's reference and its table at times t (a kept one's copy where there is
    one). A CSV file may change between runs: its table is never kept."""
    reference = make_reference(sc["trajectory"], sc["environment"])
    name = sc["trajectory"].get("name")
    if not _KEEP or not isinstance(name, str) or name.lower().endswith(".csv"):
        return reference, reference.tabulate(t)
    kind = type(reference)
    key = (f"{kind.__module__}.{kind.__qualname__}",
           json.dumps(sc["trajectory"], sort_keys=True, default=repr),
           json.dumps(sc["environment"], sort_keys=True, default=repr),
           float(sc["dt"]), len(t))
    with _KEPT_LOCK:  # a Dask worker may run several tasks in threads of one process
        table = _KEPT.get(key)
    if table is None:
        table = reference.tabulate(t)
    with _KEPT_LOCK:
        _KEPT[key] = table
        _KEPT.move_to_end(key)
        while len(_KEPT) > _KEEP:
            _KEPT.popitem(last=False)
    return reference, table.copy()


def _decorate(env: Any, laser: Any, params: RobotParams) -> Any:
    """What MuJoCo's scene gets besides the robot: the environment's geoms and, in the laser's
    twin of the plant's model (wmr_mj/laser.py), the laser's fan."""
    if env is None and laser is None:
        return None

    def decorate(spec: Any) -> None:
        if env is not None:
            env.add_to_spec(spec)
        if laser is not None:
            from wmr_mj.laser import add_to_spec

            add_to_spec(spec, laser, params)

    return decorate
