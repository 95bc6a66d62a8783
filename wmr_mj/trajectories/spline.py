"""C² references fitted to data: through waypoints (WaypointSpline) or through timed samples
(TimedSpline), and the speed profile along a path (SpeedProfile).

WaypointSpline. A cubic spline P(τ) through the waypoints, with τ the cumulative chord length
(periodic for a closed path, not-a-knot for an open one), is reparametrised by its arc length s: a
dense table of s(τ) (Gauss-Legendre on sub-cells of every knot interval) is inverted by a C² cubic
spline τ(s): on an open path with end slopes the exact 1/|dP/dτ|, on a closed one periodic (after
its mean slope is taken out), so that laps join in C². Every column comes from the chain rule on
the spline derivatives, so position, velocity and acceleration are consistent and the path is C².

The path is traversed once in its period (seconds, or a Timing: by default the paper route's mean
speed, base.PAPER_ROUTE), whatever the run's duration, with s(t) from a SpeedProfile. Speed
profile rule: a closed path is traversed at constant speed (P starts on it at that speed, as on
the circle) and laps on; an open path starts and ends at rest, with quintic-smoothstep speed ramps
over the first and last `ramp_fraction` of the period and a constant cruise speed between, and
then rests at its goal. "constant" forces constant speed, "ramped" forces the rest-to-rest profile
(a closed path driven so rests where it started). An open path at constant speed stops dead at its
goal: its velocity jumps to zero there, which is what that choice asks for.

TimedSpline keeps its samples' own times; after the last one P rests at the last point.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline, PPoly
from scipy.linalg import get_lapack_funcs

from wmr_mj.errors import MAX_MAGNITUDE, MAX_WAYPOINTS, InputError
from wmr_mj.trajectories.base import PAPER_ROUTE, Timing, heading_columns, period_seconds

SPEED_PROFILES: tuple[str, ...] = ("auto", "constant", "ramped")
# Waypoints closer than this (metres) are the same point: duplicates and the closing point.
POINT_TOL = 1e-9
# Arc-length table resolution per knot interval of the spline, and nodes per sub-cell.
_SUBCELLS = 32
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
# Points per block where the spline is evaluated at many points (quadrature nodes, the cusp
# check's samples): the temporaries are bounded by the block, so memory grows with the waypoint
# count only by the arc-length table the inverse spline keeps.
_BLOCK = 1 << 16
# A spline whose parameter speed falls below this fraction of its mean, or whose tangent turns by
# more than a right angle between samples 1/256 of a knot interval apart, has (nearly) a cusp: its
# tangent, hence the robot's heading, would flip there.
_MIN_SPEED_RATIO = 1e-3


class SpeedProfile:
    """Arc length s(t) along a path of `length` metres traversed once in `period` seconds.

    ramp_fraction = 0 gives constant speed. Otherwise the speed rises from rest with the quintic
    smoothstep h(x) = 6x⁵ − 15x⁴ + 10x³ over the first ramp_fraction · period, cruises, and falls
    back to rest symmetrically; h' and h'' vanish at both ends of a ramp, so the tangential
    acceleration and its rate are continuous (s is C³), also where P comes to rest at the goal.
    After the period, `laps` (constant speed only) goes round again, s taken modulo the length;
    otherwise s stays at the length with ds/dt = d²s/dt² = 0.
    """

    def __init__(self, length: float, period: float, ramp_fraction: float = 0.0,
                 laps: bool = False) -> None:
        if not 0.0 <= ramp_fraction <= 0.5:
            raise InputError("trajectory.ramp_fraction", ramp_fraction, "a number in [0, 0.5]")
        self.length = float(length)
        self.period = float(period)
        self.ramp_time = ramp_fraction * self.period
        self.laps = bool(laps) and self.ramp_time == 0.0
        # the two ramps together cover ramp_time at cruise speed (∫h = 1/2 on each)
        self.cruise_speed = self.length / (self.period - self.ramp_time)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ds/dt and d²s/dt² at times t >= 0 (see the class doc for t > period)."""
        v, tr, big_t = self.cruise_speed, self.ramp_time, self.period
        if self.laps:
            return np.mod(v * t, self.length), np.full_like(t, v), np.zeros_like(t)
        arrived = t > big_t
        t = np.minimum(t, big_t)
        s = v * (t - 0.5 * tr)
        s_dot = np.full_like(t, v)
        s_ddot = np.zeros_like(t)
        if tr > 0.0:
            for mask, x, sign in ((t < tr, t / tr, 1.0), (t > big_t - tr, (big_t - t) / tr, -1.0)):
                xm = x[mask]
                ramp_s = v * tr * xm**4 * (xm * xm - 3.0 * xm + 2.5)  # v·tr·∫h
                s[mask] = ramp_s if sign > 0 else self.length - ramp_s
                s_dot[mask] = v * xm**3 * (6.0 * xm * xm - 15.0 * xm + 10.0)
                s_ddot[mask] = sign * v / tr * 30.0 * xm**2 * (1.0 - xm) ** 2
        else:
            s = v * t
        # at rest on the goal exactly, whatever rounding the formulas above leave
        s[arrived] = self.length
        s_dot[arrived] = 0.0
        s_ddot[arrived] = 0.0
        return s, s_dot, s_ddot


