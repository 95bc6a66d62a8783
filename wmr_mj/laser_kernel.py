"""The MuJoCo laser's scan as a kernel: plain Python that wmr_mj/kernels.py compiles (MuJoCo's
C functions called directly, the arguments unboxed once) and that runs as it is where the
compiled loop is unavailable. Same calls, same copies: the same readings either way.

One call reads scan `i` of a run into row i of its table (wmr_mj/laser.py, MujocoLaser: the
fan's origin, its readings, its rays' directions) and says whether the re-planner has to look at
it (wmr_mj/replan.py): a hit that may lie off every shape the planner knows. Most scans show
only the known shapes; for them a run never leaves compiled code but for the chunk boundary.
"""

from __future__ import annotations

import mujoco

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
    last_x = far.shape[1] - 1
    last_y = far.shape[0] - 1
    for r in range(n):
        v = raw[r]
        ux = xmat[site0 + r, 2]
        uy = xmat[site0 + r, 5]
        row[2 + r] = v
        row[2 + n + 2 * r] = ux
        row[3 + n + 2 * r] = uy
        # -1: nothing on the ray; the cutoff clamps a farther hit to the range.
        if watch != WATCH_NONE and v >= 0.0 and v < rng:
            if watch == WATCH_ANY:
                look = 1
            else:
                # The hit's cell as Replanner.new_hits finds it (the same operations), clipped
                # onto the padded grid's border (never far) when off the map.
                cx = int((ox + v * ux - corner[0]) * per_cell)
                cy = int((oy + v * uy - corner[1]) * per_cell)
                cx = min(max(cx, 0), last_x)
                cy = min(max(cy, 0), last_y)
                if far[cy, cx]:
                    look = 1
    return look
