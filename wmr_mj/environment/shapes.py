"""The shapes environments are made of, and the occupancy grid the planner reads.

`Cylinder` and `Box` stand on the floor; each gives its exact distance in the plane, `distances`
the least over many. `Grid` is an occupancy grid with its distance transform and a safe clearance
bound. A map (wmr_mj/environment/maps.py) and the roundabout are lists of these shapes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import ndimage

from wmr_mj.errors import InputError

# Points per chunk in `distance`: bounds the (points × primitives) temporaries to a few MB.
_CHUNK = 4096
# Side of the square cells whose Z order `distances` takes the points in (m): well under a
# robot's size, so that a chunk of points is compact and few shapes are near it.
_CELL = 0.25


def _as_points(points: np.ndarray | Sequence[float]) -> np.ndarray:
    """Coerce to a float array of shape (n, 2); a single point (2,) becomes (1, 2)."""
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p.reshape(1, -1)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError("points", p.shape, "an array of shape (n, 2) of x, y in metres")
    return p


# --------------------------------------------------------------------------------------------
# Primitive shapes


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on the floor (the central island)."""

    name: str
    center: tuple[float, float]
    radius: float
    height: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance in the plane from each point (n, 2) to the disc; 0 inside."""
        d = np.hypot(points[:, 0] - self.center[0], points[:, 1] - self.center[1])
        return np.maximum(d - self.radius, 0.0)


@dataclass(frozen=True)
class Box:
    """A box standing on the floor, yawed by `yaw` about +z (curbs, barriers).

    `half_size` is (half-length along the box's own x axis, half-width along its y axis).
    """

    name: str
    center: tuple[float, float]
    half_size: tuple[float, float]
    yaw: float
    height: float

    def corners(self) -> np.ndarray:
        """The footprint's four corners (4, 2), counter-clockwise (for plots)."""
        hx, hy = self.half_size
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance in the plane from each point (n, 2) to the rectangle; 0 inside."""
        return _box_distance(points, np.array([self.center]), np.array([self.half_size]),
                             np.array([self.yaw]))[:, 0]


Obstacle = Cylinder | Box


def _box_distance(points: np.ndarray, centers: np.ndarray, half: np.ndarray,
                  yaw: np.ndarray, cos_sin: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> np.ndarray:
    """Distances (n, m) from n points to m yawed rectangles, exact (0 inside); `cos_sin`, the
    yaws' cosines and sines where the caller has them."""
    dx = points[:, None, 0] - centers[None, :, 0]
    dy = points[:, None, 1] - centers[None, :, 1]
    cy, sy = cos_sin if cos_sin is not None else (np.cos(yaw), np.sin(yaw))
    c, s = cy[None, :], sy[None, :]
    # Rotate into each box's frame, then the distance to an axis-aligned box is the norm of the
    # per-axis excess beyond the half-size.
    qx = np.abs(c * dx + s * dy) - half[None, :, 0]
    qy = np.abs(-s * dx + c * dy) - half[None, :, 1]
    return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))


# --------------------------------------------------------------------------------------------
# The occupancy grid