class WaypointSpline:
    """A C² path through waypoints, traversed once in `period` seconds or at a Timing's speed
    (by default the paper route's mean speed; see module doc).

    points: (n, 2) waypoints of P in metres. closed: None detects a closed path (first and last
    point equal within POINT_TOL); True closes it (the first point is appended when needed); False
    keeps it open. Consecutive duplicate points are dropped. At least 3 distinct points are needed;
    a closed path needs 3 distinct points plus the closing one (4 rows).
    """

    def __init__(self, points: Any, period: float | Timing = PAPER_ROUTE,
                 closed: bool | None = None, speed_profile: str = "auto",
                 ramp_fraction: float = 0.1) -> None:
        if speed_profile not in SPEED_PROFILES:
            raise InputError("trajectory.speed_profile", speed_profile, ", ".join(SPEED_PROFILES))
        if closed is not None and not isinstance(closed, bool):
            raise InputError("trajectory.closed", closed, "true, false or absent (detected)")
        pts = _as_points(points)
        if closed is None:
            closed = len(pts) > 1 and bool(np.linalg.norm(pts[0] - pts[-1]) <= POINT_TOL)
        pts = _drop_duplicates(pts)
        if closed and len(pts) > 1 and np.linalg.norm(pts[0] - pts[-1]) <= POINT_TOL:
            pts = pts[:-1]
        if len(pts) < 3:
            allowed = ("at least 3 distinct points plus the closing one" if closed
                       else "at least 3 distinct points")
            raise InputError("trajectory.points", f"{len(pts)} distinct point(s)", allowed)
        if closed:
            pts = np.vstack([pts, pts[:1]])  # the periodic spline needs the end equal to the start
        self.closed = closed
        self.points = pts

        # chord length keeps the spline parameter close to arc length: fewer loops and overshoots
        # than a uniform parameter when the waypoints are unevenly spaced
        tau = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
        self._path = CubicSpline(tau, pts, bc_type="periodic" if closed else "not-a-knot")
        self._d1 = self._path.derivative(1)

        # arc-length table s(τ) on sub-cells of every knot interval, then its C² inverse τ(s)
        edges = _subcell_edges(tau)
        speed_edges = _speed(self._d1, edges)
        if _has_cusp(self._d1, float(tau[-1]), 8 * len(edges),
                     _MIN_SPEED_RATIO * float(np.mean(speed_edges))):
            raise InputError("trajectory.points", "waypoints that reverse direction",
                             "waypoints whose fitted curve has no cusp (no back-and-forth)")
        slopes = 1.0 / speed_edges[0], 1.0 / speed_edges[-1]
        del speed_edges
        s_edges = np.empty(len(edges))
        s_edges[0] = 0.0
        np.cumsum(_cell_lengths(self._d1, edges), out=s_edges[1:])
        self.length = float(s_edges[-1])
        self._tau_end = float(tau[-1])
        if closed:
            # laps join at s = length: τ(s) minus its mean slope is periodic, and fitted as such
            # its first and second derivatives agree across the join (the velocity and the
            # acceleration of P do not jump from one lap to the next)
            self._tau_of_s: Any = _PeriodicInverse(s_edges, edges)
        else:
            self._tau_of_s = _clamped_spline(s_edges, edges, *slopes)

        self.period = period_seconds(period, self.length)
        constant = speed_profile == "constant" or (speed_profile == "auto" and closed)
        self.profile = SpeedProfile(self.length, self.period, 0.0 if constant else ramp_fraction,
                                    laps=closed and constant)
        self.laps = self.profile.laps

    def tabulate(self, t: np.ndarray) -> np.ndarray:
        """Columns of base.COLUMNS at times t (from 0 on; laps or rests after the period)."""
        tc = np.maximum(np.atleast_1d(np.asarray(t, dtype=float)).ravel(), 0.0)
        s, s_dot, s_ddot = self.profile.evaluate(tc)
        s = np.clip(s, 0.0, self.length)
        tau = np.clip(self._tau_of_s(s), 0.0, self._tau_end)
        tau1 = self._tau_of_s(s, 1)
        tau2 = self._tau_of_s(s, 2)
        p, p1, p2 = self._path(tau), self._path(tau, 1), self._path(tau, 2)
        tau_dot = tau1 * s_dot
        tau_ddot = tau2 * s_dot**2 + tau1 * s_ddot
        out = np.empty((tc.size, 8))
        out[:, 0:2] = p
        out[:, 2:4] = p1 * tau_dot[:, None]
        out[:, 4:6] = p2 * (tau_dot**2)[:, None] + p1 * tau_ddot[:, None]
        # the heading from the unit tangent dP/ds and its time derivative rather than from the
        # velocity: the same where P moves, and still the path's direction where an open path
        # starts and ends at rest (so a robot placed at the start faces along the path)
        tangent = p1 * tau1[:, None]
        tangent_dot = (p2 * (tau1**2)[:, None] + p1 * tau2[:, None]) * s_dot[:, None]
        out[:, 6], out[:, 7] = heading_columns(tangent[:, 0], tangent[:, 1],
                                               tangent_dot[:, 0], tangent_dot[:, 1])
        return out


