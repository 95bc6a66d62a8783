"""The laser-simulator planner (Ali and Mailah, refs 11–12 of the paper) on the roundabout's grid.

The published steps were not found; this is the approach as described there, made concrete:

1. From the current node, simulate a laser range finder on the occupancy grid: cast `n_rays` rays
   over a field of view `fov` centred on the direction of travel, each walking the grid cell by
   cell until it meets an occupied cell or `max_range`. The hits bound the free road.
2. Candidate next nodes lie on the rays within `max_turn` of the direction of travel, one `step`
   from the node, and are admissible when the way there keeps at least robot half-width +
   `margin` from occupied space (distance transform of the grid) and from every laser hit, never
   turns against the circulation on the ring (angular progress round the island has the rule's
   sign), and makes progress along the route.
3. The road rule picks one: the route is a chain of legs (approach in the entry arm's inbound
   lane, circulate in the chosen ring lane, depart into the exit arm's outbound lane, arrive at
   the goal); each leg says what progress means and which lane to keep. The best candidate
   trades progress against the look-ahead distance from that lane and the turn it takes.
4. Repeat until the goal is within one step; then smooth the node chain into waypoints.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import ndimage

from wmr_mj.environment.roundabout import ARM_NAMES, Grid, Roundabout
from wmr_mj.errors import InputError

LEGS: tuple[str, ...] = ("approach", "circulate", "depart", "arrive")


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the laser-simulator planner (SI units: metres, radians)."""

    n_rays: int = 91
    """Rays per simulated scan."""
    fov: float = 1.5 * math.pi
    """Field of view of the simulated laser, centred on the direction of travel (270°)."""
    max_range: float = 10.0
    """Range of the simulated laser."""
    step: float = 0.5
    """Distance from one node to the next."""
    margin: float = 0.5
    """Clearance kept beyond the robot's half-width (the chassis' swing in turns and tracking)."""
    robot_half_width: float = 0.2
    lane: Literal["inner", "outer"] = "inner"
    """Lane of the circulating carriageway to drive in."""
    max_iterations: int = 1000
    """Most nodes to place before the goal counts as unreachable."""
    max_turn: float = math.radians(30.0)
    """Largest change of direction from one node to the next (only these rays give candidates)."""
    lane_weight: float = 1.5
    """Weight of the look-ahead lane error against progress (both in metres)."""
    turn_weight: float = 0.05
    """Weight of the turn angle (metres per radian)."""
    lookahead: float = 2.0
    """Distance ahead of a candidate, along its direction, at which the lane error is measured."""
    exit_lead: float = 5.0
    """Arc length along the ring lane, before the exit lane's mouth, at which departure begins."""
    arrive_radius: float = 3.0
    """Distance from the goal within which the node heads straight for the goal."""
    smoothing: float = 1.0
    """Standard deviation (metres of path) of the Gaussian that smooths the node chain."""
    waypoint_spacing: float = 0.5
    """Spacing of the output waypoints."""
    resolution: float = 0.1
    """Cell size of the occupancy grid built when `plan` gets none."""
    allow_u_turn: bool = False
    """Allow exit == entry (a U-turn all the way round the island)."""
    max_time: float = 10.0
    """Wall-clock seconds of search before the goal counts as unreachable (a bound, never reached
    by a plan that succeeds: within it the search is deterministic)."""
    clearance_weight: float = 0.3
    """Weight, off the road rules, of the clearance beyond the required one (capped at
    `clearance_cap`) against progress: keeps the path off the obstacles' faces."""
    clearance_cap: float = 1.0
    """Clearance beyond the required one (m) past which more counts for nothing."""

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"planner.{name}", v, "a finite number > 0")

        def non_negative(name: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"planner.{name}", v, "a finite number >= 0")

        for name in ("fov", "max_range", "step", "robot_half_width", "lookahead", "exit_lead",
                     "arrive_radius", "waypoint_spacing", "resolution", "max_time",
                     "clearance_cap"):
            positive(name)
        for name in ("margin", "max_turn", "lane_weight", "turn_weight", "smoothing",
                     "clearance_weight"):
            non_negative(name)
        if not (isinstance(self.n_rays, int) and self.n_rays >= 3):
            raise InputError("planner.n_rays", self.n_rays, "an integer >= 3")
        if self.fov > 2 * math.pi:
            raise InputError("planner.fov", self.fov, "at most 2π rad (a full circle)")
        if self.max_turn > self.fov / 2:
            raise InputError("planner.max_turn", self.max_turn,
                             f"at most half the field of view ({self.fov / 2:.3f} rad)")
        if self.step >= self.max_range:
            raise InputError("planner.step", self.step,
                             f"less than max_range ({self.max_range} m)")
        if self.lane not in ("inner", "outer"):
            raise InputError("planner.lane", self.lane, "'inner' or 'outer'")
        if self.arrive_radius < self.step:
            raise InputError("planner.arrive_radius", self.arrive_radius,
                             f"at least one step ({self.step} m)")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise InputError("planner.max_iterations", self.max_iterations, "an integer >= 1")

    @property
    def required_clearance(self) -> float:
        """Clearance every node and path point keeps from occupied space."""
        return self.robot_half_width + self.margin


