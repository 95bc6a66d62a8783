"""The roundabout of the paper's restricted-environment test, defined once as data.

A four-arm roundabout centred at the origin: a raised central island, a circulating carriageway of
`ring_lanes` lanes round it, and four straight approach roads (east, north, west, south: arms at
0°, 90°, 180°, 270°) with one lane per direction. Curbs bound the road. Everything else is derived
from the `Roundabout` dataclass, so that the planner's map, the MuJoCo scene and the clearance
metric all read the same numbers:

- `obstacles()`: the primitive shapes (island cylinder, curb boxes, barriers of closed arms);
- `add_to_spec(spec)`: those shapes as static MuJoCo geoms;
- `distance(points)`: exact 2-D distance from points to the nearest of those shapes;
- `occupancy_grid(resolution)`: the map for the planner, occupied = obstacles + off-road.

The built-in map `roundabout` (wmr_mj/environment/maps.py, `roundabout_map`) is these shapes, with
the lanes, the circulation and the road surface as its road-rules layer.

Traffic rule: `side` is the side of the road one drives on. Right-hand traffic circulates
counter-clockwise round the island (seen from above, +z up), left-hand traffic clockwise.

Frames: arm k has outward unit axis u = (cos αk, sin αk), αk = k·90°, and left normal
n = (−sin αk, cos αk). A point's `along` coordinate is u·p and its `lateral` coordinate n·p.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from wmr_mj.environment.shapes import Box, Cylinder, Grid, Obstacle, _as_points, distances
from wmr_mj.errors import InputError

__all__ = ["ARM_NAMES", "SIDES", "Box", "Cylinder", "Grid", "Obstacle", "Roundabout"]

ARM_NAMES: tuple[str, ...] = ("east", "north", "west", "south")
SIDES: tuple[str, ...] = ("right", "left")

# Colours of the static scene (RGBA): grass on the island, concrete curbs, a red-white barrier.
ISLAND_RGBA = (0.36, 0.58, 0.30, 1.0)
CURB_RGBA = (0.78, 0.77, 0.74, 1.0)
BARRIER_RGBA = (0.85, 0.20, 0.15, 1.0)

# --------------------------------------------------------------------------------------------
# The roundabout


@dataclass(frozen=True)
class Roundabout:
    """A four-arm roundabout at the origin (all lengths in metres).

    Defaults follow a small urban single-lane-arm roundabout: a 6 m island, a two-lane circulating
    carriageway of 2.5 m lanes (outer radius 11 m), 15 m approach arms with one 2.5 m lane per
    direction, and 0.3 m × 0.15 m curbs.
    """

    island_radius: float = 6.0
    """Radius of the central island (its curb face)."""
    lane_width: float = 2.5
    """Width of every lane, on the ring and on the arms."""
    ring_lanes: int = 2
    """Lanes of the circulating carriageway (lane 0 is the inner one)."""
    arm_length: float = 15.0
    """Length of each approach arm, from the outer edge of the ring to the arm's open end."""
    curb_thickness: float = 0.3
    curb_height: float = 0.15
    island_height: float = 0.3
    """The island stands higher than the curbs: a raised, planted island."""
    curb_segment: float = 1.0
    """Target length of the straight boxes that approximate the ring's outer curb."""
    side: Literal["right", "left"] = "right"
    """The side of the road one drives on; fixes the direction of circulation."""
    closed_arms: tuple[str, ...] = ()
    """Arms blocked by a barrier across the road (a walled-off region, for tests and what-ifs)."""
    barrier_offset: float = 3.0
    """Distance from the ring's outer edge to the barrier of a closed arm."""

    def __post_init__(self) -> None:
        for name in ("island_radius", "lane_width", "arm_length", "curb_thickness",
                     "curb_height", "island_height", "curb_segment", "barrier_offset"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"roundabout.{name}", value, "a finite number > 0 (metres)")
        if not (isinstance(self.ring_lanes, int) and self.ring_lanes >= 1):
            raise InputError("roundabout.ring_lanes", self.ring_lanes, "an integer >= 1")
        if self.side not in SIDES:
            raise InputError("roundabout.side", self.side, "'right' or 'left'")
        if isinstance(self.closed_arms, str):
            raise InputError("roundabout.closed_arms", self.closed_arms,
                             "a tuple of arm names, e.g. ('north',)")
        for arm in self.closed_arms:
            if arm not in ARM_NAMES:
                raise InputError("roundabout.closed_arms", arm, ", ".join(ARM_NAMES))
        # Adjacent arms' curbs must leave some ring curb between them.
        if self.arm_half_width + self.curb_thickness >= self.ring_outer_radius * math.sin(
                math.pi / 4):
            raise InputError("roundabout.lane_width", self.lane_width,
                             "a width for which an arm's half-width plus curb stays below "
                             "ring_outer_radius·sin 45°, so that adjacent arms do not overlap")
        if self.barrier_offset >= self.arm_length:
            raise InputError("roundabout.barrier_offset", self.barrier_offset,
                             f"< arm_length ({self.arm_length} m)")

    # ---- derived dimensions and the rule ------------------------------------------------

    @property
    def ring_outer_radius(self) -> float:
        """Outer edge of the circulating carriageway (face of its outer curb)."""
        return self.island_radius + self.ring_lanes * self.lane_width

    @property
    def arm_half_width(self) -> float:
        """Half the width of an arm: one lane each way."""
        return self.lane_width

    @property
    def arm_end(self) -> float:
        """`along` coordinate of every arm's open end."""
        return self.ring_outer_radius + self.arm_length

    @property
    def circulation(self) -> str:
        """'counter-clockwise' for right-hand traffic, 'clockwise' for left-hand traffic."""
        return "counter-clockwise" if self.side == "right" else "clockwise"

    @property
    def circulation_sign(self) -> int:
        """+1 when the legal angular progress round the island is positive (counter-clockwise)."""
        return 1 if self.side == "right" else -1

    @property
    def rule(self) -> dict[str, str]:
        return {"side": self.side, "circulation": self.circulation}

    # ---- arms and lanes --------------------------------------------------------------------

    @staticmethod
    def arm_index(arm: int | str, field_name: str = "arm") -> int:
        """0..3 for an arm given by name (east, north, west, south) or index."""
        if isinstance(arm, str) and arm.lower() in ARM_NAMES:
            return ARM_NAMES.index(arm.lower())
        if isinstance(arm, (int, np.integer)) and not isinstance(arm, bool) and 0 <= arm < 4:
            return int(arm)
        raise InputError(field_name, arm, "east, north, west, south (or 0, 1, 2, 3)")

    def arm_frame(self, arm: int | str) -> tuple[np.ndarray, np.ndarray]:
        """(u, n): the arm's outward unit axis and its left normal."""
        a = self.arm_index(arm) * math.pi / 2
        return np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])

    def lane_offset(self, arm: int | str, inbound: bool) -> float:
        """Lateral offset (along n) of the centre of the arm's inbound or outbound lane.

        Driving inbound (heading −u) one's right-hand side is +n; so right-hand traffic keeps the
        inbound lane at +lane_width/2 and the outbound lane at −lane_width/2, and left-hand
        traffic the reverse.
        """
        side = 1.0 if self.side == "right" else -1.0
        return side * (1.0 if inbound else -1.0) * self.lane_width / 2

    def lane_point(self, arm: int | str, inbound: bool, along: float) -> np.ndarray:
        """The point on the centre line of an arm's lane at the given `along` coordinate."""
        u, n = self.arm_frame(arm)
        return along * u + self.lane_offset(arm, inbound) * n

    def ring_lane_radius(self, lane: Literal["inner", "outer"] | int) -> float:
        """Radius of the centre line of a ring lane ('inner', 'outer' or an index from inside)."""
        if lane == "inner":
            k = 0
        elif lane == "outer":
            k = self.ring_lanes - 1
        elif isinstance(lane, int) and not isinstance(lane, bool) and 0 <= lane < self.ring_lanes:
            k = lane
        else:
            raise InputError("lane", lane, f"'inner', 'outer' or 0..{self.ring_lanes - 1}")
        return self.island_radius + (k + 0.5) * self.lane_width

    def default_start(self, arm: int | str) -> np.ndarray:
        """Centre of the arm's inbound lane, 2 m from its open end."""
        return self.lane_point(arm, inbound=True, along=self.arm_end - 2.0)

    def default_goal(self, arm: int | str) -> np.ndarray:
        """Centre of the arm's outbound lane, 2 m from its open end."""
        return self.lane_point(arm, inbound=False, along=self.arm_end - 2.0)

    # ---- the road surface ----------------------------------------------------------------

    def on_road(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """True (n,) where a point lies on the road surface (ring or arm), obstacles ignored."""
        p = _as_points(points)
        r = np.hypot(p[:, 0], p[:, 1])
        road = (r > self.island_radius) & (r <= self.ring_outer_radius)
        for k in range(4):
            road |= self._in_arm_strip(k, p) & (r > self.island_radius)
        return road

    def in_arm(self, arm: int | str, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """True (n,) where a point lies on the arm's road beyond the circulating carriageway."""
        p = _as_points(points)
        k = self.arm_index(arm)
        return self._in_arm_strip(k, p) & (np.hypot(p[:, 0], p[:, 1]) > self.ring_outer_radius)

    def _in_arm_strip(self, k: int, p: np.ndarray) -> np.ndarray:
        u, n = self.arm_frame(k)
        along, lateral = p @ u, p @ n
        return (np.abs(lateral) <= self.arm_half_width) & (along > 0) & (along <= self.arm_end)

    # ---- obstacles, and everything built from them ----------------------------------------

    @cached_property
    def _obstacles(self) -> tuple[Obstacle, ...]:
        shapes: list[Obstacle] = [
            Cylinder("env/island", (0.0, 0.0), self.island_radius, self.island_height)]
        shapes += self._ring_curbs()
        shapes += self._arm_curbs()
        shapes += self._barriers()
        return tuple(shapes)

    def obstacles(self) -> list[Obstacle]:
        """The primitive shapes of the environment: island, ring curb chain, arm curbs, barriers.

        The MuJoCo geoms (`add_to_spec`), the clearance metric (`distance`) and the occupancy
        grid are all built from this list.
        """
        return list(self._obstacles)

    def _ring_curbs(self) -> list[Box]:
        """The outer curb of the ring: a chain of short boxes on each arc between two arms.

        Each box is tangent to the ring's outer edge (its inner face is a tangent chord, so it never
        reaches into the carriageway), and long enough that neighbours meet at their outer faces,
        so the chain is tight.
        """
        ro, t = self.ring_outer_radius, self.curb_thickness
        # Angle, from an arm's axis, where that arm's edge meets the ring's outer edge.
        gamma = math.asin(self.arm_half_width / ro)
        arc = math.pi / 2 - 2 * gamma
        n = max(1, math.ceil(arc * ro / self.curb_segment))
        delta = arc / n
        half_len = (ro + t) * math.tan(delta / 2)
        # The inner face's ends reach a little past the box's own angular sector; pull the chain
        # in by that much so the end boxes stop at the arm's edge instead of poking into the arm.
        spill = math.atan(half_len / ro) - delta / 2
        delta = (arc - 2 * spill) / n
        half_len = (ro + t) * math.tan(delta / 2)
        boxes = []
        for k in range(4):
            first = k * math.pi / 2 + gamma + spill
            for i in range(n):
                theta = first + (i + 0.5) * delta
                c = (ro + t / 2) * np.array([math.cos(theta), math.sin(theta)])
                boxes.append(Box(f"env/ring_curb_{k}_{i:02d}", (float(c[0]), float(c[1])),
                                 (half_len, t / 2), theta + math.pi / 2, self.curb_height))
        return boxes

    def _arm_curbs(self) -> list[Box]:
        """Two straight curbs per arm, from where the arm's edge meets the ring to its end.

        Named by side: `_ccw` is the curb on the side of the next arm counter-clockwise (+n),
        `_cw` the other (so the south arm's `_ccw` curb is its east one).
        """
        ro, w, t = self.ring_outer_radius, self.arm_half_width, self.curb_thickness
        a0 = math.sqrt(ro * ro - w * w)  # `along` where the arm's edge line crosses the ring edge
        boxes = []
        for k, name in enumerate(ARM_NAMES):
            u, n = self.arm_frame(k)
            for side, sgn in (("ccw", 1.0), ("cw", -1.0)):
                c = (a0 + self.arm_end) / 2 * u + sgn * (w + t / 2) * n
                boxes.append(Box(f"env/arm_curb_{name}_{side}", (float(c[0]), float(c[1])),
                                 ((self.arm_end - a0) / 2, t / 2), k * math.pi / 2,
                                 self.curb_height))
        return boxes

    def _barriers(self) -> list[Box]:
        """A barrier across each closed arm, overlapping both its curbs so nothing slips past."""
        w, t = self.arm_half_width, self.curb_thickness
        boxes = []
        for name in self.closed_arms:
            k = ARM_NAMES.index(name)
            u, _ = self.arm_frame(k)
            c = (self.ring_outer_radius + self.barrier_offset) * u
            boxes.append(Box(f"env/barrier_{name}", (float(c[0]), float(c[1])), (t / 2, w + t),
                             k * math.pi / 2, 2 * self.curb_height))
        return boxes

    def distance(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """Euclidean distance (n,) in the plane from each point to the nearest obstacle; 0 inside.

        Exact for the primitives of `obstacles()` (disc and rectangles). It knows nothing of the
        off-road area beyond the arms' open ends, which has no obstacle.
        """
        return distances(self._obstacles, points)

    def occupancy_grid(self, resolution: float = 0.1, padding: float = 1.0) -> Grid:
        """The planner's map: a cell is occupied when its centre is off the road or in an obstacle.

        The map spans the whole roundabout plus `padding` metres; beyond the arms' open ends it
        is occupied (off the road), so a laser sees a wall there.
        """
        if not (isinstance(resolution, (int, float)) and 0 < resolution <= 1.0):
            raise InputError("resolution", resolution, "a cell size in metres, 0 < r <= 1")
        half = self.arm_end + self.curb_thickness + padding
        n = math.ceil(2 * half / resolution)
        x0 = -n * resolution / 2
        centres = x0 + (np.arange(n) + 0.5) * resolution
        xx, yy = np.meshgrid(centres, centres)  # rows are y, columns x: occupied[iy, ix]
        pts = np.column_stack([xx.ravel(), yy.ravel()])
        free = self.on_road(pts)
        # Only road cells can hold an obstacle that matters (a barrier); off-road is occupied.
        idx = np.flatnonzero(free)
        free[idx] = self.distance(pts[idx]) > 0.0
        return Grid((x0, x0), float(resolution), ~free.reshape(n, n))

    def add_to_spec(self, spec: object) -> list[str]:
        """Add every obstacle to `spec.worldbody` as a static geom; return the geom names.

        Geoms are named `env/...`, collide with the robot only (contype=1, conaffinity=2: the
        robot's geoms have contype=2, conaffinity=1; the floor contype=1, conaffinity=2), and
        stand on z = 0 with the height from the data.
        """
        import mujoco  # the scene is optional for planning; import only where it is needed

        if not isinstance(spec, mujoco.MjSpec):
            raise InputError("spec", type(spec).__name__, "a mujoco.MjSpec")
        names = []
        for o in self._obstacles:
            if isinstance(o, Cylinder):
                kwargs = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                              size=[o.radius, o.height / 2, 0.0],
                              pos=[o.center[0], o.center[1], o.height / 2],
                              rgba=list(ISLAND_RGBA))
            else:
                half_yaw = o.yaw / 2
                rgba = BARRIER_RGBA if o.name.startswith("env/barrier") else CURB_RGBA
                kwargs = dict(type=mujoco.mjtGeom.mjGEOM_BOX,
                              size=[o.half_size[0], o.half_size[1], o.height / 2],
                              pos=[o.center[0], o.center[1], o.height / 2],
                              quat=[math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)],
                              rgba=list(rgba))
            spec.worldbody.add_geom(name=o.name, contype=1, conaffinity=2, **kwargs)
            names.append(o.name)
        return names
