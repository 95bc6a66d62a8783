"""Re-planning during a run: what the laser saw that the map did not have, and a new path
around it when it blocks the path ahead.

At every scan (wmr_mj/loop.py calls `on_scan` before the scan's step) the hits that lie off every
shape the planner knows are new obstacles; they are remembered, a grid cell each. When one of
them lies within the required clearance (robot half-width + margin) of the reference ahead of
P (as far as the laser reaches), the planner runs again on the map with every remembered hit
added to it, from the present reference point towards the goal, leaving along the present
direction of travel, and the reference from this step on is replaced by the new path, re-timed
from the present speed (wmr_mj/retime.py): no jump in position or speed. The controller sees
nothing of this but its reference.

Re-planning is synchronous: the new reference applies from the scan's own step, so the loop
never runs on a reference the scan has shown blocked (no simulated time passes while it plans).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wmr_mj.laser import Scan
from wmr_mj.retime import Retimed, blend
from wmr_mj.trajectories.base import PSI, VX, VY, X, Y

# A hit this close to a known shape is that shape (ray casting and the map agree to rounding).
KNOWN_TOLERANCE = 0.05  # m
# The old path turns into the new one over this fraction of the distance to the nearest new
# obstacle, within these bounds (m): wmr_mj/retime.py, `blend`.
BLEND_FRACTION, BLEND_MIN, BLEND_MAX = 0.4, 0.3, 2.0
# The reference ahead is checked at points this far apart in time.
_AHEAD_STRIDE_S = 0.05


@dataclass
class Replanned:
    """One re-planned path: taken up at step `k` (time `t`), its polyline and why."""

    k: int
    t: float
    xy: np.ndarray
    length: float
    plan_s: float


@dataclass
class ReplanLog:
    paths: list[Replanned] = field(default_factory=list)
    failures: list[tuple[float, str]] = field(default_factory=list)
    plan_seconds: list[float] = field(default_factory=list)


def _plan_with_maps(m: Any, start: np.ndarray, goal: np.ndarray, margin: float,
                    heading: float) -> np.ndarray:
    """The laser-simulator planner on map `m` (wmr_mj/planning/planner.py)."""
    from wmr_mj.planning.planner import plan

    return np.asarray(plan(m, start=start, goal=goal, margin=margin, heading=heading).path_xy,
                      dtype=float)


class Replanner:
    """Watches the scans of a run on a planned path and re-plans around new obstacles."""

    def __init__(self, env_map: Any, goal: np.ndarray, margin: float, half_width: float,
                 ref: np.ndarray, dt: float, cruise: float, accel: float,
                 laser_range: float,
                 planner: Callable[[Any, np.ndarray, np.ndarray, float, float], np.ndarray]
                 = _plan_with_maps) -> None:
        self.map = env_map
        self.goal = np.asarray(goal, dtype=float)
        self.margin, self.required = float(margin), float(half_width) + float(margin)
        self.ref, self.dt = ref, float(dt)
        self.cruise, self.accel = float(cruise), float(accel)
        self.range = float(laser_range)
        self.planner = planner
        self.known = getattr(env_map, "mapped_distance", None) or env_map.distance
        self.resolution = float(getattr(env_map, "resolution", 0.1))
        grid = getattr(env_map, "grid", None)
        # Cells over a cell and a half from every occupied one: a hit there is off the known shapes.
        self._far = None
        if grid is not None:
            self.resolution = float(grid.resolution)
            # Padded by two cells that are never far: every point off the map clips onto them.
            self._far = np.pad(grid.distance_map > 1.5 * self.resolution, 2)
            self._origin = np.asarray(grid.origin, dtype=float) - 2 * self.resolution
            self._per_cell = 1.0 / self.resolution
            self._last = np.array([self._far.shape[1] - 1, self._far.shape[0] - 1])
        self._seen: dict[tuple[int, int], np.ndarray] = {}
        self._retry = False  # the last re-plan failed: try again at the next scan
        self.log = ReplanLog()
        self._stride = max(1, int(round(_AHEAD_STRIDE_S / self.dt)))

    @property
    def replans(self) -> int:
        return len(self.log.paths)

    @property
    def retrying(self) -> bool:
        """The last re-plan failed: the next scan is looked at whatever it shows."""
        return self._retry

    def far_cells(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(the padded grid of cells far from every known shape, its corner, cells per metre):
        a scan none of whose hits falls in a far cell shows nothing new (new_hits finds none),
        and needs no look. None where the map has no grid: then any hit needs one."""
        if self._far is None:
            return None
        return self._far, self._origin, self._per_cell

    def new_hits(self, scan: Scan) -> np.ndarray:
        """The scan's hits off every shape the planner knows (h, 2)."""
        if not scan.hit.any():
            return np.empty((0, 2))
        hits = scan.hits()
        if self._far is not None:
            # A hit on a known shape lies in or next to one of the grid's occupied cells: only
            # the others need the exact distance. Cells counted from the padded grid's corner,
            # clipped onto its border (never far) when off the map.
            cells = ((hits - self._origin) * self._per_cell).astype(np.intp)
            np.maximum(cells, 0, out=cells)
            np.minimum(cells, self._last, out=cells)
            hits = hits[self._far[cells[:, 1], cells[:, 0]]]
            if not len(hits):
                return hits
        return hits[self.known(hits) > KNOWN_TOLERANCE]

    def _remember(self, hits: np.ndarray) -> None:
        res = self.resolution
        for p in hits:
            self._seen.setdefault((math.floor(p[0] / res), math.floor(p[1] / res)), p)

    def _ahead(self, k: int) -> np.ndarray:
        """Reference points from step k on, as far as the laser reaches along the path."""
        # No further than P gets in the time the range takes at the top speed.
        horizon = int(self.range / max(self.cruise, 1e-9) / self.dt * 1.5) + self._stride
        rows = self.ref[k:k + horizon:self._stride, :2]
        if not len(rows):
            return rows
        step = np.linalg.norm(np.diff(rows, axis=0), axis=1)
        reach = np.concatenate(([0.0], np.cumsum(step)))
        return rows[reach <= self.range]

    def blocked(self, k: int, hits: np.ndarray) -> bool:
        if not len(hits):
            return False
        ahead = self._ahead(k)
        if not len(ahead):
            return False
        d = np.linalg.norm(ahead[:, None, :] - hits[None, :, :], axis=2)
        return bool(d.min() < self.required)

    def __call__(self, scan: Scan) -> None:
        """Read one scan (taken at step scan.k); re-plan if the path ahead is blocked."""
        hits = self.new_hits(scan)
        if not len(hits) and not self._retry:
            return  # nothing new: what was seen before was cleared by the last re-plan
        self._remember(hits)
        seen = np.array(list(self._seen.values())).reshape(-1, 2)
        if scan.k < len(self.ref) and self.blocked(scan.k, seen):
            self._replan(scan.k)

    def _seen_map(self) -> Any:
        from wmr_mj.environment.shapes import Cylinder

        r = self.resolution / 2
        shapes = [Cylinder(f"seen/{i}", (float(p[0]), float(p[1])), r, 1.0)
                  for i, p in enumerate(self._seen.values())]
        return self.map.with_mapped(shapes)

    def _replan(self, k: int) -> None:
        row = self.ref[k]
        start = row[[X, Y]].copy()
        heading = float(row[PSI])
        v0 = float(math.hypot(row[VX], row[VY]))
        t0 = time.perf_counter()
        try:
            xy = self.planner(self._seen_map(), start, self.goal, self.margin, heading)
        except Exception as e:  # noqa: BLE001 - a failed plan keeps the present reference
            self.log.failures.append((k * self.dt, f"{type(e).__name__}: {e}"))
            self.log.plan_seconds.append(time.perf_counter() - t0)
            self._retry = True
            return
        self._retry = False
        # The new path leaves from the take-over point itself, turning away from the old one
        # over a length in proportion to how far off the nearest new obstacle is.
        xy = np.vstack([start, xy[np.linalg.norm(xy - start, axis=1) > 1e-6]])
        seen = np.array(list(self._seen.values())).reshape(-1, 2)
        near = float(np.linalg.norm(seen - start, axis=1).min()) if len(seen) else self.range
        old = self.ref[k::self._stride, :2]
        xy = blend(old, xy, float(np.clip(BLEND_FRACTION * near, BLEND_MIN, BLEND_MAX)))
        path = Retimed(xy, heading, v0, self.cruise, self.accel)
        t = np.arange(len(self.ref) - k) * self.dt
        # Tabulated up to the first row at rest on the goal: the speed plan clamps every later
        # time to its end, so each later row is that one (the table often runs far beyond).
        moving = min(len(t), int(np.searchsorted(t, path.speed.duration)) + 1)
        rows = path.tabulate(t[:moving])
        # The heading continues the present one's unwrapping.
        rows[:, PSI] += 2 * math.pi * round((heading - rows[0, PSI]) / (2 * math.pi))
        self.ref[k:k + moving] = rows
        self.ref[k + moving:] = rows[-1]
        elapsed = time.perf_counter() - t0
        self.log.plan_seconds.append(elapsed)
        self.log.paths.append(Replanned(k, k * self.dt, path.xy(), path.length, elapsed))
