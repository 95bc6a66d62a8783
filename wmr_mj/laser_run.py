"""The laser in a run: reads each scan from the plant and hands it to the re-planner, where the
run follows a planned path on a map. What the runner passes to run_loop as `on_scan`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wmr_mj.laser import AnalyticLaser, MujocoLaser, Scan
from wmr_mj.replan import Replanner


def _goal(sc: dict[str, Any], env_map: Any) -> np.ndarray:
    g = sc["trajectory"].get("goal")
    return np.asarray(g if g is not None and len(g) else env_map.goal, dtype=float)


def _timing(reference: Any, ref: np.ndarray) -> tuple[float, float]:
    """(cruise speed, acceleration of a ramp) of the planned reference: its own speed profile's
    where it has one, else its table's top speed reached over a tenth of its period."""
    prof = getattr(reference, "profile", None)
    cruise = float(getattr(prof, "cruise_speed", 0.0) or 0.0)
    ramp = float(getattr(prof, "ramp_time", 0.0) or 0.0)
    if not cruise > 0:
        cruise = float(np.hypot(ref[:, 2], ref[:, 3]).max())
    if not ramp > 0:
        ramp = 0.1 * float(getattr(reference, "period", 10.0))
    return cruise, cruise / ramp if ramp > 0 else math.inf


class LaserRun:
    """Scans of one run (`scans`) and, on a planned path with a map, its re-planner."""

    def __init__(self, parts: Any) -> None:
        sc, laser = parts.scenario, parts.laser
        self.laser = laser
        self.mujoco = sc["plant"] == "mujoco"
        scans = -(-int(parts.n) // laser.period)  # steps 0, period, 2 period, ... before n
        if self.mujoco:
            from wmr_mj.build import _decorate

            self.reader: Any = MujocoLaser(parts.plant, laser,
                                           _decorate(parts.environment, laser, parts.params),
                                           scans=scans)
        else:
            self.reader = AnalyticLaser(laser, parts.params, parts.environment,
                                        parts.plant.dt, scans=scans)
        self.plant = parts.plant
        self.replanner: Replanner | None = None
        env_map = _map_of(parts.environment)
        if sc["trajectory"]["name"] == "planned" and env_map is not None:
            cruise, accel = _timing(parts.reference, parts.ref)
            self.replanner = Replanner(
                env_map, _goal(sc, env_map), float(sc["trajectory"].get("margin", 0.5)),
                float(parts.params.chassis_half_width), parts.ref, parts.plant.dt, cruise,
                accel, laser.range)
            far = self.replanner.far_cells()
            self.reader.watch(*(far if far is not None else (None,)))

    def on_scan(self, k: int) -> None:
        """run_loop's `on_scan`: the scan before step k, and what the re-planner makes of it.
        The scan stays in the reader's table unless it shows a hit that may be new (or the last
        re-plan failed): the re-planner would find nothing else in it."""
        reader, rp = self.reader, self.replanner
        if not self.mujoco:
            x, y, phi = self.plant.state[:3]
            reader.aim(x, y, phi)
        if reader.cast(k) or (rp is not None and rp.retrying):
            if rp is not None:
                rp(reader.scan(len(reader) - 1))

    @property
    def scans(self) -> list[Scan]:
        """Every scan of the run so far, in order."""
        return self.reader.scans()

    @property
    def replans(self) -> int:
        return self.replanner.replans if self.replanner is not None else 0

    def summary(self) -> dict[str, Any]:
        """What metrics.json says of the laser and the re-planning."""
        log = self.replanner.log if self.replanner is not None else None
        secs = log.plan_seconds if log is not None else []
        return {"rays": self.laser.rays, "fov": self.laser.fov, "range": self.laser.range,
                "rate": self.laser.rate,
                "scans": len(self.reader),
                "replanning": self.replanner is not None,
                "replan_failures": [{"t": t, "reason": why} for t, why in log.failures]
                if log is not None else [],
                "plan_s_max": max(secs) if secs else None}

    def record(self) -> dict[str, Any]:
        """The scans and re-planned paths, for run.rrd and the video."""
        paths = self.replanner.log.paths if self.replanner is not None else []
        return {"scans": self.scans, "paths": paths}


def _map_of(env: Any) -> Any:
    """The environment's map, where it is one the planner can re-plan on."""
    for m in (env, getattr(env, "map", None)):
        if m is not None and callable(getattr(m, "with_mapped", None)):
            return m
    return None