@dataclass(frozen=True)
class Grid:
    """A 2-D occupancy grid: `occupied[iy, ix]` is True where the robot may not be.

    `origin` is the world position (x, y) of the lower-left corner of cell [0, 0]; cell (ix, iy)
    covers [x0 + ix·res, x0 + (ix+1)·res) × [y0 + iy·res, y0 + (iy+1)·res). Points off the map count
    as occupied.
    """

    origin: tuple[float, float]
    resolution: float
    occupied: np.ndarray = field(repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx), the shape of `occupied`."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the map, as matplotlib's imshow wants it."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return (x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution)

    def world_to_cell(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """Integer cells (n, 2) as columns (ix, iy) of world points (n, 2); may be off the map."""
        p = _as_points(points)
        return np.floor((p - np.asarray(self.origin)) / self.resolution).astype(np.int64)

    def cell_to_world(self, cells: np.ndarray) -> np.ndarray:
        """World positions (n, 2) of the centres of cells (n, 2) given as (ix, iy)."""
        c = np.asarray(cells, dtype=float).reshape(-1, 2)
        return np.asarray(self.origin) + (c + 0.5) * self.resolution

    def in_map(self, cells: np.ndarray) -> np.ndarray:
        """True for cells (n, 2) that lie on the map."""
        ny, nx = self.shape
        return (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)

    def is_occupied(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """Occupancy (n,) of the cells holding world points (n, 2); off the map is occupied."""
        cells = self.world_to_cell(points)
        inside = self.in_map(cells)
        out = np.ones(len(cells), dtype=bool)
        out[inside] = self.occupied[cells[inside, 1], cells[inside, 0]]
        return out

    @cached_property
    def walled(self) -> np.ndarray:
        """`occupied` with a border of occupied cells all round: cell (ix, iy) at [iy + 1,
        ix + 1], and any cell off the map, clipped onto the border, occupied."""
        return np.pad(self.occupied, 1, constant_values=True)

    @cached_property
    def distance_map(self) -> np.ndarray:
        """Metres from each cell centre to the nearest occupied cell centre (0 on occupied cells).

        The Euclidean distance transform (scipy.ndimage) of the free cells. The map's border is
        treated as occupied, like everything off the map.
        """
        free = np.pad(~self.occupied, 1, constant_values=False)
        return ndimage.distance_transform_edt(free)[1:-1, 1:-1] * self.resolution

    def clearance(self, points: np.ndarray | Sequence[float]) -> np.ndarray:
        """A lower bound (n,) on each point's distance to occupied space, in metres.

        The distance map is measured between cell centres; the true boundary lies between a free
        and an occupied centre and the point anywhere in its cell, so one cell is subtracted to
        keep the bound on the safe side. Off the map the clearance is 0.
        """
        cells = self.world_to_cell(points)
        inside = self.in_map(cells)
        out = np.zeros(len(cells))
        out[inside] = self.distance_map[cells[inside, 1], cells[inside, 0]] - self.resolution
        return np.maximum(out, 0.0)


def distances(obstacles: Sequence[Obstacle], points: np.ndarray | Sequence[float]) -> np.ndarray:
    """Euclidean distance (n,) in the plane from each point to the nearest of `obstacles`
    (0 inside one; infinity when there is none). Exact for discs and yawed rectangles.

    The points go in chunks that are compact (in the Z order of small square cells), and a
    chunk leaves out every shape farther from all its points than some other shape's centre
    is: such a shape cannot be the nearest, so the minimum is the same to the bit (with every
    shape, a map's many cost seconds per run's chassis outline)."""
    p = _as_points(points)
    out = np.full(len(p), np.inf)
    shapes = _Shapes(obstacles)
    if not len(p) or not shapes.count:
        return out
    cell = np.minimum(np.floor((p - p.min(axis=0)) / _CELL), 2**31 - 1).astype(np.uint64)
    order = np.argsort(_interleave(cell[:, 0]) | (_interleave(cell[:, 1]) << np.uint64(1)),
                       kind="stable")
    for i in range(0, len(p), _CHUNK):
        idx = order[i:i + _CHUNK]
        out[idx] = shapes.nearest(p[idx])
    return out


def _interleave(v: np.ndarray) -> np.ndarray:
    """The bits of 32-bit unsigned integers spread to the even bits of 64 (a Morton code's half:
    cells close in the plane are close in the order)."""
    v = v.astype(np.uint64)
    for shift, mask in ((16, 0x0000FFFF0000FFFF), (8, 0x00FF00FF00FF00FF),
                        (4, 0x0F0F0F0F0F0F0F0F), (2, 0x3333333333333333),
                        (1, 0x5555555555555555)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


class _Shapes:
    """Discs and yawed rectangles as arrays, each within a bounding circle centred inside it."""

    def __init__(self, obstacles: Sequence[Obstacle]) -> None:
        cyl = [o for o in obstacles if isinstance(o, Cylinder)]
        boxes = [o for o in obstacles if isinstance(o, Box)]
        self.cc = np.array([c.center for c in cyl], dtype=float).reshape(-1, 2)
        self.rr = np.array([c.radius for c in cyl], dtype=float)
        self.centers = np.array([b.center for b in boxes], dtype=float).reshape(-1, 2)
        self.half = np.array([b.half_size for b in boxes], dtype=float).reshape(-1, 2)
        self.yaw = np.array([b.yaw for b in boxes], dtype=float)
        self.cos, self.sin = np.cos(self.yaw), np.sin(self.yaw)
        self.mid = np.concatenate([self.cc, self.centers])
        self.radius = np.concatenate([self.rr, np.hypot(self.half[:, 0], self.half[:, 1])])
        self.n_cyl = len(cyl)
        self.count = len(cyl) + len(boxes)

    def nearest(self, chunk: np.ndarray) -> np.ndarray:
        """Distance (n,) from each point of a compact chunk to the nearest shape."""
        lo, hi = chunk.min(axis=0), chunk.max(axis=0)
        gap = np.maximum(np.maximum(lo - self.mid, self.mid - hi), 0.0)
        span = np.maximum(np.abs(self.mid - lo), np.abs(self.mid - hi))
        closest = np.hypot(gap[:, 0], gap[:, 1]) - self.radius  # no point is closer than this
        bound = np.hypot(span[:, 0], span[:, 1]).min()  # nor farther than this from some shape
        keep = closest <= bound + 1e-9 * (1.0 + bound)  # the slack: rounding never drops one
        kc, kb = np.flatnonzero(keep[:self.n_cyl]), np.flatnonzero(keep[self.n_cyl:])
        best = np.full(len(chunk), np.inf)
        if kc.size:
            d = np.hypot(chunk[:, None, 0] - self.cc[None, kc, 0],
                         chunk[:, None, 1] - self.cc[None, kc, 1])
            np.minimum(best, np.maximum(d - self.rr[None, kc], 0.0).min(axis=1), out=best)
        if kb.size:
            d = _box_distance(chunk, self.centers[kb], self.half[kb], self.yaw[kb],
                              (self.cos[kb], self.sin[kb]))
            np.minimum(best, d.min(axis=1), out=best)
        return best