@dataclass
class Plan:
    """The planner's result: the node chain, every simulated ray, and the smoothed waypoints."""

    nodes: np.ndarray
    """(k, 2) nodes, from start to goal."""
    rays: list[tuple[np.ndarray, np.ndarray]]
    """Every cast ray as (origin, end); `end` is the hit, or the point at max_range."""
    path_xy: np.ndarray
    """(n, 2) smoothed waypoints, from start to goal."""
    start: np.ndarray
    goal: np.ndarray
    rule: dict[str, str]
    """{"side": "right"|"left", "circulation": "counter-clockwise"|"clockwise"}."""
    length: float
    """Length of the waypoint polyline."""
    min_clearance: float
    """Least distance from the path to the environment: the exact distance to the obstacles and
    the grid's distance to any occupied cell (off-road included), whichever is smaller."""
    entry: str
    exit: str
    lane: str
    required_clearance: float
    node_legs: list[str] = field(default_factory=list)
    """The route leg each node was placed in (same length as `nodes`)."""
    planning_time: float = 0.0
    """Wall-clock seconds spent in `plan`, grid building included."""
    grid: Grid | None = field(default=None, repr=False)
    map_name: str = "roundabout"
    margin: float = 0.5
    reached: bool = True
    """False for the partial plan of a search that stopped short of the goal."""
    iterations: int = 0
    """Nodes the search placed (laser scans cast)."""


# --------------------------------------------------------------------------------------------
# The simulated laser


