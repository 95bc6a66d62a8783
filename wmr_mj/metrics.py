"""Track errors, effort, collisions and the AFC estimate's error, from a run's log.

Computed at the full control rate (recordings and timeseries.npz may be decimated; metrics never
are). Errors are reference minus actual for the tracked point P. Over a diverged run, only the
rows before the divergence count, and the runner files them under `before_divergence`, never as
the run's result (wmr_mj/divergence.py).

Beyond the contract's METRIC_KEYS (the columns of summary.csv and sweep.csv), metrics.json holds
`net_torque_p99` and `net_torque_max`: the 99th percentile and the maximum over the run of
|tau + tau_d| per wheel (N m, both wheels pooled), what the hinge passes on to the floor. A
maximum needs every step: from a decimated file it would miss the peaks.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

METRIC_KEYS = ("rms_x", "rms_y", "rms_pos", "max_x", "max_y", "max_pos", "rms_heading",
               "iae_pos", "effort_rms", "collisions", "min_clearance",
               "disturbance_estimate_rms")


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    """The rows in which every array is finite, a boolean mask."""
    rows = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        rows &= np.isfinite(a).all(axis=1) if a.ndim > 1 else np.isfinite(a)
    return rows


def footprint_points(pose: np.ndarray, rear: float, front: float, half_width: float,
                     per_side: int = 5) -> np.ndarray:
    """(n, m, 2) points on the outline of the chassis rectangle at each pose (x, y, phi)."""
    u = np.linspace(0.0, 1.0, per_side)
    xs = np.concatenate([-rear + (front + rear) * u, np.full(per_side, front),
                         front - (front + rear) * u, np.full(per_side, -rear)])
    ys = np.concatenate([np.full(per_side, -half_width), -half_width + 2 * half_width * u,
                         np.full(per_side, half_width), half_width - 2 * half_width * u])
    c, s = np.cos(pose[:, 2:3]), np.sin(pose[:, 2:3])
    wx = pose[:, 0:1] + c * xs - s * ys
    wy = pose[:, 1:2] + s * xs + c * ys
    return np.stack([wx, wy], axis=-1)


def min_footprint_clearance(clearance: Callable[[np.ndarray], np.ndarray], pose: np.ndarray,
                            footprint: tuple[float, float, float], stride: int = 50
                            ) -> float | None:
    """The least `clearance` over the chassis outline (footprint_points) at every pose (n, 3);
    None without a pose.

    The same value as the minimum over every outline point, without evaluating most of them
    (on a map of many shapes the whole outline costs seconds per run). `clearance` is a
    distance to a set, so it changes by at most the distance moved, and between two poses no
    outline point moves more than A does plus `reach` times the turn. The outlines of every
    `stride`-th pose give an upper bound on the minimum and, for each pose, a lower bound from
    the nearest of them; only the poses whose lower bound does not exceed it are evaluated."""
    if not len(pose):
        return None
    rear, front, half_width = footprint
    reach = math.hypot(max(rear, front), half_width)

    def outline(idx: np.ndarray) -> np.ndarray:
        pts = footprint_points(pose[idx], *footprint)
        return clearance(pts.reshape(-1, 2)).reshape(len(idx), -1).min(axis=1)

    coarse = np.arange(0, len(pose), stride)
    at_coarse = outline(coarse)
    best = float(at_coarse.min())
    nearest = np.minimum(np.rint(np.arange(len(pose)) / stride).astype(np.int64),
                         len(coarse) - 1)
    moved = (np.hypot(*(pose[:, :2] - pose[coarse[nearest], :2]).T)
             + reach * np.abs(pose[:, 2] - pose[coarse[nearest], 2]))
    # The slack keeps rounding in the bounds from ever dropping the pose that holds the minimum.
    maybe = np.flatnonzero(at_coarse[nearest] - moved <= best + 1e-9 * (1.0 + abs(best)))
    maybe = maybe[maybe % stride != 0]  # the coarse poses are in `best` already
    return min(best, float(outline(maybe).min())) if maybe.size else best


def _track_sums(ref, p, pose, tau, dist, est, afc, net):
    """One pass over the log's rows (numba): the sums, maxima and counts compute_metrics reports,
    and the finite |tau + tau_d| pairs into `net` (2, n) wheel by wheel. A row counts for the
    track errors where P and its reference are finite, for the effort where its torques are too;
    the net torque and the estimate's error count wherever both wheels' values are finite."""
    n = p.shape[0]
    k = ke = m = ka = 0
    sx = sy = sp = sh = iae = se = sa = 0.0
    mx = my = mp = 0.0
    two_pi = 2.0 * math.pi
    for i in range(n):
        rx, ry, px, py = ref[i, 0], ref[i, 1], p[i, 0], p[i, 1]
        if math.isfinite(rx) and math.isfinite(ry) and math.isfinite(px) and math.isfinite(py):
            ex, ey = rx - px, ry - py
            ep = math.hypot(ex, ey)
            k += 1
            sx += ex * ex
            sy += ey * ey
            sp += ep * ep
            iae += ep
            mx = max(mx, abs(ex))
            my = max(my, abs(ey))
            mp = max(mp, ep)
            d = ((ref[i, 6] - pose[i, 2]) + math.pi) % two_pi - math.pi
            sh += d * d
            t0, t1 = tau[i, 0], tau[i, 1]
            if math.isfinite(t0) and math.isfinite(t1):
                ke += 1
                se += t0 * t0 + t1 * t1
        a, b = abs(tau[i, 0] + dist[i, 0]), abs(tau[i, 1] + dist[i, 1])
        if math.isfinite(a) and math.isfinite(b):
            net[0, m] = a
            net[1, m] = b
            m += 1
        if afc:
            e0, e1 = est[i, 0] - dist[i, 0], est[i, 1] - dist[i, 1]
            if math.isfinite(e0) and math.isfinite(e1):
                ka += 1
                sa += e0 * e0 + e1 * e1
    return k, sx, sy, sp, mx, my, mp, sh, iae, ke, se, m, ka, sa


def _path_sums(p):
    """(rows of P that are finite, the length of the polyline through them, the last one)."""
    k = 0
    length = lx = ly = 0.0
    for i in range(p.shape[0]):
        x, y = p[i, 0], p[i, 1]
        if math.isfinite(x) and math.isfinite(y):
            if k:
                length += math.hypot(x - lx, y - ly)
            lx, ly = x, y
            k += 1
    return k, length, lx, ly


_A = "float64[:, :]"  # any layout: the log's interleaved columns are strided views
_SIGNATURES = {"_track_sums": f"({', '.join([_A] * 6)}, boolean, {_A})", "_path_sums": f"({_A},)"}


@functools.cache
def _kernel(name: str) -> Callable[..., Any]:
    """A pass above, compiled (numba, cached beside this file) on first use: numpy would walk
    the interleaved full-rate log once per figure, and a 360 s run's metrics cost a tenth of a
    second that way, as much as the analytic plant's whole loop."""
    import numba

    return numba.njit(_SIGNATURES[name], cache=True, nogil=True)(globals()[name])


