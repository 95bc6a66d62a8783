"""Environments as data: a `Map` of boxes and cylinders inside walled bounds.

One description gives everything a run and the planner read, so that they cannot disagree:

- `grid`: the planner's occupancy grid (mapped obstacles only, plus off-road where the map's
  road rules say so); a cell is occupied when any mapped obstacle touches it;
- `distance(points)`: the exact distance to everything physical (mapped, unmapped and walls),
  the run's clearance metric;
- `mapped_distance(points)`: the same over what the planner knows (mapped and walls);
- `add_to_spec(spec)`: every physical shape as a static MuJoCo geom.

A map comes from an `[environment]` table with `name = "map"` (`map_from_table`), or is built in
(`builtin_map`: `roundabout`, `factory`). `unmapped` shapes stand in the physics scene but not in
the planner's map. `road`, the optional road-rules layer, is what the roundabout switches on
(`road = { kind = "roundabout", side, lane, entry, exit }`): lanes, circulation and the road
surface, read by the planner (wmr_mj/planning/planner.py).

Every bad map is an InputError naming the key: sizes <= 0, a grid larger than MAX_GRID_CELLS,
a start or goal outside the bounds or inside an obstacle, obstacles that close the start or the
goal off from each other.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from wmr_mj.environment.roundabout import ARM_NAMES, Roundabout
from wmr_mj.environment.shapes import Box, Cylinder, Grid, Obstacle, distances
from wmr_mj.errors import (
    MAX_GRID_CELLS,
    MAX_MAGNITUDE,
    MAX_MAP_OBSTACLES,
    InputError,
    is_number,
    within,
)

BUILTIN_MAPS: tuple[str, ...] = ("roundabout", "factory")
MAP_KEYS: tuple[str, ...] = ("name", "bounds", "resolution", "boxes", "cylinders", "unmapped",
                             "start", "goal", "walls", "road")
BOX_KEYS: tuple[str, ...] = ("center", "size", "yaw", "height")
CYLINDER_KEYS: tuple[str, ...] = ("center", "radius", "height")
ROAD_KEYS: tuple[str, ...] = ("kind", "side", "lane", "entry", "exit")
DEFAULT_HEIGHT = 1.0
"""m: the height of a box or cylinder that gives none."""
WALL_THICKNESS = 0.2
WALL_HEIGHT = 1.0
# Robot half-width the map's own checks use: an obstacle closer than this to the start or goal
# closes it in whatever margin the planner keeps (the robot itself does not fit).
_ROBOT_HALF_WIDTH = 0.2

MAP_RGBA = (0.55, 0.55, 0.58, 1.0)
UNMAPPED_RGBA = (0.95, 0.55, 0.10, 1.0)
WALL_RGBA = (0.70, 0.68, 0.64, 1.0)
# The roundabout's colours, by geom name (island, curbs, barriers).
_NAMED_RGBA = (("env/island", (0.36, 0.58, 0.30, 1.0)), ("env/barrier", (0.85, 0.20, 0.15, 1.0)),
               ("env/", (0.78, 0.77, 0.74, 1.0)))


@dataclass(frozen=True)
class RoadRules:
    """The optional road-rules layer: a roundabout's lanes, circulation and road surface."""

    roundabout: Roundabout
    lane: str = "inner"
    entry: str = "south"
    exit: str = "north"

    @property
    def rule(self) -> dict[str, str]:
        return dict(self.roundabout.rule)

    def as_dict(self) -> dict[str, Any]:
        return {"kind": "roundabout", "side": self.roundabout.side, "lane": self.lane,
                "entry": self.entry, "exit": self.exit}


