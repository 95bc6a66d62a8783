"""The laser range finder of a run: a fan of rays in the chassis' plane, read at `rate` Hz.

On MuJoCo the fan is real: one `rangefinder` sensor per ray, on a site of the chassis whose
z-axis is the ray (MuJoCo casts a rangefinder along its site's z-axis, from the site, and reads
-1 where it hits nothing; geoms of the site's own body are excluded). The sites stand above every
geom of the robot (wheels and chassis top), so a ray never meets the robot. The fan lives in a
twin of the plant's model (the same robot and scene, plus the sites and sensors): the plant's
model, hence its physics, is the same with the laser as without, and the rangefinders cost
nothing between scans. At a scan the plant's configuration is copied into the twin and MuJoCo
evaluates its kinematics and position-stage sensors there.

On the analytic plant the same rays are cast exactly against the environment's shapes (discs and
yawed rectangles standing on the floor, those taller than the laser's height) from the ideal
model's pose: the readings MuJoCo gives, to its ray-casting rounding.

A scan at step k is of the state step k starts from (time k dt); the loop asks for it before
step k (wmr_mj/loop.py, `on_scan`). Either fan reads a scan with one call of its kernel
(wmr_mj/laser_kernel.py, compiled where the compiled loop is available) into a row of its table;
Scans are made from the rows when asked for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wmr_mj.errors import InputError, is_number

LASER_DEFAULTS: dict[str, Any] = {"rays": 31, "fov": 3.14, "range": 8.0, "rate": 10.0}
MAX_RAYS = 361
MAX_RANGE = 100.0  # m
# The fan stands this far above the highest part of the robot (its wheels' tops).
_CLEARANCE_Z = 0.05
_SITE = "laser_{:03d}"


@dataclass(frozen=True)
class LaserSpec:
    """A resolved `sensors.laser` table: `rays` over `fov` rad centred ahead, out to `range` m,
    a scan every `period` control steps."""

    rays: int
    fov: float
    range: float
    rate: float
    period: int

    @property
    def offsets(self) -> np.ndarray:
        """Ray angles from the heading (rad), left positive, symmetric about straight ahead."""
        if self.rays == 1:
            return np.zeros(1)
        return np.linspace(-self.fov / 2, self.fov / 2, self.rays)


def laser_spec(sensors: dict[str, Any], dt: float) -> LaserSpec | None:
    """The laser a scenario's `sensors.laser` table describes; None where it is off (absent or
    empty). Bad keys and values are InputErrors."""
    table = sensors.get("laser") or {}
    if not isinstance(table, dict):
        raise InputError("sensors.laser", table, "a table such as { rays = 31, fov = 3.14, "
                         "range = 8.0, rate = 10 } (empty or absent: no laser)")
    if not table:
        return None
    for k, v in table.items():
        if k not in LASER_DEFAULTS:
            raise InputError(f"sensors.laser.{k}", v, f"a key among {sorted(LASER_DEFAULTS)}")
    t = {**LASER_DEFAULTS, **table}
    rays = t["rays"]
    if not (is_number(rays) and float(rays).is_integer() and 1 <= rays <= MAX_RAYS):
        raise InputError("sensors.laser.rays", rays, f"an integer 1 ... {MAX_RAYS}")
    fov = t["fov"]
    if not (is_number(fov) and 0 < fov <= 2 * math.pi):
        raise InputError("sensors.laser.fov", fov, "a field of view in rad, 0 < fov <= 2 pi")
    rng = t["range"]
    if not (is_number(rng) and 0 < rng <= MAX_RANGE):
        raise InputError("sensors.laser.range", rng, f"metres, 0 < range <= {MAX_RANGE:g}")
    rate = t["rate"]
    if not (is_number(rate) and 0 < rate <= 1.0 / dt):
        raise InputError("sensors.laser.rate", rate,
                         f"Hz, 0 < rate <= 1/dt = {1.0 / dt:g} (one scan a control step)")
    steps = 1.0 / (float(rate) * dt)
    if abs(steps - round(steps)) > 1e-9 * steps:
        raise InputError("sensors.laser.rate", rate, f"a rate whose period is a whole number of "
                         f"control steps of dt={dt:g} s (1/(rate dt) = {steps:.6g})")
    return LaserSpec(int(rays), float(fov), float(rng), float(rate), int(round(steps)))


def resolved_table(spec: LaserSpec | None) -> dict[str, Any]:
    """The table a resolved scenario records: every key where the laser is on, none if off."""
    if spec is None:
        return {}
    return {"rays": spec.rays, "fov": spec.fov, "range": spec.range, "rate": spec.rate}


def mount_height(params: Any) -> float:
    """Height of the fan above A (the chassis frame, at axle height): above the wheels' tops
    and the chassis' top face."""
    return max(float(params.r), float(params.chassis_thickness) / 2) + _CLEARANCE_Z


