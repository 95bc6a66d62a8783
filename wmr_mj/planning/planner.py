"""The laser-simulator planner on any map: `plan(map, start, goal, margin) -> Plan`.

From each node a simulated laser (rays cast cell by cell on the map's occupancy grid,
laser_simulator.cast_rays) bounds the free space around it; the next node is one step along one
of the rays within `max_turn` of the direction of travel, admissible when the way there keeps
robot half-width + margin from occupied space (the grid's distance transform) and from every
laser hit. Among the admissible ones the rule picks the best by

    progress toward the goal + clearance_weight · min(clearance − required, clearance_cap)
                             − turn_weight · |turn|

Progress is the drop in the distance to the goal measured through the free space that keeps the
required clearance (a wavefront from the goal over the grid, 8-connected, computed once), so
that a greedy choice never runs into a dead end of the map. A map with road rules (the
roundabout) has them replace progress and clearance by its legs: approach in the entry arm's
lane, circulate in the legal direction, depart, arrive (laser_simulator._Route).

The search is deterministic (no randomness, ties broken by ray order) and bounded: at most
`max_iterations` nodes and `max_time` seconds. A goal it cannot reach raises PlanningError (exit
status 1) with the partial plan, so that plan.png shows how far it got.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from wmr_mj.environment.maps import Map, check_endpoints
from wmr_mj.environment.roundabout import ARM_NAMES
from wmr_mj.environment.shapes import Grid
from wmr_mj.errors import InputError, PlanningError
from wmr_mj.planning.laser_simulator import (
    Plan,
    PlannerConfig,
    SearchStopped,
    _explore,
    _Route,
    _smooth,
    parse_point,
)

__all__ = ["Plan", "PlannerConfig", "geodesic_field", "plan"]


class _Known:
    """What the smoothing and clearance checks read: the exact distance to the known shapes."""

    def __init__(self, m: Map) -> None:
        self.distance = m.mapped_distance


def geodesic_field(grid: Grid, free: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Metres from each cell to the goal's cell through `free` cells (8-connected steps between
    centres); infinity for cells not joined to it."""
    ny, nx = free.shape
    idx = np.full(free.shape, -1, dtype=np.int64)
    cells = np.flatnonzero(free.ravel())
    idx.ravel()[cells] = np.arange(len(cells))
    rows, cols, weights = [], [], []
    res = grid.resolution
    for dy, dx, w in ((0, 1, res), (1, 0, res), (1, 1, res * math.sqrt(2)),
                      (1, -1, res * math.sqrt(2))):
        a = idx[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)]
        b = idx[max(0, dy):ny - max(0, -dy) or None, max(0, dx):nx - max(0, -dx) or None]
        both = (a >= 0) & (b >= 0)
        rows.append(a[both])
        cols.append(b[both])
        weights.append(np.full(int(both.sum()), w))
    n = len(cells)
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n, n)).tocsr()
    gx, gy = grid.world_to_cell(goal)[0]
    out = np.full(free.shape, np.inf)
    source = idx[gy, gx]
    if source < 0:
        return out
    out.ravel()[cells] = dijkstra(graph, directed=False, indices=int(source))
    return out