def cast_rays(grid: Grid, origin: np.ndarray, angles: np.ndarray,
              max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays from `origin` at world `angles` through the grid, cell by cell.

    Returns (ranges, hit): the distance to the first occupied cell along each ray (the point
    where the ray enters it), capped at `max_range`, and whether an occupied cell was met within
    range. Off the map counts as occupied. Exact grid traversal (the cells of Amanatides–Woo),
    all rays and all cells at once: every crossing of a vertical or horizontal cell wall within
    range, sorted along each ray, starts the next cell, identified at the midpoint to the
    crossing after it.
    """
    angles = np.asarray(angles, dtype=float).reshape(-1)
    res = grid.resolution
    o = (np.asarray(origin, dtype=float).reshape(2) - np.asarray(grid.origin)) / res
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    limit = max_range / res
    k = np.arange(1, math.ceil(limit) + 3, dtype=float)[None, :]
    fx, fy = math.floor(o[0]), math.floor(o[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        # The crossing's numerator chosen first, then one division (a ray along an axis never
        # crosses the walls across it).
        tx = np.where(dx == 0, np.inf, np.where(dx > 0, fx + k - o[0], fx + 1 - k - o[0]) / dx)
        ty = np.where(dy == 0, np.inf, np.where(dy > 0, fy + k - o[1], fy + 1 - k - o[1]) / dy)
    t = np.sort(np.concatenate([np.zeros((len(angles), 1)), tx, ty], axis=1), axis=1)
    t_next = np.concatenate([t[:, 1:], np.full((len(angles), 1), np.inf)], axis=1)
    t_mid = np.where(np.isfinite(t_next), 0.5 * (t + t_next), t + 0.5)
    t_mid = np.minimum(t_mid, limit + 2.0)  # beyond the range only the mask below matters
    ix = np.floor(o[0] + t_mid * dx).astype(np.int64)
    iy = np.floor(o[1] + t_mid * dy).astype(np.int64)
    ny, nx = grid.shape
    # Off the map is occupied: the cells clipped onto the walled grid's border.
    occ = grid.walled[np.clip(iy, -1, ny) + 1, np.clip(ix, -1, nx) + 1]
    stop = occ & (t <= limit)
    hit = stop.any(axis=1)
    first = np.argmax(stop, axis=1)
    ranges = np.where(hit, t[np.arange(len(angles)), first] * res, max_range)
    return ranges, hit


def scan_offsets(cfg: PlannerConfig) -> np.ndarray:
    """Ray directions relative to the direction of travel, evenly spread over the field of view."""
    if cfg.fov >= 2 * math.pi - 1e-9:
        # A full circle: avoid casting the backward ray twice.
        return np.linspace(-math.pi, math.pi, cfg.n_rays, endpoint=False)
    return np.linspace(-cfg.fov / 2, cfg.fov / 2, cfg.n_rays)


# --------------------------------------------------------------------------------------------
# The road rule: legs of the route, what progress means in each, and which lane to keep


def _wrap(a: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to (−π, π]."""
    return -((-np.asarray(a) + math.pi) % (2 * math.pi) - math.pi)


def _polar_angle(p: np.ndarray) -> np.ndarray:
    """Angle round the island centre (the origin) of points (..., 2)."""
    return np.arctan2(p[..., 1], p[..., 0])


class _Route:
    """The road rule for one trip from an entry arm to an exit arm.

    Legs, in order: `approach` (inbound lane of the entry arm, toward the ring), `circulate`
    (the chosen ring lane, in the legal direction), `depart` (into the exit arm's outbound lane)
    and `arrive` (straight for the goal). The leg only moves forward.
    """

    def __init__(self, env: Roundabout, entry: int, exit_: int, cfg: PlannerConfig,
                 start: np.ndarray, goal: np.ndarray) -> None:
        self.env, self.cfg, self.goal = env, cfg, goal
        self.sign = env.circulation_sign
        self.u_in, self.n_in = env.arm_frame(entry)
        self.u_out, self.n_out = env.arm_frame(exit_)
        self.offset_in = env.lane_offset(entry, inbound=True)
        self.offset_out = env.lane_offset(exit_, inbound=False)
        self.r_lane = env.ring_lane_radius(cfg.lane)
        # Legal angle to turn through, from the start to the mouth of the exit lane (where its
        # centre line meets the ring's outer edge): in (0, 2π), so a U-turn goes all the way round.
        mouth = env.lane_point(exit_, inbound=False, along=env.ring_outer_radius)
        total = (self.sign * (_polar_angle(mouth) - _polar_angle(start))) % (2 * math.pi)
        self.depart_after = total - cfg.exit_lead / self.r_lane
        self.leg = "approach"
        self.turned = 0.0  # legal angle turned so far, round the island
        self.clearance_weight = 0.0  # the lanes keep the path off the curbs

    def angular_progress(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Angle (rad) turned round the island from p to each c, positive in the legal sense."""
        return self.sign * _wrap(_polar_angle(c) - _polar_angle(p))

    def legal(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        """False (m,) for moves from p to candidates c that turn against the circulation.

        The rule binds on the circulating carriageway. In the arms, the direction is that of the
        lane (progress along the arm, required of every move), and a sideways move toward the
        curb, which turns a hair against the circulation round the distant centre, is allowed.
        """
        on_ring = (np.linalg.norm(c, axis=-1) <= self.env.ring_outer_radius) | (
            np.linalg.norm(p) <= self.env.ring_outer_radius)
        return ~on_ring | (self.angular_progress(p, c) >= -1e-12)

    def progress(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Metres of route progress from node p to each candidate c, in the current leg."""
        if self.leg == "approach":
            return (p - c) @ self.u_in  # toward the ring, along the entry arm
        if self.leg == "circulate":
            return self.angular_progress(p, c) * self.r_lane  # arc length along the lane
        if self.leg == "depart":
            return (c - p) @ self.u_out  # out along the exit arm
        return np.linalg.norm(self.goal - p) - np.linalg.norm(self.goal - c, axis=-1)

    def lane_error(self, q: np.ndarray) -> np.ndarray:
        """Distance (m) of points q from the centre line of the lane the current leg keeps."""
        if self.leg == "approach":
            return np.abs(q @ self.n_in - self.offset_in)
        if self.leg == "circulate":
            return np.abs(np.linalg.norm(q, axis=-1) - self.r_lane)
        if self.leg == "depart":
            return np.abs(q @ self.n_out - self.offset_out)
        return np.zeros(len(q))  # arriving: the goal itself is the target

    def advance(self, p_old: np.ndarray, p_new: np.ndarray) -> None:
        """Account for the move to p_new and step to the next leg when its condition holds."""
        self.turned += float(self.angular_progress(p_old, p_new[None, :])[0])
        if self.leg == "approach" and np.linalg.norm(p_new) <= self.env.ring_outer_radius:
            self.leg = "circulate"  # on the ring
        if self.leg == "circulate" and self.turned >= self.depart_after:
            self.leg = "depart"  # close enough to the exit to start leaving the ring
        if self.leg == "depart" and np.linalg.norm(self.goal - p_new) <= self.cfg.arrive_radius:
            self.leg = "arrive"


# --------------------------------------------------------------------------------------------
# The planner


def plan(env: Roundabout, entry_arm: int | str = "south", exit_arm: int | str = "north",
         cfg: PlannerConfig | None = None, start: Sequence[float] | None = None,
         goal: Sequence[float] | None = None, grid: Grid | None = None) -> Plan:
    """Plan a path through the roundabout from `entry_arm` to `exit_arm` by the laser simulator.

    `start` and `goal` default to the centres of the entry arm's inbound and the exit arm's
    outbound lane, 2 m from the arms' open ends. `grid` defaults to
    `env.occupancy_grid(cfg.resolution)`. Raises InputError for an unknown arm, exit == entry
    (unless cfg.allow_u_turn), a start or goal inside an obstacle, off its arm or short of the
    required clearance, and a goal that cannot be reached (walled off, no admissible candidate,
    or the iteration limit).
    """
    t0 = time.perf_counter()
    cfg = cfg if cfg is not None else PlannerConfig()
    entry = env.arm_index(entry_arm, "entry_arm")
    exit_ = env.arm_index(exit_arm, "exit_arm")
    if entry == exit_ and not cfg.allow_u_turn:
        raise InputError("exit_arm", exit_arm,
                         f"an arm other than the entry arm '{ARM_NAMES[entry]}' "
                         "(set allow_u_turn to go all the way round)")
    grid = grid if grid is not None else env.occupancy_grid(cfg.resolution)
    required = cfg.required_clearance
    start_xy = _check_endpoint("start", start, env.default_start(entry), env, grid, entry,
                               required)
    goal_xy = _check_endpoint("goal", goal, env.default_goal(exit_), env, grid, exit_, required)
    _check_connected(grid, start_xy, goal_xy, required)

    route = _Route(env, entry, exit_, cfg, start_xy, goal_xy)
    try:
        nodes, legs, rays = _explore(grid, route, cfg, start_xy, goal_xy,
                                     -env.arm_frame(entry)[0], t0)
    except SearchStopped as e:
        raise InputError("goal", _shown(goal_xy), f"a goal the planner can reach; {e.reason}"
                         ) from None
    path = _smooth(nodes, grid, env, cfg)
    return Plan(
        nodes=nodes, rays=rays, path_xy=path, start=start_xy, goal=goal_xy, rule=env.rule,
        length=float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
        min_clearance=_path_clearance(path, grid, env), entry=ARM_NAMES[entry],
        exit=ARM_NAMES[exit_], lane=cfg.lane, required_clearance=required, node_legs=legs,
        planning_time=time.perf_counter() - t0, grid=grid)


class SearchStopped(Exception):
    """The search stopped short of the goal: why, and the nodes and rays placed so far."""

    def __init__(self, reason: str, nodes: list[np.ndarray], legs: list[str],
                 rays: list[tuple[np.ndarray, np.ndarray]]) -> None:
        super().__init__(reason)
        self.reason, self.nodes, self.legs, self.rays = reason, np.array(nodes), legs, rays


def _explore(grid: Grid, route: Any, cfg: PlannerConfig, start: np.ndarray, goal: np.ndarray,
             heading0: np.ndarray, t0: float | None = None
             ) -> tuple[np.ndarray, list[str], list[tuple[np.ndarray, np.ndarray]]]:
    """Place nodes from start to goal, one laser scan per node (steps 1–4 of the module doc).

    `route` is the rule: a road-rules `_Route`, or any object with the same `leg`, `legal`,
    `progress`, `lane_error`, `advance` and `clearance_weight`. Raises SearchStopped when no
    candidate is admissible, or at `max_iterations` nodes or `max_time` seconds from `t0`.
    """
    t0 = time.perf_counter() if t0 is None else t0
    required = cfg.required_clearance
    offsets = scan_offsets(cfg)
    steerable = np.abs(offsets) <= cfg.max_turn + 1e-12  # rays that may carry a candidate
    p = start.copy()
    heading = math.atan2(heading0[1], heading0[0])
    nodes, legs, rays = [p.copy()], [route.leg], []
    for _ in range(cfg.max_iterations):
        if route.leg == "arrive" and np.linalg.norm(goal - p) <= cfg.step \
                and _segments_clear(grid, p, goal[None, :], required)[0]:
            nodes.append(goal.copy())
            legs.append(route.leg)
            return np.array(nodes), legs, rays

        # 1. Simulate the laser: the hits bound the free road seen from p.
        angles = heading + offsets
        ranges, hit = cast_rays(grid, p, angles, cfg.max_range)
        directions = np.column_stack([np.cos(angles), np.sin(angles)])
        ends = p + ranges[:, None] * directions
        here = p.copy()  # one origin for the node's rays
        rays.extend((here, e) for e in ends)

        # 2. Candidates: one step along each steerable ray the laser found free for that far.
        along_ray = steerable & (ranges >= cfg.step)
        cand = p + cfg.step * directions[along_ray]
        cand_dirs = directions[along_ray]
        turn = np.abs(offsets[along_ray])
        hits = ends[hit]
        admissible = _segments_clear(grid, p, cand, required)
        to_hits = _min_distance(cand, hits) if len(hits) else None
        if to_hits is not None:
            admissible &= to_hits >= required
        admissible &= route.legal(p, cand)
        progress = route.progress(p, cand)
        admissible &= progress > 1e-6 * cfg.step  # every node must advance along the route
        if not admissible.any():
            raise SearchStopped(
                f"no admissible candidate at node {len(nodes) - 1} "
                f"({p[0]:.2f}, {p[1]:.2f}) in leg '{route.leg}': every ray within "
                f"±{math.degrees(cfg.max_turn):.0f}° is blocked, short of "
                f"{required:.2f} m clearance, against the circulation or without progress",
                nodes, legs, rays)

        # 3. The road rule chooses: progress, minus look-ahead lane error, minus the turn.
        ahead = _extrapolate(cand, angles[along_ray], offsets[along_ray] / cfg.step,
                             cfg.lookahead)
        score = (progress - cfg.lane_weight * route.lane_error(ahead) - cfg.turn_weight * turn)
        if route.clearance_weight > 0:
            clear = grid.clearance(cand)
            if to_hits is not None:
                clear = np.minimum(clear, to_hits)
            score = score + route.clearance_weight * np.clip(clear - required, 0.0,
                                                             cfg.clearance_cap)
        best = int(np.argmax(np.where(admissible, score, -np.inf)))
        p_new = cand[best]
        heading = math.atan2(cand_dirs[best, 1], cand_dirs[best, 0])
        route.advance(p, p_new)
        p = p_new
        nodes.append(p.copy())
        legs.append(route.leg)
        if time.perf_counter() - t0 > cfg.max_time:
            raise SearchStopped(
                f"it searched for max_time={cfg.max_time:g} s without reaching the goal; "
                f"stopped at "
                f"({p[0]:.2f}, {p[1]:.2f}), {np.linalg.norm(goal - p):.2f} m from the goal",
                nodes, legs, rays)
    raise SearchStopped(
        f"it placed max_iterations={cfg.max_iterations} nodes without reaching the goal; "
        f"stopped at "
        f"({p[0]:.2f}, {p[1]:.2f}) in leg '{route.leg}', {np.linalg.norm(goal - p):.2f} m "
        "from the goal", nodes, legs, rays)


def _extrapolate(points: np.ndarray, headings: np.ndarray, curvature: np.ndarray,
                 length: float) -> np.ndarray:
    """Where each candidate would be after `length` metres more at its own constant curvature.

    A candidate's turn over one step sets its curvature; measuring the lane error there rather
    than along a straight line keeps a node chain that circles at the lane's own curvature on the
    lane's centre line, instead of cutting inside it.
    """
    straight = np.abs(curvature) < 1e-9
    k = np.where(straight, 1.0, curvature)
    end = headings + curvature * length
    arc = np.column_stack([np.sin(end) - np.sin(headings), np.cos(headings) - np.cos(end)])
    arc /= k[:, None]
    line = length * np.column_stack([np.cos(headings), np.sin(headings)])
    return points + np.where(straight[:, None], line, arc)


def _segments_clear(grid: Grid, p: np.ndarray, ends: np.ndarray, required: float) -> np.ndarray:
    """True (m,) for each segment p → ends[i] whose points all keep `required` grid clearance."""
    if len(ends) == 0:
        return np.zeros(0, dtype=bool)
    length = float(np.max(np.linalg.norm(ends - p, axis=1)))
    n = max(2, math.ceil(length / (grid.resolution / 2)) + 1)
    s = np.linspace(0.0, 1.0, n)
    pts = p + s[None, :, None] * (ends - p)[:, None, :]  # (m, n, 2)
    ok = grid.clearance(pts.reshape(-1, 2)).reshape(len(ends), n) >= required
    return ok.all(axis=1)


def _shown(p: np.ndarray) -> tuple[float, float]:
    """A point as plain, rounded floats, for messages."""
    return (round(float(p[0]), 3), round(float(p[1]), 3))


def _min_distance(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Distance (n,) from each of points (n, 2) to the nearest of others (m, 2)."""
    return np.min(np.linalg.norm(points[:, None, :] - others[None, :, :], axis=2), axis=1)


def parse_point(value: Sequence[float] | None, default: Sequence[float],
                key: str) -> np.ndarray:
    """A start or goal [x, y] as an array (`default` where None), or InputError naming `key`."""
    if value is None:
        return np.asarray(default, dtype=float)
    try:
        p = np.asarray(value, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise InputError(key, value, "two numbers [x, y] in metres") from None
    if not np.isfinite(p).all():
        raise InputError(key, value, "two finite numbers [x, y] in metres")
    return p


def _check_endpoint(field_name: str, value: Sequence[float] | None, default: np.ndarray,
                    env: Roundabout, grid: Grid, arm: int, required: float) -> np.ndarray:
    """The start or goal as an array, or InputError naming what is wrong with it."""
    if value is None:
        return np.asarray(default, dtype=float)
    p = parse_point(value, default, field_name)
    shown = _shown(p)
    inside = [o.name for o in env.obstacles() if o.distance(p[None, :])[0] <= 0.0]
    if inside:
        raise InputError(field_name, shown,
                         f"a point on the road, not inside an obstacle (this one is inside "
                         f"{inside[0]})")
    if not env.on_road(p)[0] or grid.is_occupied(p)[0]:
        raise InputError(field_name, shown, "a point on the road surface (this one is off it)")
    clearance = min(float(grid.clearance(p)[0]), float(env.distance(p)[0]))
    if clearance < required:
        raise InputError(field_name, shown,
                         f"a point at least {required:.2f} m (robot half-width + margin) from "
                         f"obstacles and road edges (this one is {clearance:.2f} m)")
    if not env.in_arm(arm, p)[0]:
        role = "entry" if field_name == "start" else "exit"
        raise InputError(field_name, shown,
                         f"a point on the {ARM_NAMES[arm]} arm (the {role} arm), outside the "
                         "circulating carriageway")
    return p


def _check_connected(grid: Grid, start: np.ndarray, goal: np.ndarray, required: float) -> None:
    """InputError unless free road with the required clearance joins start and goal.

    A cheap test before the search: a goal walled off (a closed arm) is reported as such rather
    than as a search that got stuck.
    """
    free = grid.distance_map - grid.resolution >= required
    labels, _ = ndimage.label(free)
    (sx, sy), (gx, gy) = grid.world_to_cell(np.array([start, goal]))
    if labels[sy, sx] == 0 or labels[sy, sx] != labels[gy, gx]:
        raise InputError("goal", _shown(goal),
                         f"a goal reachable from the start; this one is walled off from it (no "
                         f"free road with {required:.2f} m clearance joins them)")


# --------------------------------------------------------------------------------------------
# From nodes to waypoints


def _resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points evenly spaced by arc length along a polyline, both ends kept."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, math.ceil(s[-1] / spacing) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])])


def _gaussian_smooth(points: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing (sigma in samples) that keeps both end points and straight ends.

    The ends are padded by point reflection (2·p0 − p_k), under which a straight run stays
    straight and the end point is a fixed point of the filter.
    """
    if sigma <= 0:
        return points.copy()
    pad = min(len(points) - 1, math.ceil(4 * sigma))
    head = 2 * points[0] - points[pad:0:-1]
    tail = 2 * points[-1] - points[-2:-pad - 2:-1]
    padded = np.vstack([head, points, tail])
    smooth = ndimage.gaussian_filter1d(padded, sigma, axis=0, mode="nearest")
    return smooth[pad:pad + len(points)]


def _path_clearance(path: np.ndarray, grid: Grid, env: Roundabout) -> float:
    """Least clearance along the waypoint polyline (densified): see Plan.min_clearance."""
    dense = _resample(path, grid.resolution / 2)
    cells = grid.world_to_cell(dense)
    inside = grid.in_map(cells)
    on_grid = np.zeros(len(dense))
    on_grid[inside] = grid.distance_map[cells[inside, 1], cells[inside, 0]]
    return float(min(on_grid.min(), env.distance(dense).min()))


def _smooth(nodes: np.ndarray, grid: Grid, env: Roundabout, cfg: PlannerConfig) -> np.ndarray:
    """Smooth the node chain into evenly spaced waypoints that keep the required clearance.

    The chain is resampled densely, Gaussian-smoothed (which irons out the zig-zag of discrete
    ray directions) and resampled at `waypoint_spacing`. If smoothing cuts a corner too close,
    the smoothing is halved until it does not; the raw chain, which the search checked, is the
    last resort.
    """
    required = cfg.required_clearance
    ds = grid.resolution
    dense = _resample(nodes, ds)
    sigma = cfg.smoothing
    for _ in range(6):
        path = _resample(_gaussian_smooth(dense, sigma / ds), cfg.waypoint_spacing)
        check = _resample(path, ds / 2)
        if min(grid.clearance(check).min(), env.distance(check).min()) >= required:
            return path
        sigma /= 2
    return nodes.copy()