def _f64(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def _mean_root(total: float, count: int) -> float:
    return math.sqrt(total / count) if count else math.nan


def _track(ref: np.ndarray, p: np.ndarray, pose: np.ndarray, torque: np.ndarray,
           disturbance: np.ndarray, estimate: np.ndarray | None) -> tuple[tuple, np.ndarray]:
    """_track_sums over the log's columns (no estimate: no estimate's error), and the net
    torques of the rows where both wheels' are finite, (2, rows)."""
    cols = [_f64(a) for a in (ref, p, pose, torque, disturbance)]
    net = np.empty((2, len(cols[1])))
    with np.errstate(all="ignore"):
        sums = _kernel("_track_sums")(*cols, cols[0] if estimate is None else _f64(estimate),
                                      estimate is not None, net)
    pairs = sums[11]  # the finite net-torque pairs written into `net`
    return sums, net[:, :pairs]


def _net_stats(net: np.ndarray) -> tuple[float | None, float | None]:
    if not net.size:
        return None, None
    return float(np.percentile(net, 99)), float(net.max())


def net_torque_stats(torque: np.ndarray, disturbance: np.ndarray
                     ) -> tuple[float | None, float | None]:
    """(99th percentile, max) of |torque + disturbance| over the rows where both wheels' values
    are finite, both wheels pooled; None if there is none."""
    nan = np.full((len(torque), 8), np.nan)
    return _net_stats(_track(nan, nan[:, :2], nan[:, :3], torque, disturbance, None)[1])


def compute_metrics(ts: dict[str, np.ndarray], dt: float, collisions: int = 0,
                    clearance: Callable[[np.ndarray], np.ndarray] | None = None,
                    footprint: tuple[float, float, float] | None = None,
                    has_afc: bool = False) -> dict[str, Any]:
    (k, sx, sy, sp, mx, my, mp, sh, iae, ke, se, _, ka, sa), net = _track(
        ts["ref"], ts["p"], ts["pose"], ts["torque"], ts["disturbance"],
        ts["estimate"] if has_afc else None)
    m: dict[str, Any] = {
        "rms_x": _mean_root(sx, k), "rms_y": _mean_root(sy, k), "rms_pos": _mean_root(sp, k),
        "max_x": mx if k else math.nan, "max_y": my if k else math.nan,
        "max_pos": mp if k else math.nan,
        "rms_heading": _mean_root(sh, k),
        "iae_pos": iae * dt,
        "effort_rms": _mean_root(se, 2 * ke),
        "collisions": int(collisions),
        "min_clearance": None,
        "disturbance_estimate_rms": _mean_root(sa, 2 * ka) if has_afc else None,
    }
    if clearance is not None and footprint is not None:
        ok = slice(None) if k == len(ts["p"]) else _finite_rows(ts["p"], ts["ref"][:, :2])
        pose = ts["pose"][ok][:: max(1, int(round(0.01 / dt)))]  # every 10 ms is plenty
        m["min_clearance"] = min_footprint_clearance(clearance, pose, footprint)
    m["net_torque_p99"], m["net_torque_max"] = _net_stats(net)
    return m


def route_metrics(ts: dict[str, np.ndarray], reference: Any, status: str,
                  laser: Any = None) -> dict[str, Any]:
    """metrics.json's `replans` (re-planned paths taken up during the run), `goal_distance`
    (m from P at the end to the goal: where the reference ends, at its period; None for a run
    that did not finish) and `path_length` (m): `planned`, the reference's length before the
    run, and `driven`, the length of P's path (None for a run that did not finish), with `laser`
    the run's LaserRun (wmr_mj/laser_run.py) or None."""
    k, driven, lx, ly = _kernel("_path_sums")(_f64(ts["p"]))
    done = status == "ok" and k > 0
    goal = getattr(getattr(laser, "replanner", None), "goal", None)
    if goal is None:
        period = float(getattr(reference, "period", 0.0) or 0.0)
        goal = reference.tabulate(np.array([period]))[0, :2]
    length = getattr(reference, "length", None)
    out: dict[str, Any] = {
        "replans": int(laser.replans) if laser is not None else 0,
        "goal_distance": float(math.hypot(lx - goal[0], ly - goal[1])) if done else None,
        "path_length": {
            "planned": float(length) if length is not None else None,
            "driven": float(driven) if done else None},
    }
    if laser is not None:
        out["laser"] = laser.summary()
    return out