def mount(params: Any) -> tuple[float, float]:
    """(x ahead of A, z above A) of the fan's origin on the chassis: above P."""
    return float(params.d), mount_height(params)


class Scan:
    """One scan: at step `k` (time `t`), from `origin` (x, y) along the unit directions `dirs`
    (m, 2), the readings `raw` (m; negative where nothing was hit) and which rays hit (`hit`).
    What the recordings draw (`dist`, `ends`, `angles`) is derived when asked for: a run reads
    its scans' hits only."""

    __slots__ = ("k", "t", "origin", "dirs", "raw", "hit", "range")

    def __init__(self, k: int, t: float, origin: np.ndarray, dirs: np.ndarray,
                 raw: np.ndarray, hit: np.ndarray, rng: float) -> None:
        self.k, self.t, self.origin, self.dirs = k, t, origin, dirs
        self.raw, self.hit, self.range = raw, hit, rng

    @property
    def dist(self) -> np.ndarray:
        """Range of every ray (m): its hit's distance, or the laser's range."""
        return np.where(self.hit, self.raw, self.range)

    @property
    def angles(self) -> np.ndarray:
        """World direction of each ray (rad)."""
        return np.arctan2(self.dirs[:, 1], self.dirs[:, 0])

    def points(self) -> np.ndarray:
        """The end of every ray (m, 2): its hit, or the point at the range."""
        return self.origin + self.dist[:, None] * self.dirs

    def ends(self) -> np.ndarray:
        return self.points()

    def hits(self) -> np.ndarray:
        """The points where a ray met something (h, 2)."""
        h = self.hit
        return self.origin + self.raw[h, None] * self.dirs[h]


# --------------------------------------------------------------------------------------------
# MuJoCo: the fan of rangefinders


def add_to_spec(spec: Any, laser: LaserSpec, params: Any) -> None:
    """Mount the fan on the chassis of a spec loaded from wmr.xml: a site per ray, its z-axis
    along the ray, and a rangefinder on it reading the distance."""
    import mujoco

    chassis = spec.body("chassis")
    x, z = mount(params)
    to_x = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])  # z onto x
    for i, a in enumerate(laser.offsets):
        turn = np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, turn, to_x)
        chassis.add_site(name=_SITE.format(i), pos=[x, 0.0, z], quat=list(quat),
                         size=[0.01, 0.0, 0.0], rgba=[1.0, 0.1, 0.1, 0.0], group=4)
        sensor = spec.add_sensor(name=_SITE.format(i), type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                                 objtype=mujoco.mjtObj.mjOBJ_SITE, objname=_SITE.format(i))
        sensor.intprm[0] = 1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST)
        sensor.cutoff = laser.range


class _Table:
    """The scans of one fan, kept as rows of one table (origin, readings, directions:
    wmr_mj/laser_kernel.py) and made Scans when asked for. A scan is read by a kernel, compiled
    with its arguments held where the compiled loop is available (wmr_mj/compiled_loop.py,
    compile_laser), run as Python elsewhere."""

    laser: LaserSpec
    dt: float

    def _start(self, scans: int) -> None:
        from wmr_mj.laser_kernel import WATCH_NONE

        self._rows = np.empty((max(1, int(scans)), 2 + 3 * self.laser.rays))
        self._ks: list[int] = []
        self._watch: tuple[int, np.ndarray, np.ndarray, float] = (
            WATCH_NONE, np.zeros((1, 1), dtype=bool), np.zeros(2), 1.0)
        self.watching = False
        self._bind()

    def _kernel(self) -> tuple[Any, tuple, tuple]:
        """(the kernel, its arguments between i and the table for compiled code, the same for
        Python)."""
        raise NotImplementedError

    def watch(self, far: np.ndarray | None, corner: np.ndarray | None = None,
              per_cell: float = 1.0) -> None:
        """What `cast` looks for in each scan: a hit in a cell where `far` (a boolean grid,
        row y, column x, its cell (0, 0) at `corner`, `per_cell` cells a metre) is True; with
        `far` None, any hit."""
        from wmr_mj.laser_kernel import WATCH_ANY, WATCH_GRID

        self.watching = True
        if far is None:
            self._watch = (WATCH_ANY, np.zeros((1, 1), dtype=bool), np.zeros(2), 1.0)
        else:
            self._watch = (WATCH_GRID, np.ascontiguousarray(far, dtype=bool),
                           np.asarray(corner, dtype=float), float(per_cell))
        self._bind()

    def _bind(self) -> None:
        from wmr_mj.compiled_loop import compile_laser

        kernel, fast, slow = self._kernel()
        tail = (self.laser.range, self._rows, *self._watch)
        call = compile_laser(kernel, (*fast, *tail))
        self.compiled = call is not None
        if call is None:
            def call(i: int, args: tuple = (*slow, *tail)) -> int:
                return kernel(i, *args)
        self._cast = call

    def cast(self, k: int) -> bool:
        """Read the scan before step k into the next row; whether a hit in it is one `watch`
        asks for."""
        i = len(self._ks)
        if i == len(self._rows):
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
            self._bind()
        self._ks.append(k)
        return self._cast(i) != 0

    def scan(self, i: int) -> Scan:
        """Scan i (the i-th cast) as a Scan (its arrays views of the table's row)."""
        row, n, k = self._rows[i], self.laser.rays, self._ks[i]
        raw = row[2:2 + n]
        rng = self.laser.range
        return Scan(k, k * self.dt, row[:2], row[2 + n:].reshape(n, 2), raw,
                    (raw >= 0.0) & (raw < rng), rng)

    def __len__(self) -> int:
        return len(self._ks)

    def scans(self) -> list[Scan]:
        """Every scan cast so far, in order."""
        return [self.scan(i) for i in range(len(self._ks))]


