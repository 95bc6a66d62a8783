"""P's kinematics, shared by the controllers that steer the tracked point P: the wheel
accelerations that give P a desired acceleration.

Plain scalar code marked `jitable`: Python calls it as it is, and a compiled kernel
(docs/api.md, "Fast controllers: the kernel contract") calls its compiled form.
"""

from __future__ import annotations

from wmr_mj.jitable import jitable


@jitable
def wheel_accelerations(ux: float, uy: float, c: float, s: float, v: float, w: float,
                        d: float, b: float, r: float) -> tuple[float, float]:
    """The wheel accelerations (right, left), rad/s², that give P the acceleration (ux, uy),
    world frame, m/s², at heading phi (c, s = cos phi, sin phi), forward speed v and yaw rate w
    of A; d = A -> P, b = half the track, r = wheel radius.

    P's acceleration is R(phi) [vdot - d w², v w + d wdot]: solved for (vdot, wdot), then
    vdot ± b wdot over r."""
    vw, dww = v * w, d * w * w
    bx = ux + vw * s + dww * c
    by = uy - vw * c + dww * s
    vdot = c * bx + s * by
    wdot = (c * by - s * bx) / d
    return (vdot + b * wdot) / r, (vdot - b * wdot) / r
