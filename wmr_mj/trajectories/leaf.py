"""The paper's "simple leaf" path (Sec. 4, Fig. 7), whose figure is missing from the paper.

Shape. One leaf (a lens with rounded points), a C∞ closed curve given by two Fourier harmonics:

    x(u) = cx + a cos u
    y(u) = cy + (b / k) (sin u + β sin³ u),     k = 1 + β = b / sqrt(ρ a),      u ∈ [0, 2π)

a = `size` (centre to tip), b = `half_width` (centre to side), ρ = `tip_radius`. The sides reach
±b at u = ±π/2 and the tips are at (cx ± a, cy). The curvature peaks at the tips at exactly 1/ρ
(κ = a k² / b² there), so it is bounded everywhere; elsewhere it is small (with the defaults the
sides bend with radii of 5.8–8.9 m). β = 0 (ρ = b²/a) is the ellipse; larger β (smaller ρ)
sharpens the points, and above β ≈ 2.5 the sides turn slightly concave near the tips (an
acuminate leaf). Allowed: 0 < b ≤ a and 0 < ρ ≤ b²/a.

Why this shape. The paper contrasts the circle (a continuous change of direction) with a leaf that
adds prompt ones. A lens has both: long gently curved sides, and two points where the heading turns
fast (with the defaults, by about 100° over the 2 m of path centred on a tip). A real pointed leaf
(two circular arcs meeting at corners) is not even C¹, and rounding its corners with arcs leaves
curvature jumps (C¹ only); this formula keeps the points prompt but the path C∞, so the reference
acceleration has no jumps. It is one simple closed loop, as "simple leaf" suggests, unlike the
four-petal rose r = a cos 2θ, which crosses itself at the centre. With the defaults (a = 5 m,
b = 2.5 m, ρ = 0.5 m) the leaf is 10 m long, the 5 m circle's diameter, and 23.42 m round.

Timing. P moves at the constant speed length / period (like the circle: one lap in the paper's
360 s by default, lap after lap for as long as the run lasts), starting at the middle of the lower
side, (cx, cy − b), heading along +x for direction = +1 (counter-clockwise), as the
circle does. The constant-speed parameter u(t) is the exact inverse of the arc length: s(u) is
integrated by Gauss–Legendre quadrature to machine precision and inverted by Newton's method, and
the velocity and acceleration follow from the chain rule on the closed-form derivatives of x(u),
y(u), so all columns are consistent to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from wmr_mj.errors import InputError
from wmr_mj.trajectories.base import PAPER_PERIOD, Timing, heading_columns, period_seconds
from wmr_mj.trajectories.circle import check_direction, check_point, check_positive

# Arc-length table: cells of the curve parameter, each integrated by Gauss-Legendre. The speed
# |dP/du| is analytic and varies by a factor of a few, so 512 cells of 8 nodes reach rounding.
_CELLS = 512
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_NEWTON_STEPS = 1


class Leaf:
    """A pointed leaf at constant speed, one lap every `period` seconds (see module doc)."""

    closed = True
    laps = True

    def __init__(self, period: float | Timing = PAPER_PERIOD, size: float = 5.0,
                 half_width: float = 2.5, tip_radius: float = 0.5,
                 center: Sequence[float] = (0.0, 0.0), direction: int = 1) -> None:
        self.size = check_positive("trajectory.size", size)
        self.half_width = check_positive("trajectory.half_width", half_width)
        if self.half_width > self.size:
            raise InputError("trajectory.half_width", half_width,
                             f"a number in (0, size] = (0, {self.size:g}]")
        self.tip_radius = check_positive("trajectory.tip_radius", tip_radius)
        rho_max = self.half_width**2 / self.size
        if self.tip_radius > rho_max:
            raise InputError("trajectory.tip_radius", tip_radius,
                             f"a number in (0, half_width²/size] = (0, {rho_max:g}]")
        self.center = check_point("trajectory.center", center)
        self.direction = check_direction("trajectory.direction", direction)

        self._k = self.half_width / math.sqrt(self.tip_radius * self.size)
        self._beta = self._k - 1.0
        # w is the curve parameter counted from the start point in the direction of travel
        self._w0 = -math.pi / 2
        self._h = 2.0 * math.pi / _CELLS
        knots = np.linspace(0.0, 2.0 * math.pi, _CELLS + 1)
        cell_lengths = self._integrate(knots[:-1], knots[1:])
        self._s_knots = np.concatenate(([0.0], np.cumsum(cell_lengths)))
        self.length = float(self._s_knots[-1])
        # a C¹ first guess of w(s) (exact slopes 1/|dP/dw| at the knots), good to about 1e-8 m,
        # so that one Newton step (quadratic convergence) reaches rounding
        self._guess = CubicHermiteSpline(self._s_knots, knots, 1.0 / self._speed(knots))
        self.period = period_seconds(period, self.length)

    def _derivatives(self, w: np.ndarray) -> tuple[np.ndarray, ...]:
        """P, dP/dw and d²P/dw² (each as x, y arrays) at curve parameters w."""
        u = self._w0 + self.direction * w
        c, s = np.cos(u), np.sin(u)
        a, bk, beta, d = self.size, self.half_width / self._k, self._beta, self.direction
        x = self.center[0] + a * c
        y = self.center[1] + bk * (s + beta * s**3)
        x1 = -d * a * s
        y1 = d * bk * c * (1.0 + 3.0 * beta * s * s)
        x2 = -a * c
        y2 = bk * (-s + 3.0 * beta * (2.0 * s * c * c - s**3))
        return x, y, x1, y1, x2, y2

    def _speed(self, w: np.ndarray) -> np.ndarray:
        """|dP/dw|, the integrand of the arc length (the hot part of tabulate: kept lean)."""
        u = self._w0 + self.direction * w
        s2 = np.sin(u) ** 2
        bk = self.half_width / self._k
        side = bk * bk * (1.0 - s2) * (1.0 + 3.0 * self._beta * s2) ** 2
        return np.sqrt(self.size**2 * s2 + side)

    def _integrate(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """∫ |dP/dw| dw from lo to hi (elementwise), by Gauss-Legendre."""
        half = 0.5 * (hi - lo)
        nodes = (0.5 * (hi + lo))[:, None] + half[:, None] * _GL_X[None, :]
        return half * (self._speed(nodes) @ _GL_W)

    def _arc(self, w: np.ndarray) -> np.ndarray:
        """Arc length s(w) from the start point."""
        cell = np.clip(np.floor(w / self._h).astype(int), 0, _CELLS - 1)
        return self._s_knots[cell] + self._integrate(cell * self._h, w)

    def _parameter(self, s: np.ndarray) -> np.ndarray:
        """The curve parameter w at arc length s: the inverse of _arc, to rounding."""
        w = self._guess(s)
        for _ in range(_NEWTON_STEPS):
            w = w - (self._arc(w) - s) / self._speed(w)
        return np.clip(w, 0.0, 2.0 * math.pi)

    def tabulate(self, t: np.ndarray) -> np.ndarray:
        """Columns of base.COLUMNS at times t (from 0 on; lap after lap)."""
        tc = np.maximum(np.atleast_1d(np.asarray(t, dtype=float)).ravel(), 0.0)
        v = self.length / self.period
        # the curve is C∞ and periodic in w, so the laps join without a jump in any column
        w = self._parameter(np.mod(v * tc, self.length))
        x, y, x1, y1, x2, y2 = self._derivatives(w)
        speed2 = x1 * x1 + y1 * y1
        w_dot = v / np.sqrt(speed2)
        w_ddot = -v * v * (x1 * x2 + y1 * y2) / (speed2 * speed2)
        out = np.empty((tc.size, 8))
        out[:, 0], out[:, 1] = x, y
        out[:, 2], out[:, 3] = x1 * w_dot, y1 * w_dot
        out[:, 4] = x2 * w_dot**2 + x1 * w_ddot
        out[:, 5] = y2 * w_dot**2 + y1 * w_ddot
        out[:, 6], out[:, 7] = heading_columns(out[:, 2], out[:, 3], out[:, 4], out[:, 5])
        return out