class MujocoLaser(_Table):
    """The fan of a MujocoPlant, on its twin model (module doc)."""

    def __init__(self, plant: Any, laser: LaserSpec, decorate: Any, scans: int = 64) -> None:
        import mujoco

        from wmr_mj.model import build_model

        self.laser, self.plant = laser, plant
        m = build_model(plant.params, timestep=plant.dt, decorate=decorate)
        if m.nq != plant.model.nq:
            raise RuntimeError("the laser's twin model has another configuration space")
        self.m, self.d = m, mujoco.MjData(m)
        a0 = int(m.sensor_adr[m.sensor(_SITE.format(0)).id])
        # Consecutive: the sensors and sites were added in one go, in ray order.
        self._site0 = int(m.site(_SITE.format(0)).id)
        self._raw = self.d.sensordata[a0:a0 + laser.rays]
        self.dt = float(plant.dt)
        self._start(scans)

    def _kernel(self) -> tuple[Any, tuple, tuple]:
        from wmr_mj.laser_kernel import cast

        m, d = self.m, self.d
        rest = (self.plant.data.qpos, d.qpos, self._raw, d.site_xpos, d.site_xmat, self._site0)
        return cast, (m._address, d._address, *rest), (m, d, *rest)

    def read(self, k: int) -> Scan:
        """The scan of the plant's present configuration (before step k)."""
        self.cast(k)
        return self.scan(len(self._ks) - 1)


# --------------------------------------------------------------------------------------------
# The analytic plant: the same rays, cast exactly on the shapes


def shapes_of(environment: Any) -> list[Any]:
    """The physical shapes of an environment (a map's `physical()`, a roundabout's
    `obstacles()`), as discs and yawed rectangles with heights."""
    if environment is None:
        return []
    for name in ("physical", "obstacles"):
        f = getattr(environment, name, None)
        if callable(f):
            return list(f())
    inner = getattr(environment, "roundabout", None) or getattr(environment, "map", None)
    return shapes_of(inner) if inner is not None else []


