"""The laser's scan as a kernel, one for each plant: plain Python that wmr_mj/kernels.py
compiles (MuJoCo's C functions called directly, the arguments unboxed once) and that runs as it
is where the compiled loop is unavailable. Same operations: the same readings either way.

One call reads scan `i` of a run into row i of its table (wmr_mj/laser.py: the fan's origin, its
readings, its rays' directions) and says whether the re-planner has to look at it
(wmr_mj/replan.py): a hit that may lie off every shape the planner knows. Most scans show only
the known shapes; for them a run stays in compiled code but for the chunk boundary.
"""

from __future__ import annotations

import math

import mujoco

from wmr_mj.jitable import jitable

# What `watch` asks of the hits: nothing (no re-planner), whether any lies in a grid cell far
# from every known shape (the re-planner's own first test), whether there is any at all (a
# re-planner without a grid).
WATCH_NONE, WATCH_GRID, WATCH_ANY = 0, 1, 2


def cast(i, m, d, src, dst, raw, xpos, xmat, site0, rng, rows, watch, far, corner, per_cell):
    """Scan i into rows[i]: the plant's configuration `src` copied into the twin's `dst`, its
    kinematics and position-stage sensors (the rangefinders `raw`), then rows[i] = (origin x,
    y, the readings, the rays' (x, y) directions), the origin and directions those of the
    sites from `site0` on (`xpos`, `xmat` flat 3x3: a site's z-axis is its ray). Returns 1 where
    `watch` finds a hit to look at, else 0."""
    for j in range(src.shape[0]):
        dst[j] = src[j]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_sensorPos(m, d)
    n = raw.shape[0]
    row = rows[i]
    ox = xpos[site0, 0]
    oy = xpos[site0, 1]
    row[0] = ox
    row[1] = oy
    look = 0
    for r in range(n):
        v = raw[r]
        ux = xmat[site0 + r, 2]
        uy = xmat[site0 + r, 5]
        row[2 + r] = v
        row[2 + n + 2 * r] = ux
        row[3 + n + 2 * r] = uy
        # -1: nothing on the ray; the cutoff clamps a farther hit to the range.
        if watch != WATCH_NONE and v >= 0.0 and v < rng and look == 0:
            look = _look(watch, ox, oy, v, ux, uy, far, corner, per_cell)
    return look


@jitable
def _look(watch, ox, oy, v, ux, uy, far, corner, per_cell):
    """1 where `watch` asks to look at the hit at v along (ux, uy) from (ox, oy), else 0."""
    if watch == WATCH_ANY:
        return 1
    # The hit's cell as Replanner.new_hits finds it (the same operations), clipped onto the
    # padded grid's border (never far) when off the map.
    cx = int((ox + v * ux - corner[0]) * per_cell)
    cy = int((oy + v * uy - corner[1]) * per_cell)
    cx = min(max(cx, 0), far.shape[1] - 1)
    cy = min(max(cy, 0), far.shape[0] - 1)
    return 1 if far[cy, cx] else 0


@jitable
def _slab(p, v, h):
    """(entry, exit) parameters of a ray at p with speed v along one axis through the slab
    |x| <= h; a ray parallel to it is inside it for all t, or never."""
    if v == 0:
        inside = abs(p) <= h
        return (-math.inf, math.inf) if inside else (math.inf, -math.inf)
    a0 = (-h - p) / v
    a1 = (h - p) / v
    return min(a0, a1), max(a0, a1)


def cast_shapes(i, pose, ahead, offsets, cc, cr, bc, bh, bcos, bsin, rng, rows, watch, far,
                corner, per_cell):
    """The analytic plant's scan i into rows[i] (the same layout as `cast`'s): from A's pose
    (x, y, phi) = pose[0:3], the fan `ahead` of A, rays at phi + offsets cast exactly on discs
    (centres cc, radii cr) and yawed rectangles (centres bc, half sizes bh, yaw cosines bcos and
    sines bsin), readings -1 where nothing lies within `rng`. laser.ShapeCaster's operations, ray
    by ray. Returns 1 where `watch` finds a hit to look at, else 0."""
    x = pose[0]
    y = pose[1]
    phi = pose[2]
    ox = x + ahead * math.cos(phi)
    oy = y + ahead * math.sin(phi)
    n = offsets.shape[0]
    row = rows[i]
    row[0] = ox
    row[1] = oy
    look = 0
    for r in range(n):
        a = phi + offsets[r]
        ux = math.cos(a)
        uy = math.sin(a)
        best = math.inf
        for j in range(cr.shape[0]):
            # |o + t u - c|^2 = R^2: t^2 + 2 b t + q = 0, the smaller root ahead of the origin.
            px = ox - cc[j, 0]
            py = oy - cc[j, 1]
            b = ux * px + uy * py
            q = px * px + py * py - cr[j] * cr[j]
            disc = b * b - q
            if disc >= 0:
                root = math.sqrt(disc)
                t0 = -b - root
                t = t0 if t0 >= 0 else -b + root
                if t >= 0 and t < best:
                    best = t
        for j in range(bh.shape[0]):
            # Slabs in the box's own frame.
            dx = ox - bc[j, 0]
            dy = oy - bc[j, 1]
            c = bcos[j]
            s = bsin[j]
            hx = bh[j, 0]
            hy = bh[j, 1]
            px = c * dx + s * dy
            py = -s * dx + c * dy
            vx = c * ux + s * uy
            vy = -s * ux + c * uy
            lo_x, hi_x = _slab(px, vx, hx)
            lo_y, hi_y = _slab(py, vy, hy)
            lo = max(lo_x, lo_y)
            hi = min(hi_x, hi_y)
            t = lo if lo >= 0 else hi
            if hi >= lo and t >= 0 and t < best:
                best = t
        v = best if best < rng else -1.0
        row[2 + r] = v
        row[2 + n + 2 * r] = ux
        row[3 + n + 2 * r] = uy
        if watch != WATCH_NONE and v >= 0.0 and look == 0:
            look = _look(watch, ox, oy, v, ux, uy, far, corner, per_cell)
    return look