class TimedSpline:
    """A C² interpolant of timed samples of P; its period is the span of the sample times, and
    after it P rests at the last sample (velocity and acceleration 0: a jump if the data end
    moving).

    t: (n,) strictly increasing times (shifted to start at 0); xy: (n, 2) positions of P in
    metres; n >= 3. bc_type: "not-a-knot" (default: no end condition imposed on the data) or
    "natural" (zero acceleration at both ends).
    """

    closed = False
    laps = False

    def __init__(self, t: Any, xy: Any, bc_type: str = "not-a-knot") -> None:
        if bc_type not in ("not-a-knot", "natural"):
            raise InputError("trajectory.bc_type", bc_type, "not-a-knot, natural")
        times = np.asarray(t, dtype=float)
        pts = _as_points(xy)
        if times.ndim != 1 or len(times) != len(pts):
            raise InputError("trajectory.t", f"shape {times.shape}",
                             f"one time per point ({len(pts)})")
        if not np.all(np.isfinite(times) & (np.abs(times) <= MAX_MAGNITUDE)):
            raise InputError("trajectory.t", "a non-finite or huge time",
                             f"finite numbers within ±{MAX_MAGNITUDE:g} s")
        if len(times) < 3:
            raise InputError("trajectory.t", f"{len(times)} sample(s)", "at least 3 samples")
        steps = np.diff(times)
        if np.any(steps <= 0.0):
            i = int(np.argmax(steps <= 0.0))
            raise InputError("trajectory.t", f"t[{i + 1}] = {float(times[i + 1])!r} after "
                             f"t[{i}] = {float(times[i])!r}", "strictly increasing times")
        self.t0 = float(times[0])
        self.period = float(times[-1] - times[0])
        self._path = CubicSpline(times - self.t0, pts, bc_type=bc_type)
        self.length = _spline_length(self._path.derivative(1), times - self.t0)

    def tabulate(self, t: np.ndarray) -> np.ndarray:
        """Columns of base.COLUMNS at times t (clamped to [0, period]; at rest after it)."""
        t = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
        tc = np.clip(t, 0.0, self.period)
        out = np.empty((tc.size, 8))
        out[:, 0:2] = self._path(tc)
        out[:, 2:4] = self._path(tc, 1)
        out[:, 4:6] = self._path(tc, 2)
        out[t > self.period, 2:6] = 0.0
        out[:, 6], out[:, 7] = heading_columns(out[:, 2], out[:, 3], out[:, 4], out[:, 5])
        return out


class _PeriodicInverse:
    """τ(s) = k s + g(s) with g a periodic cubic spline, k = τ_end / length: a C² inverse of the
    arc length whose derivatives are the same at s = 0 and s = length."""

    def __init__(self, s_edges: np.ndarray, tau_edges: np.ndarray) -> None:
        self._k = float(tau_edges[-1] / s_edges[-1])
        g = tau_edges - self._k * s_edges
        g[-1] = g[0]  # both 0 but for rounding; the periodic fit needs them equal
        self._g = _periodic_spline(s_edges, g)

    def __call__(self, s: np.ndarray, nu: int = 0) -> np.ndarray:
        out = self._g(s, nu)
        if nu == 0:
            return out + self._k * s
        return out + self._k if nu == 1 else out


