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

import math
from collections.abc import Callable
from typing import Any

import numpy as np

METRIC_KEYS = ("rms_x", "rms_y", "rms_pos", "max_x", "max_y", "max_pos", "rms_heading",
               "iae_pos", "effort_rms", "collisions", "min_clearance",
               "disturbance_estimate_rms")


def _rms(a: np.ndarray) -> float:
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def _finite_rows(*arrays: np.ndarray) -> np.ndarray | slice:
    """The rows in which every array is finite: slice(None) when all of them are (the common
    case), else a boolean mask.

    Whole-array tests first: per-row tests and masked copies of the interleaved full-rate log
    cost about 0.1 s for 360 s, and a slice selects the same values in the same order."""
    if all(np.isfinite(a).all() for a in arrays):
        return slice(None)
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


def net_torque_stats(torque: np.ndarray, disturbance: np.ndarray
                     ) -> tuple[float | None, float | None]:
    """(99th percentile, max) of |torque + disturbance| over the finite rows; None if none."""
    # Wheel by wheel, into a (wheels, n) array: the log's columns are interleaved, and numpy
    # walks a (n, 2) view two elements at a time (twice as slow over 360k rows).
    net = np.empty((torque.shape[1], len(torque)))
    with np.errstate(over="ignore", invalid="ignore"):
        for c in range(torque.shape[1]):
            np.add(torque[:, c], disturbance[:, c], out=net[c])
            np.abs(net[c], out=net[c])
    if not np.isfinite(net).all():
        net = net[:, np.isfinite(net).all(axis=0)]
    if not net.size:
        return None, None
    return float(np.percentile(net, 99)), float(net.max())


def compute_metrics(ts: dict[str, np.ndarray], dt: float, collisions: int = 0,
                    clearance: Callable[[np.ndarray], np.ndarray] | None = None,
                    footprint: tuple[float, float, float] | None = None,
                    has_afc: bool = False) -> dict[str, Any]:
    ok = _finite_rows(ts["p"], ts["ref"][:, :2])
    err = ts["ref"][ok, :2] - ts["p"][ok]
    e_pos = np.hypot(err[:, 0], err[:, 1])
    dphi = ts["ref"][ok, 6] - ts["pose"][ok, 2]
    dphi = (dphi + np.pi) % (2 * np.pi) - np.pi
    tau = ts["torque"][ok]
    m: dict[str, Any] = {
        "rms_x": _rms(err[:, 0]), "rms_y": _rms(err[:, 1]), "rms_pos": _rms(e_pos),
        "max_x": float(np.abs(err[:, 0]).max()) if err.size else math.nan,
        "max_y": float(np.abs(err[:, 1]).max()) if err.size else math.nan,
        "max_pos": float(e_pos.max()) if e_pos.size else math.nan,
        "rms_heading": _rms(dphi),
        "iae_pos": float(e_pos.sum() * dt),
        "effort_rms": _rms(tau[_finite_rows(tau)]),
        "collisions": int(collisions),
        "min_clearance": None,
        "disturbance_estimate_rms": None,
    }
    if clearance is not None and footprint is not None:
        pose = ts["pose"][ok][:: max(1, int(round(0.01 / dt)))]  # every 10 ms is plenty
        m["min_clearance"] = min_footprint_clearance(clearance, pose, footprint)
    m["net_torque_p99"], m["net_torque_max"] = net_torque_stats(ts["torque"],
                                                                ts["disturbance"])
    if has_afc:
        e = ts["estimate"] - ts["disturbance"]
        e = e[_finite_rows(e)]
        m["disturbance_estimate_rms"] = _rms(e)
    return m


def route_metrics(ts: dict[str, np.ndarray], reference: Any, status: str,
                  laser: Any = None) -> dict[str, Any]:
    """metrics.json's `replans` (re-planned paths taken up during the run), `goal_distance`
    (m from P at the end to the goal: where the reference ends, at its period; None for a run
    that did not finish) and `path_length` (m): `planned`, the reference's length before the
    run, and `driven`, the length of P's path (None for a run that did not finish), with `laser`
    the run's LaserRun (wmr_mj/laser_run.py) or None."""
    p = ts["p"]
    ok = _finite_rows(p)
    pts = p[ok]
    done = status == "ok" and len(pts) > 0
    goal = getattr(getattr(laser, "replanner", None), "goal", None)
    if goal is None:
        period = float(getattr(reference, "period", 0.0) or 0.0)
        goal = reference.tabulate(np.array([period]))[0, :2]
    length = getattr(reference, "length", None)
    out: dict[str, Any] = {
        "replans": int(laser.replans) if laser is not None else 0,
        "goal_distance": float(np.hypot(*(pts[-1] - goal))) if done else None,
        "path_length": {
            "planned": float(length) if length is not None else None,
            "driven": float(np.hypot(*np.diff(pts, axis=0).T).sum()) if done else None},
    }
    if laser is not None:
        out["laser"] = laser.summary()
    return out
