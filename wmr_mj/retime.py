"""A new path for P taken up from where the reference is, at the speed it has there.

`Retimed` is a C² cubic path through waypoints whose first derivative at the start is clamped
to the present direction of travel, so that P's velocity keeps its direction; its speed profile
starts at the present speed, goes to the cruise speed and comes to rest on the goal, with
quintic-smoothstep ramps (the speed and its rate are continuous within the profile). So the
reference that follows has no jump in position or in velocity where it takes over.

`blend` joins the old path to the new one over a length: w(s) = h(s / L) with h the quintic
smoothstep, point by point at equal arc length from the take-over. Its first and second
derivatives vanish at both ends, so the joined path leaves along the old one with the old one's
curvature: no step in the normal acceleration, which a robot at speed meets as a step in
differential torque (on MuJoCo, up to what the wheels' friction passes).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline

from wmr_mj.trajectories.base import heading_columns

# Samples of the arc-length table per metre of path (its inverse is interpolated linearly).
_TABLE_PER_M = 200


def _smooth_step_integral(x: np.ndarray) -> np.ndarray:
    """∫0^x h, h(x) = 6x⁵ − 15x⁴ + 10x³ (1/2 at x = 1)."""
    return x**4 * (x * x - 3.0 * x + 2.5)


def _smooth_step(x: np.ndarray) -> np.ndarray:
    return x**3 * (6.0 * x * x - 15.0 * x + 10.0)


def _smooth_step_rate(x: np.ndarray) -> np.ndarray:
    return 30.0 * x**2 * (1.0 - x) ** 2


class SpeedPlan:
    """s(t) over a path of `length` m: from speed v0 to `cruise` in a ramp, cruise, then to
    rest in a ramp; each ramp takes |Δv| / accel. Where the path is too short for that, the
    cruise speed is lowered until it fits (down to a single ramp from v0 to rest)."""

    def __init__(self, length: float, v0: float, cruise: float, accel: float) -> None:
        self.length, self.v0 = float(length), max(float(v0), 0.0)
        a = float(accel)

        def span(v: float) -> tuple[float, float, float]:
            t1, t2 = abs(v - self.v0) / a, v / a
            return t1, t2, t1 * (self.v0 + v) / 2 + t2 * v / 2

        v = float(cruise)
        t1, t2, used = span(v)
        if used > self.length:
            lo, hi = 0.0, v
            for _ in range(60):
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if span(mid)[2] <= self.length else (lo, mid)
            v = lo
            t1, t2, used = span(v)
            if used > self.length or v == 0.0:
                # Even a stop from v0 is too long at `accel`: one ramp to rest, as short as the
                # length allows.
                v, t1, t2, used = 0.0, 0.0, 2 * self.length / max(self.v0, 1e-9), self.length
        self.cruise, self.t1, self.t2 = v, t1, t2
        self.tc = (self.length - used) / v if v > 0 else 0.0
        self.duration = t1 + self.tc + t2
        self.s1 = t1 * (self.v0 + v) / 2

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ds/dt, d²s/dt² at times t >= 0 from the take-over; at rest on the goal after."""
        t = np.clip(t, 0.0, self.duration)
        v0, v, t1, t2, tc = self.v0, self.cruise, self.t1, self.t2, self.tc
        s = np.empty_like(t)
        sd = np.empty_like(t)
        sdd = np.zeros_like(t)
        first = t < t1
        x = t[first] / t1 if t1 > 0 else t[first]
        s[first] = v0 * t[first] + (v - v0) * t1 * _smooth_step_integral(x)
        sd[first] = v0 + (v - v0) * _smooth_step(x)
        if t1 > 0:
            sdd[first] = (v - v0) / t1 * _smooth_step_rate(x)
        mid = (t >= t1) & (t < t1 + tc)
        s[mid] = self.s1 + v * (t[mid] - t1)
        sd[mid] = v
        last = t >= t1 + tc
        top = v if v > 0 else v0  # a single stop ramp starts from v0
        y = (self.duration - t[last]) / t2 if t2 > 0 else np.zeros(int(last.sum()))
        s[last] = self.length - top * t2 * _smooth_step_integral(y)
        sd[last] = top * _smooth_step(y)
        if t2 > 0:
            sdd[last] = -top / t2 * _smooth_step_rate(y)
        done = t >= self.duration
        s[done], sd[done], sdd[done] = self.length, 0.0, 0.0
        return s, sd, sdd