class _FreeRoute:
    """The rule off the road: progress is the drop of the geodesic distance to the goal."""

    def __init__(self, grid: Grid, geo: np.ndarray, goal: np.ndarray, cfg: PlannerConfig) -> None:
        self.grid, self.geo, self.goal, self.cfg = grid, geo, goal, cfg
        self.leg = "free"
        self.clearance_weight = cfg.clearance_weight

    def _geo(self, q: np.ndarray) -> np.ndarray:
        cells = self.grid.world_to_cell(q)
        inside = self.grid.in_map(cells)
        out = np.full(len(cells), np.inf)
        out[inside] = self.geo[cells[inside, 1], cells[inside, 0]]
        # Within the goal's own cell the geodesic is 0; the straight distance keeps progress
        # positive down to the goal itself.
        return out + 1e-3 * np.linalg.norm(q - self.goal, axis=-1)

    def legal(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        return np.ones(len(c), dtype=bool)

    def progress(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        g = self._geo(c)
        return np.where(np.isfinite(g), self._geo(p[None, :])[0] - g, -np.inf)

    def lane_error(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(len(q))

    def advance(self, p_old: np.ndarray, p_new: np.ndarray) -> None:
        if np.linalg.norm(self.goal - p_new) <= self.cfg.arrive_radius:
            self.leg = "arrive"

    def descent(self, p: np.ndarray) -> np.ndarray:
        """The unit direction of steepest geodesic descent at p (the first heading)."""
        angles = np.linspace(-math.pi, math.pi, 72, endpoint=False)
        d = np.column_stack([np.cos(angles), np.sin(angles)])
        drop = self.progress(p, p + self.cfg.step * d)
        return d[int(np.argmax(drop))]


def _arm_of(m: Map, p: np.ndarray, key: str) -> int:
    env = m.road.roundabout  # type: ignore[union-attr]
    for k in range(4):
        if env.in_arm(k, p)[0]:
            return k
    raise InputError(key, [round(float(v), 3) for v in p],
                     "a point on one of the roundabout's arms (east, north, west, south), "
                     "outside the circulating carriageway")


def plan(m: Map, start: Sequence[float] | None = None, goal: Sequence[float] | None = None,
         margin: float = 0.5, cfg: PlannerConfig | None = None, heading: float | None = None,
         start_key: str = "start", goal_key: str = "goal") -> Plan:
    """Plan a path on map `m` from `start` to `goal` (default: the map's) keeping robot
    half-width + `margin` of clearance (module doc). `cfg` sets the rest (its own margin is
    replaced by `margin`); `heading` (rad) is the first direction of travel (default: down the
    entry lane on a road map, else the steepest way toward the goal).

    Raises InputError (exit 2) for a start or goal outside the bounds, inside an obstacle or
    closed off by the map, and PlanningError (exit 1), holding the partial plan, for a goal
    the search cannot reach with the margin.
    """
    t0 = time.perf_counter()
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
        raise InputError("margin", margin, "a finite number >= 0 (metres)")
    cfg = replace(cfg if cfg is not None else PlannerConfig(), margin=float(margin))
    if m.road is not None:
        cfg = replace(cfg, lane=m.road.lane)  # type: ignore[arg-type]
    s = parse_point(start, m.start, start_key)
    g = parse_point(goal, m.goal, goal_key)
    check_endpoints(m, s, g, start_key, goal_key)
    grid = m.grid
    required = cfg.required_clearance
    known = _Known(m)
    for key, p in ((start_key, s), (goal_key, g)):
        clearance = min(float(grid.clearance(p)[0]), float(m.mapped_distance(p)[0]))
        if clearance < required:
            raise PlanningError(key, [round(float(v), 3) for v in p],
                                f"cannot be reached with margin {margin:g} m: it lies "
                                f"{clearance:.2f} m from the map's obstacles, short of the "
                                f"{required:.2f} m (robot half-width + margin) a plan keeps",
                                _make_plan(m, cfg, s[None, :], [], ["start"], s, g, s[None, :],
                                           "", "", grid, known, t0, reached=False))

    entry = exit_ = ""
    target = g
    if m.road is not None:
        e, x = _arm_of(m, s, start_key), _arm_of(m, g, goal_key)
        if e == x and not cfg.allow_u_turn:
            raise InputError(goal_key, [round(float(v), 3) for v in g],
                             f"a point on an arm other than the start's ({ARM_NAMES[e]})")
        entry, exit_ = ARM_NAMES[e], ARM_NAMES[x]
        route = _Route(m.road.roundabout, e, x, cfg, s, g)
        h0 = -m.road.roundabout.arm_frame(e)[0]
    free = grid.distance_map - grid.resolution >= required
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    (sx, sy), (gx, gy) = grid.world_to_cell(np.array([s, g]))
    joined = bool(labels[sy, sx] != 0 and labels[sy, sx] == labels[gy, gx])
    geo = None
    if joined and m.road is None:
        geo = geodesic_field(grid, free, g)
    elif not joined:
        # Search toward the reachable cell nearest the goal: plan.png shows how far one gets.
        mine = labels == labels[sy, sx]
        iy, ix = np.nonzero(mine)
        centres = grid.cell_to_world(np.column_stack([ix, iy]))
        target = centres[int(np.argmin(np.linalg.norm(centres - g, axis=1)))]
        geo = geodesic_field(grid, free, target)
        if m.road is not None:
            route = _Route(m.road.roundabout, e, x, cfg, s, target)
    if m.road is None:
        route = _FreeRoute(grid, geo, target, cfg)  # type: ignore[arg-type]
        h0 = route.descent(s) if heading is None else None
    if heading is not None:
        h0 = np.array([math.cos(heading), math.sin(heading)])

    def partial(nodes: np.ndarray, rays: list, legs: list[str]) -> Plan:
        return _make_plan(m, cfg, nodes, rays, legs, s, g, nodes, entry, exit_, grid, known,
                          t0, reached=False)

    why = ""
    try:
        nodes, legs, rays = _explore(grid, route, cfg, s, target, h0, t0)
    except SearchStopped as e:
        if joined:
            raise PlanningError(goal_key, [round(float(v), 3) for v in g],
                                f"cannot be reached with margin {margin:g} m: {e.reason}",
                                partial(e.nodes, e.rays, e.legs)) from None
        nodes, legs, rays = e.nodes, e.legs, e.rays
    if not joined:
        end = nodes[-1]
        why = (f"cannot be reached with margin {margin:g} m: no way through the map keeps "
               f"{required:.2f} m (robot half-width "
               f"{cfg.robot_half_width:g} m + margin) from its obstacles; the search "
               f"got to ({end[0]:.2f}, {end[1]:.2f}), {np.linalg.norm(g - end):.2f} m from it")
        raise PlanningError(goal_key, [round(float(v), 3) for v in g], why,
                            partial(nodes, rays, legs))
    path = _smooth(nodes, grid, known, cfg)
    return _make_plan(m, cfg, nodes, rays, legs, s, g, path, entry, exit_, grid, known, t0)


def _make_plan(m: Map, cfg: PlannerConfig, nodes: np.ndarray, rays: list, legs: list[str],
               s: np.ndarray, g: np.ndarray, path: np.ndarray, entry: str, exit_: str,
               grid: Grid, known: _Known, t0: float, reached: bool = True) -> Plan:
    from wmr_mj.planning.laser_simulator import _path_clearance

    path = np.asarray(path, dtype=float).reshape(-1, 2)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0
    clearance = _path_clearance(path, grid, known) if len(path) > 1 else float(
        min(grid.clearance(path).min(), known.distance(path).min()))
    return Plan(nodes=np.asarray(nodes, dtype=float).reshape(-1, 2), rays=list(rays),
                path_xy=path, start=s, goal=g,
                rule=m.road.rule if m.road is not None else {}, length=length,
                min_clearance=clearance, entry=entry, exit=exit_,
                lane=cfg.lane if m.road is not None else "",
                required_clearance=cfg.required_clearance, node_legs=list(legs),
                planning_time=time.perf_counter() - t0, grid=grid, map_name=m.name,
                margin=cfg.margin, reached=reached, iterations=len(nodes) - 1)