def _as_points(points: Any) -> np.ndarray:
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise InputError("trajectory.points", points, "an (n, 2) array of numbers") from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError("trajectory.points", f"shape {pts.shape}", "an (n, 2) array of x, y")
    if len(pts) > MAX_WAYPOINTS:
        raise InputError("trajectory.points", f"{len(pts)} points", f"at most {MAX_WAYPOINTS}")
    if not np.all(np.isfinite(pts)):
        raise InputError("trajectory.points", "a non-finite coordinate", "finite numbers")
    big = np.abs(pts) > MAX_MAGNITUDE
    if big.any():
        i = int(np.argmax(big.any(axis=1)))
        raise InputError("trajectory.points", f"point {i}: {pts[i].tolist()}",
                         f"coordinates within ±{MAX_MAGNITUDE:g} m")
    return pts


def _spline_length(d1: Any, knots: np.ndarray) -> float:
    """Length of a spline curve, from its derivative d1 and its knots."""
    return float(np.sum(_cell_lengths(d1, _subcell_edges(knots))))


def _subcell_edges(knots: np.ndarray) -> np.ndarray:
    """Every knot interval cut into _SUBCELLS equal cells: the edges, knots included.

    The values of np.linspace(knots[i], knots[i + 1], _SUBCELLS, endpoint=False), computed the
    same way (start + j * step) for all intervals at once.
    """
    step = (knots[1:] - knots[:-1]) / _SUBCELLS
    inner = np.arange(_SUBCELLS, dtype=float)[None, :] * step[:, None] + knots[:-1, None]
    return np.concatenate([inner.ravel(), knots[-1:]])


def _speed(d1: Any, tau: np.ndarray) -> np.ndarray:
    """|dP/dτ| at tau, evaluated a block at a time."""
    out = np.empty(tau.shape)
    flat_tau, flat_out = tau.reshape(-1), out.reshape(-1)
    for i in range(0, flat_tau.size, _BLOCK):
        d = d1(flat_tau[i:i + _BLOCK])
        flat_out[i:i + _BLOCK] = np.hypot(d[:, 0], d[:, 1])
    return out