@dataclass(frozen=True)
class Map:
    """A restricted environment (metres, radians). See the module doc."""

    name: str
    bounds: tuple[float, float, float, float]
    """x_min, y_min, x_max, y_max."""
    resolution: float
    obstacles: tuple[Obstacle, ...]
    """The mapped shapes: in the planner's grid and in the scene."""
    unmapped: tuple[Obstacle, ...] = ()
    """Shapes in the scene only: what a laser may find that the map does not have."""
    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] = (0.0, 0.0)
    walls: bool = True
    """Walls all round the bounds, in the scene (the grid treats off-bounds as occupied anyway)."""
    road: RoadRules | None = None
    extra: tuple[Obstacle, ...] = field(default=(), repr=False)
    """Shapes added after the fact to the planner's map (what a laser saw, `with_mapped`)."""

    # ---- shapes --------------------------------------------------------------------------

    @cached_property
    def wall_boxes(self) -> tuple[Box, ...]:
        """Four boxes just outside the bounds, overlapping at the corners."""
        if not self.walls:
            return ()
        x0, y0, x1, y1 = self.bounds
        t = WALL_THICKNESS
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        hx, hy = (x1 - x0) / 2 + t, (y1 - y0) / 2 + t
        return (Box("env/wall_south", (cx, y0 - t / 2), (hx, t / 2), 0.0, WALL_HEIGHT),
                Box("env/wall_north", (cx, y1 + t / 2), (hx, t / 2), 0.0, WALL_HEIGHT),
                Box("env/wall_west", (x0 - t / 2, cy), (t / 2, hy), 0.0, WALL_HEIGHT),
                Box("env/wall_east", (x1 + t / 2, cy), (t / 2, hy), 0.0, WALL_HEIGHT))

    def physical(self) -> list[Obstacle]:
        """Every shape in the scene: mapped, unmapped, walls."""
        return [*self.obstacles, *self.unmapped, *self.wall_boxes]

    def known(self) -> list[Obstacle]:
        """Every shape the planner knows: mapped (and added), walls."""
        return [*self.obstacles, *self.extra, *self.wall_boxes]

    def distance(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """Exact distance (n,) from each point to the nearest physical shape; 0 inside."""
        return distances(self.physical(), points)

    def mapped_distance(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """Exact distance (n,) from each point to the nearest shape the planner knows."""
        return distances(self.known(), points)

    def with_mapped(self, shapes: Sequence[Obstacle]) -> Map:
        """This map with `shapes` added to the planner's map (not to the scene): what a laser
        found. Its grid is this one's with the new shapes' cells marked, only the cells round
        them evaluated (the same grid a full rebuild gives: occupancy of a union is the union
        of occupancies)."""
        out = replace(self, extra=(*self.extra, *shapes))
        if "grid" in self.__dict__ and shapes:
            g = self.grid
            occupied = g.occupied.copy()
            reach = self._reach
            ny, nx = occupied.shape
            for o in shapes:
                r = (o.radius if isinstance(o, Cylinder) else math.hypot(*o.half_size)) + reach
                (ix0, iy0), (ix1, iy1) = g.world_to_cell(np.array(
                    [[o.center[0] - r, o.center[1] - r], [o.center[0] + r, o.center[1] + r]]))
                ix0, iy0 = max(ix0, 0), max(iy0, 0)
                ix1, iy1 = min(ix1, nx - 1), min(iy1, ny - 1)
                if ix1 < ix0 or iy1 < iy0:
                    continue
                iy, ix = np.mgrid[iy0:iy1 + 1, ix0:ix1 + 1]
                pts = g.cell_to_world(np.column_stack([ix.ravel(), iy.ravel()]))
                near = o.distance(pts) <= reach
                occupied[iy.ravel()[near], ix.ravel()[near]] = True
            out.__dict__["grid"] = Grid(g.origin, g.resolution, occupied)
        return out

    @property
    def _reach(self) -> float:
        # The road layer rasterises as roads always were, by cell centres (its curbs are three
        # cells thick), so that the roundabout's planned route stays what it was.
        return 0.0 if self.road is not None else self.resolution * math.sqrt(0.5)

    # ---- the planner's grid ----------------------------------------------------------------

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(ny, nx) of the occupancy grid."""
        x0, y0, x1, y1 = self.bounds
        return (math.ceil((y1 - y0) / self.resolution - 1e-9),
                math.ceil((x1 - x0) / self.resolution - 1e-9))

    @cached_property
    def grid(self) -> Grid:
        """The planner's occupancy grid: a cell is occupied when a known shape comes within half
        a cell diagonal of its centre (so any shape touching the cell occupies it, however
        thin); with road rules, when its centre is off the road or inside a shape."""
        ny, nx = self.grid_shape
        x0, y0 = self.bounds[0], self.bounds[1]
        res = self.resolution
        xs = x0 + (np.arange(nx) + 0.5) * res
        ys = y0 + (np.arange(ny) + 0.5) * res
        xx, yy = np.meshgrid(xs, ys)  # rows are y: occupied[iy, ix]
        pts = np.column_stack([xx.ravel(), yy.ravel()])
        occupied = np.zeros(len(pts), dtype=bool)
        if self.road is not None:
            occupied |= ~self.road.roundabout.on_road(pts)
        idx = np.flatnonzero(~occupied)
        known = [*self.obstacles, *self.extra]
        reach = self._reach
        if known:
            occupied[idx] = distances(known, pts[idx]) <= reach
        return Grid((float(x0), float(y0)), float(res), occupied.reshape(ny, nx))

    # ---- the scene ----------------------------------------------------------------------

    def add_to_spec(self, spec: object) -> list[str]:
        """Add every physical shape to `spec.worldbody` as a static geom; return their names.

        Geoms collide with the robot only (contype=1, conaffinity=2, as the robot's geoms have
        contype=2, conaffinity=1) and stand on z = 0.
        """
        import mujoco  # planning needs no MuJoCo; import only where the scene is built

        if not isinstance(spec, mujoco.MjSpec):
            raise InputError("spec", type(spec).__name__, "a mujoco.MjSpec")
        unmapped = {id(o) for o in self.unmapped}
        names = []
        for o in self.physical():
            rgba = _rgba(o, id(o) in unmapped)
            if isinstance(o, Cylinder):
                kwargs = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                              size=[o.radius, o.height / 2, 0.0],
                              pos=[o.center[0], o.center[1], o.height / 2])
            else:
                half_yaw = o.yaw / 2
                kwargs = dict(type=mujoco.mjtGeom.mjGEOM_BOX,
                              size=[o.half_size[0], o.half_size[1], o.height / 2],
                              pos=[o.center[0], o.center[1], o.height / 2],
                              quat=[math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)])
            spec.worldbody.add_geom(name=o.name, contype=1, conaffinity=2, rgba=list(rgba),
                                    **kwargs)
            names.append(o.name)
        return names

    def obstacle_dicts(self) -> list[dict[str, Any]]:
        """Every physical shape as plain data (recordings, plan.json)."""
        unmapped = {id(o) for o in self.unmapped}
        return [shape_dict(o, mapped=id(o) not in unmapped) for o in self.physical()]

    def describe(self) -> dict[str, Any]:
        """The map as plain data, in the keys of its TOML table (plan.json)."""
        return {"name": self.name, "bounds": list(self.bounds), "resolution": self.resolution,
                "boxes": len([o for o in self.obstacles if isinstance(o, Box)]),
                "cylinders": len([o for o in self.obstacles if isinstance(o, Cylinder)]),
                "unmapped": len(self.unmapped), "walls": self.walls,
                "road": self.road.as_dict() if self.road is not None else None}


def shape_dict(o: Obstacle, mapped: bool = True) -> dict[str, Any]:
    if isinstance(o, Cylinder):
        return {"type": "cylinder", "center": list(o.center), "radius": o.radius,
                "height": o.height, "name": o.name, "mapped": mapped}
    return {"type": "box", "center": list(o.center), "half_size": list(o.half_size),
            "yaw": o.yaw, "height": o.height, "name": o.name, "mapped": mapped}


def _rgba(o: Obstacle, unmapped: bool) -> tuple[float, ...]:
    if unmapped:
        return UNMAPPED_RGBA
    if o.name.startswith("env/wall_"):
        return WALL_RGBA
    if o.name.startswith(("env/box_", "env/cylinder_")):
        return MAP_RGBA
    return next(rgba for prefix, rgba in _NAMED_RGBA if o.name.startswith(prefix))


# --------------------------------------------------------------------------------------------
# Reading a map from data


def _point(value: Any, key: str) -> tuple[float, float]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2
            and all(within(v) for v in value)):
        raise InputError(key, value, f"two finite numbers [x, y] in metres within "
                                     f"±{MAX_MAGNITUDE:g}")
    return float(value[0]), float(value[1])


def _positive(value: Any, key: str) -> float:
    if not (within(value) and value > 0):
        raise InputError(key, value, f"a number > 0 (metres), at most {MAX_MAGNITUDE:g}")
    return float(value)


def _table(value: Any, key: str, keys: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(key, value, f"a table with keys {', '.join(keys)}")
    for k in value:
        if k not in keys:
            raise InputError(f"{key}.{k}", value[k], f"a key among {', '.join(keys)}")
    return value


def _shapes(table: Mapping[str, Any], key: str, prefix: str) -> list[Obstacle]:
    """The boxes and cylinders of a table ({boxes = [...], cylinders = [...]})."""
    out: list[Obstacle] = []
    for kind in ("boxes", "cylinders"):
        items = table.get(kind, [])
        if not isinstance(items, list):
            raise InputError(f"{key}{kind}", items, "an array of tables")
        for i, item in enumerate(items):
            k = f"{key}{kind}[{i}]"
            if kind == "boxes":
                t = _table(item, k, BOX_KEYS)
                if "center" not in t or "size" not in t:
                    raise InputError(k, dict(t), "a box with center = [x, y] and size = [sx, sy]")
                size = t["size"]
                if not (isinstance(size, (list, tuple)) and len(size) == 2):
                    raise InputError(f"{k}.size", size, "two numbers [sx, sy] > 0 (full extent, m)")
                sx, sy = (_positive(v, f"{k}.size") for v in size)
                yaw = t.get("yaw", 0.0)
                if not within(yaw):
                    raise InputError(f"{k}.yaw", yaw, "a finite number (radians)")
                out.append(Box(f"env/{prefix}box_{i:02d}", _point(t["center"], f"{k}.center"),
                               (sx / 2, sy / 2), float(yaw),
                               _positive(t.get("height", DEFAULT_HEIGHT), f"{k}.height")))
            else:
                t = _table(item, k, CYLINDER_KEYS)
                if "center" not in t or "radius" not in t:
                    raise InputError(k, dict(t), "a cylinder with center = [x, y] and radius")
                out.append(Cylinder(f"env/{prefix}cylinder_{i:02d}",
                                    _point(t["center"], f"{k}.center"),
                                    _positive(t["radius"], f"{k}.radius"),
                                    _positive(t.get("height", DEFAULT_HEIGHT), f"{k}.height")))
    return out


def map_from_table(table: Mapping[str, Any], key: str = "environment",
                   name: str = "map") -> Map:
    """The Map an `[environment]` table with name = "map" describes (module doc); InputError
    naming `key.<field>` for anything wrong with it."""
    table = _table(table, key, MAP_KEYS)
    if "bounds" not in table:
        raise InputError(f"{key}.bounds", None, "[x_min, y_min, x_max, y_max] in metres")
    b = table["bounds"]
    if not (isinstance(b, (list, tuple)) and len(b) == 4 and all(within(v) for v in b)):
        raise InputError(f"{key}.bounds", b, "four finite numbers [x_min, y_min, x_max, y_max]")
    bounds = tuple(float(v) for v in b)
    if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
        raise InputError(f"{key}.bounds", list(b), "x_max > x_min and y_max > y_min")
    res = table.get("resolution", 0.1)
    if not (is_number(res) and math.isfinite(res) and 0 < res <= 1.0):
        raise InputError(f"{key}.resolution", res, "a cell size in metres, 0 < r <= 1")
    cells = (math.ceil((bounds[2] - bounds[0]) / res - 1e-9)
             * math.ceil((bounds[3] - bounds[1]) / res - 1e-9))
    if cells > MAX_GRID_CELLS:
        raise InputError(f"{key}.resolution", res,
                         f"a grid of at most {MAX_GRID_CELLS:,} cells (these bounds make "
                         f"{cells:,} at this resolution: coarser cells or smaller bounds)")
    walls = table.get("walls", True)
    if not isinstance(walls, bool):
        raise InputError(f"{key}.walls", walls, "true or false")
    mapped = _shapes(table, f"{key}.", "")
    un = _table(table.get("unmapped", {}), f"{key}.unmapped", ("boxes", "cylinders"))
    unmapped = _shapes(un, f"{key}.unmapped.", "unmapped_")
    if len(mapped) + len(unmapped) > MAX_MAP_OBSTACLES:
        raise InputError(f"{key}.boxes", f"{len(mapped) + len(unmapped)} shapes",
                         f"at most {MAX_MAP_OBSTACLES} boxes and cylinders in all")
    road = None
    if "road" in table:
        # A roundabout's road is made of its island and curbs: they join the map's shapes.
        road = _road(table["road"], f"{key}.road")
        mapped = [*road.roundabout.obstacles(), *mapped]
    x0, y0, x1, y1 = bounds
    if road is not None:
        start = tuple(float(v) for v in road.roundabout.default_start(road.entry))
        goal = tuple(float(v) for v in road.roundabout.default_goal(road.exit))
    else:
        # 1 m in from the west and east walls, halfway up: a default a map may override
        start = (x0 + min(1.0, (x1 - x0) / 4), (y0 + y1) / 2)
        goal = (x1 - min(1.0, (x1 - x0) / 4), (y0 + y1) / 2)
    if "start" in table:
        start = _point(table["start"], f"{key}.start")
    if "goal" in table:
        goal = _point(table["goal"], f"{key}.goal")
    m = Map(name=name, bounds=bounds, resolution=float(res), obstacles=tuple(mapped),
            unmapped=tuple(unmapped), start=start, goal=goal, walls=walls, road=road)
    check_endpoints(m, m.start, m.goal, f"{key}.start", f"{key}.goal")
    return m


def _road(value: Any, key: str) -> RoadRules:
    t = _table(value, key, ROAD_KEYS)
    if t.get("kind", "roundabout") != "roundabout":
        raise InputError(f"{key}.kind", t.get("kind"), "'roundabout'")
    side = t.get("side", "right")
    if side not in ("right", "left"):
        raise InputError(f"{key}.side", side, "'right' or 'left'")
    lane = t.get("lane", "inner")
    if lane not in ("inner", "outer"):
        raise InputError(f"{key}.lane", lane, "'inner' or 'outer'")
    arms = []
    for k in ("entry", "exit"):
        arm = t.get(k, "south" if k == "entry" else "north")
        if arm not in ARM_NAMES:
            raise InputError(f"{key}.{k}", arm, ", ".join(ARM_NAMES))
        arms.append(arm)
    return RoadRules(Roundabout(side=side), lane=lane, entry=arms[0], exit=arms[1])


def check_endpoints(m: Map, start: Sequence[float], goal: Sequence[float],
                    start_key: str = "start", goal_key: str = "goal") -> None:
    """InputError unless start and goal lie inside the bounds, outside every physical shape,
    and in one free region of the planner's map that the robot fits through (no mapped
    obstacles closing either off)."""
    x0, y0, x1, y1 = m.bounds
    for key, p in ((start_key, start), (goal_key, goal)):
        px, py = float(p[0]), float(p[1])
        shown = [round(px, 3), round(py, 3)]
        if not (x0 < px < x1 and y0 < py < y1):
            raise InputError(key, shown, f"a point inside the bounds {list(m.bounds)}")
        inside = [o.name for o in m.physical() if o.distance(np.array([[px, py]]))[0] <= 0.0]
        if inside:
            raise InputError(key, shown, f"a point outside every obstacle (this one is inside "
                                         f"{inside[0]})")
        if m.grid.is_occupied([px, py])[0]:
            what = "off the road" if m.road is not None else "on an occupied cell of the map"
            raise InputError(key, shown, f"a free point of the map (this one is {what})")
    free = m.grid.distance_map - m.resolution >= _ROBOT_HALF_WIDTH
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))
    (sx, sy), (gx, gy) = m.grid.world_to_cell(np.array([start, goal], dtype=float))
    ls, lg = labels[sy, sx], labels[gy, gx]
    if ls == 0 or lg == 0 or ls != lg:
        key, p = (start_key, start) if ls == 0 else (goal_key, goal)
        raise InputError(key, [round(float(v), 3) for v in p],
                         f"a point the robot ({_ROBOT_HALF_WIDTH:g} m half-width) can reach from "
                         f"the {'goal' if key == start_key else 'start'}: the map's obstacles "
                         "close it off (they overlap round it or leave no gap it fits through)")


# --------------------------------------------------------------------------------------------
# The built-in maps


def roundabout_map(side: str = "right", lane: str = "inner", entry: str = "south",
                   exit: str = "north", resolution: float = 0.1) -> Map:
    """The paper's roundabout as a map: its island and curbs as shapes, its lanes, circulation and
    road surface as the road-rules layer, bounded as its grid always was (1 m beyond the curbs
    at the arms' open ends), open at the arms' ends (no walls)."""
    env = Roundabout(side=side)
    entry = ARM_NAMES[env.arm_index(entry, "entry_arm")]
    exit = ARM_NAMES[env.arm_index(exit, "exit_arm")]
    if lane not in ("inner", "outer"):
        raise InputError("lane", lane, "'inner' or 'outer'")
    half = env.arm_end + env.curb_thickness + 1.0
    n = math.ceil(2 * half / resolution)
    h = n * resolution / 2
    road = RoadRules(env, lane=lane, entry=entry, exit=exit)
    start = tuple(float(v) for v in env.default_start(entry))
    goal = tuple(float(v) for v in env.default_goal(exit))
    return Map(name="roundabout", bounds=(-h, -h, h, h), resolution=resolution,
               obstacles=tuple(env.obstacles()), start=start, goal=goal, walls=False, road=road)


FACTORY_TOML = Path(__file__).with_name("factory.toml")


def builtin_map(name: str, **options: Any) -> Map:
    """A built-in map by name (BUILTIN_MAPS)."""
    if name == "roundabout":
        return roundabout_map(**options)
    if name == "factory":
        import tomllib

        table = tomllib.loads(FACTORY_TOML.read_text())["environment"]
        return map_from_table(table, "factory", name="factory")
    raise InputError("map", name, f"one of {', '.join(BUILTIN_MAPS)}, or a .toml file")


def load_map(what: str, key: str = "MAP") -> Map:
    """`roundabout`, `factory`, or FILE.toml whose [environment] table is a map (name = "map",
    or a built-in map's name)."""
    if what in BUILTIN_MAPS:
        return builtin_map(what)
    if not what.lower().endswith(".toml"):
        raise InputError(key, what, f"{', '.join(BUILTIN_MAPS)} or a .toml file")
    import tomllib

    path = Path(what)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(key, what, "an existing .toml file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(key, what, f"a readable .toml file ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(key, what, f"valid TOML ({e})") from None
    table = doc.get("environment")
    if not isinstance(table, Mapping):
        raise InputError(f"{what}: environment", table,
                         'an [environment] table with name = "map" (or a built-in map\'s name)')
    m = map_from_environment(table)
    return replace(m, name=path.stem) if m.name == "map" else m


def map_from_environment(table: Mapping[str, Any]) -> Map:
    """The Map an [environment] table names: a built-in by name, or name = "map"."""
    name = table.get("name", "map")
    if name in BUILTIN_MAPS:
        extra = [k for k in table if k != "name"]
        if extra:
            raise InputError(f"environment.{extra[0]}", table[extra[0]],
                             f"no keys beside name for the built-in map {name!r} (copy it into "
                             'a name = "map" table to change it)')
        return builtin_map(name)
    if name != "map":
        raise InputError("environment.name", name, f"map, {', '.join(BUILTIN_MAPS)}")
    return map_from_table({k: v for k, v in table.items() if k != "name"}, "environment")