def _by_length(xy: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points of polyline `xy` at arc lengths `s` from its start (clamped to its length)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    cum = np.concatenate(([0.0], np.cumsum(seg)))
    s = np.clip(s, 0.0, cum[-1])
    return np.column_stack([np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1])])


def polyline_length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0


def blend(old: np.ndarray, new: np.ndarray, length: float, spacing: float = 0.05
          ) -> np.ndarray:
    """The polyline that follows `old` at its start and turns into `new` (both from the same
    point) over `length` m (module doc); `new` from there on."""
    length = min(float(length), polyline_length(old), polyline_length(new))
    if length <= spacing:
        return new
    s = np.arange(0.0, length, spacing)
    w = _smooth_step(s / length)[:, None]
    head = (1.0 - w) * _by_length(old, s) + w * _by_length(new, s)
    cum = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(new, axis=0), axis=1))))
    return np.vstack([head, new[cum > length]])


class Retimed:
    """P's reference along `points` (from the take-over point), leaving it along `heading`
    at speed v0; the columns of trajectories.base.COLUMNS at times from the take-over."""

    def __init__(self, points: np.ndarray, heading: float, v0: float, cruise: float,
                 accel: float) -> None:
        pts = np.asarray(points, dtype=float)
        keep = np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6))
        pts = pts[keep]
        tau = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
        tangent = [math.cos(heading), math.sin(heading)]
        self._path = CubicSpline(tau, pts, bc_type=((1, tangent), (2, [0.0, 0.0])))
        d1, d2 = self._path.derivative(1), self._path.derivative(2)
        self._d1, self._d2 = d1, d2
        n = max(int(tau[-1] * _TABLE_PER_M), 16)
        grid = np.linspace(0.0, tau[-1], n + 1)
        speed = np.linalg.norm(d1(grid), axis=1)
        s = np.concatenate(([0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(grid))))
        self._tau_grid, self._s_grid = grid, s
        self.length = float(s[-1])
        self.points = pts
        self.speed = SpeedPlan(self.length, v0, cruise, accel)

    def xy(self, spacing: float = 0.1) -> np.ndarray:
        """The path as a polyline (for recordings)."""
        n = max(int(self.length / spacing), 2)
        return self._path(np.interp(np.linspace(0, self.length, n), self._s_grid,
                                    self._tau_grid))

    def tabulate(self, t: np.ndarray) -> np.ndarray:
        s, sd, sdd = self.speed.evaluate(np.asarray(t, dtype=float))
        tau = np.interp(s, self._s_grid, self._tau_grid)
        p, p1, p2 = self._path(tau), self._d1(tau), self._d2(tau)
        norm = np.linalg.norm(p1, axis=1)
        tangent = p1 / norm[:, None]
        # dτ/ds = 1/|P'|, d²τ/ds² = -(P'·P'')/|P'|⁴: the chain rule on the exact derivatives.
        tau_s = 1.0 / norm
        tau_ss = -np.einsum("ij,ij->i", p1, p2) / norm**4
        tangent_s = p2 * (tau_s**2)[:, None] + p1 * tau_ss[:, None]
        out = np.empty((len(s), 8))
        out[:, 0:2] = p
        out[:, 2:4] = tangent * sd[:, None]
        out[:, 4:6] = tangent_s * (sd**2)[:, None] + tangent * sdd[:, None]
        out[:, 6], out[:, 7] = heading_columns(tangent[:, 0], tangent[:, 1],
                                               tangent_s[:, 0] * sd, tangent_s[:, 1] * sd)
        return out