def _cell_lengths(d1: Any, edges: np.ndarray) -> np.ndarray:
    """Curve length over each cell between edges, by Gauss-Legendre (the spline is a polynomial
    there, its speed smooth, so 5 nodes on a cell of 1/32 of a knot interval reach ~1e-12)."""
    out = np.empty(len(edges) - 1)
    cells = max(1, _BLOCK // len(_GL_X))
    for i in range(0, len(out), cells):
        e = edges[i:i + cells + 1]
        half = 0.5 * np.diff(e)
        nodes = (0.5 * (e[1:] + e[:-1]))[:, None] + half[:, None] * _GL_X[None, :]
        out[i:i + cells] = half * (_speed(d1, nodes) @ _GL_W)
    return out


def _has_cusp(d1: Any, tau_end: float, n: int, min_speed: float) -> bool:
    """Whether the tangent turns back (by more than a right angle between neighbours) or the
    parameter speed falls below min_speed anywhere on np.linspace(0, tau_end, n), a block of
    those samples at a time (each block starts on the previous block's last sample)."""
    step = tau_end / (n - 1)
    prev = None
    for i in range(0, n, _BLOCK):
        tau = np.arange(i, min(i + _BLOCK, n), dtype=float) * step
        if i + _BLOCK >= n:
            tau[-1] = tau_end  # as linspace ends: exactly on the last knot
        d = d1(tau)
        if np.any(np.hypot(d[:, 0], d[:, 1]) < min_speed):
            return True
        if prev is not None:
            d = np.vstack([prev, d])
        if np.any(np.einsum("ij,ij->i", d[1:], d[:-1]) <= 0.0):
            return True
        prev = d[-1:]
    return False


def _clamped_spline(x: np.ndarray, y: np.ndarray, slope0: float, slope1: float) -> PPoly:
    """CubicSpline(x, y, bc_type=((1, slope0), (1, slope1))) for 1-D data, in about half the
    memory: the same tridiagonal system solved by the same LAPACK routine (gtsv) and the same
    coefficient formulas, with fewer temporaries (the arc-length table has 32 points per
    waypoint, and scipy's general path holds about 17 arrays of its length at its peak)."""
    n = len(x)
    dx = np.diff(x)
    slope = np.diff(y)
    slope /= dx
    # rows 0 and n-1 fix the end slopes; row i couples slopes i-1, i, i+1 (C² at knot i)
    lower, diag, upper = np.empty(n - 1), np.empty(n), np.empty(n - 1)
    lower[:-1], lower[-1] = dx[1:], 0.0
    diag[1:-1] = dx[:-1] + dx[1:]
    diag[1:-1] *= 2
    diag[0] = diag[-1] = 1.0
    upper[0], upper[1:] = 0.0, dx[:-1]
    rhs = np.empty(n)
    rhs[1:-1] = dx[1:] * slope[:-1]
    rhs[1:-1] += dx[:-1] * slope[1:]
    rhs[1:-1] *= 3
    rhs[0], rhs[-1] = slope0, slope1
    gtsv = get_lapack_funcs("gtsv", (diag, rhs))
    m, info = gtsv(lower, diag, upper, rhs, True, True, True, True)[3:]
    if info != 0:
        raise np.linalg.LinAlgError("singular arc-length table")
    del lower, diag, upper, rhs  # solved in place: m is rhs
    return PPoly(_hermite_coefficients(y, dx, slope, m), x)


def _periodic_spline(x: np.ndarray, y: np.ndarray) -> PPoly:
    """CubicSpline(x, y, bc_type="periodic") for 1-D data (y[0] == y[-1], at least 4 points), in
    about half the memory: scipy's own reduction of the cyclic system to two tridiagonal solves
    of one matrix (here one gtsv call with two right-hand sides), then the same formulas."""
    n = len(x)
    dx = np.diff(x)
    slope = np.diff(y)
    slope /= dx
    # rows 0 .. n-3 of the cyclic system in slopes m_0 .. m_{n-2} (m_{n-1} = m_0), the last
    # unknown m_{n-2} eliminated as scipy does
    lower, diag, upper = dx[1:n - 2].copy(), np.empty(n - 2), np.empty(n - 3)
    diag[0] = 2 * (dx[-1] + dx[0])
    diag[1:] = dx[:n - 3] + dx[1:n - 2]
    diag[1:] *= 2
    upper[0], upper[1:] = dx[-1], dx[:n - 4]
    rhs = np.zeros((n - 2, 2), order="F")
    rhs[1:, 0] = dx[1:n - 2] * slope[:n - 3]
    rhs[1:, 0] += dx[:n - 3] * slope[1:n - 2]
    rhs[1:, 0] *= 3
    rhs[0, 0] = 3 * (dx[0] * slope[-1] + dx[-1] * slope[0])
    rhs[0, 1], rhs[-1, 1] = -dx[0], -dx[-3]
    last = 3 * (dx[-1] * slope[-2] + dx[-2] * slope[-1])
    gtsv = get_lapack_funcs("gtsv", (diag, rhs))
    both, info = gtsv(lower, diag, upper, rhs, True, True, True, True)[3:]
    if info != 0:
        raise np.linalg.LinAlgError("singular arc-length table")
    del lower, diag, upper, rhs
    s1, s2 = both[:, 0], both[:, 1]
    m_last = ((last - dx[-2] * s1[0] - dx[-1] * s1[-1])
              / (2 * (dx[-1] + dx[-2]) + dx[-2] * s2[0] + dx[-1] * s2[-1]))
    m = np.empty(n)
    np.multiply(s2, m_last, out=m[:-2])
    m[:-2] += s1
    m[-2] = m_last
    m[-1] = m[0]
    del both, s1, s2
    return PPoly(_hermite_coefficients(y, dx, slope, m), x, extrapolate="periodic")


def _hermite_coefficients(y: np.ndarray, dx: np.ndarray, slope: np.ndarray,
                          m: np.ndarray) -> np.ndarray:
    """CubicHermiteSpline's coefficients from the values, steps, chord slopes and end slopes of
    every interval: t = (m0 + m1 - 2 slope) / dx, c = [t / dx, (slope - m0) / dx - t, m0, y0],
    computed with the same operations in place of its temporaries."""
    c = np.empty((4, len(dx)))
    np.add(m[:-1], m[1:], out=c[1])
    c[1] -= 2 * slope
    c[1] /= dx
    np.divide(c[1], dx, out=c[0])
    np.subtract(slope, m[:-1], out=c[2])
    c[2] /= dx
    np.subtract(c[2], c[1], out=c[1])
    c[2] = m[:-1]
    c[3] = y[:-1]
    return c


def _drop_duplicates(pts: np.ndarray) -> np.ndarray:
    if len(pts) < 2:
        return pts
    keep = np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > POINT_TOL))
    return pts[keep]