class ShapeCaster:
    """Exact ray casting in the plane against shapes standing taller than the laser."""

    def __init__(self, shapes: Sequence[Any], height: float) -> None:
        tall = [s for s in shapes if float(s.height) > height]
        cyl = [s for s in tall if hasattr(s, "radius")]
        box = [s for s in tall if hasattr(s, "half_size")]
        self.cc = np.array([s.center for s in cyl], float).reshape(-1, 2)
        self.cr = np.array([s.radius for s in cyl], float)
        self.bc = np.array([s.center for s in box], float).reshape(-1, 2)
        self.bh = np.array([s.half_size for s in box], float).reshape(-1, 2)
        yaw = np.array([s.yaw for s in box], float)
        self.bcos, self.bsin = np.cos(yaw), np.sin(yaw)

    def cast(self, origin: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
        """Distance along each ray to the first shape it meets, inf where none within range."""
        ux, uy = np.cos(angles)[:, None], np.sin(angles)[:, None]
        best = np.full(len(angles), np.inf)
        if len(self.cr):
            # |o + t u - c|^2 = R^2: t^2 + 2 b t + q = 0, the smaller root ahead of the origin.
            ox, oy = origin[0] - self.cc[:, 0], origin[1] - self.cc[:, 1]
            b = ux * ox + uy * oy
            q = ox * ox + oy * oy - self.cr * self.cr
            disc = b * b - q
            with np.errstate(invalid="ignore"):
                root = np.sqrt(disc)
            t0, t1 = -b - root, -b + root
            t = np.where(t0 >= 0, t0, t1)
            t = np.where((disc >= 0) & (t >= 0), t, np.inf)
            best = np.minimum(best, t.min(axis=1))
        if len(self.bh):
            # Slabs in each box's own frame.
            dx, dy = origin[0] - self.bc[:, 0], origin[1] - self.bc[:, 1]
            c, s = self.bcos, self.bsin
            px, py = c * dx + s * dy, -s * dx + c * dy
            vx, vy = c * ux + s * uy, -s * ux + c * uy
            with np.errstate(divide="ignore", invalid="ignore"):
                ax = (-self.bh[:, 0] - px) / vx, (self.bh[:, 0] - px) / vx
                ay = (-self.bh[:, 1] - py) / vy, (self.bh[:, 1] - py) / vy
            # A ray parallel to a slab: inside it for all t, or never.
            inx = np.abs(px) <= self.bh[:, 0]
            iny = np.abs(py) <= self.bh[:, 1]
            lo_x = np.where(vx == 0, np.where(inx, -np.inf, np.inf), np.minimum(*ax))
            hi_x = np.where(vx == 0, np.where(inx, np.inf, -np.inf), np.maximum(*ax))
            lo_y = np.where(vy == 0, np.where(iny, -np.inf, np.inf), np.minimum(*ay))
            hi_y = np.where(vy == 0, np.where(iny, np.inf, -np.inf), np.maximum(*ay))
            lo, hi = np.maximum(lo_x, lo_y), np.minimum(hi_x, hi_y)
            t = np.where(lo >= 0, lo, hi)
            t = np.where((hi >= lo) & (t >= 0), t, np.inf)
            best = np.minimum(best, t.min(axis=1))
        return np.where(best <= max_range, best, np.inf)


class AnalyticLaser(_Table):
    """The fan on the ideal model: rays from A's pose (set by `aim`), cast exactly on the
    environment's shapes: compiled, ShapeCaster's operations ray by ray (wmr_mj/laser_kernel.py,
    cast_shapes); where the compiled loop is unavailable, ShapeCaster itself (numpy's, faster
    than the kernel as Python), which gives the same readings (tests/test_laser.py) and asks to
    look at every scan with a hit."""

    def __init__(self, laser: LaserSpec, params: Any, environment: Any, dt: float,
                 scans: int = 64) -> None:
        self.laser, self.dt = laser, float(dt)
        self.ahead, z = mount(params)
        self.caster = ShapeCaster(shapes_of(environment), float(params.r) + z)
        self.offsets = laser.offsets
        self._pose = np.zeros(3)
        self._start(scans)

    def _kernel(self) -> tuple[Any, tuple, tuple]:
        from wmr_mj.laser_kernel import cast_shapes

        c = self.caster
        args = (self._pose, self.ahead, np.ascontiguousarray(self.offsets, dtype=float), c.cc,
                c.cr, c.bc, c.bh, c.bcos, c.bsin)
        return cast_shapes, args, args

    def _bind(self) -> None:
        super()._bind()
        if not self.compiled:
            self._cast = self._numpy_cast

    def _numpy_cast(self, i: int) -> int:
        p, n, rng = self._pose, self.laser.rays, self.laser.range
        x, y, phi = float(p[0]), float(p[1]), float(p[2])
        origin = np.array([x + self.ahead * math.cos(phi), y + self.ahead * math.sin(phi)])
        angles = phi + self.offsets
        d = self.caster.cast(origin, angles, rng)
        hit = d < rng
        row = self._rows[i]
        row[:2] = origin
        row[2:2 + n] = np.where(hit, d, -1.0)
        dirs = row[2 + n:].reshape(n, 2)
        dirs[:, 0], dirs[:, 1] = np.cos(angles), np.sin(angles)
        return int(self.watching and bool(hit.any()))

    def aim(self, x: float, y: float, phi: float) -> None:
        """A's pose for the next cast."""
        p = self._pose
        p[0], p[1], p[2] = x, y, phi

    def read(self, k: int, x: float, y: float, phi: float) -> Scan:
        """The scan from A's pose (x, y, phi) before step k."""
        self.aim(x, y, phi)
        self.cast(k)
        return self.scan(len(self._ks) - 1)
