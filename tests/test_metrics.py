"""Metrics beyond the contract's keys: the net wheel torque, at the full rate."""

import math

import numpy as np
import pytest

from wmr_mj.metrics import METRIC_KEYS, compute_metrics, net_torque_stats


def _ts(n: int = 1000) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    ref = np.zeros((n, 8))
    ref[:, 0] = t
    return {"t": t, "ref": ref, "p": ref[:, :2].copy(), "pose": np.zeros((n, 3)),
            "torque": np.column_stack([np.sin(t), -np.sin(t)]),
            "disturbance": np.column_stack([np.cos(t), np.cos(t)]),
            "estimate": np.full((n, 2), np.nan)}


def test_net_torque_stats_pool_both_wheels_and_skip_non_finite_rows():
    tau = np.array([[1.0, -2.0], [0.5, 0.5], [np.nan, 1.0], [3.0, 0.0]])
    dist = np.array([[0.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [-7.0, 0.0]])
    p99, peak = net_torque_stats(tau, dist)
    net = np.abs(tau + dist)[[0, 1, 3]]
    assert peak == 4.0 and p99 == float(np.percentile(net, 99))
    assert net_torque_stats(np.full((3, 2), np.nan), np.zeros((3, 2))) == (None, None)


def test_a_single_step_peak_is_in_the_metrics():
    ts = _ts()
    ts["disturbance"][7, 1] = 500.0  # one control step: a decimated file would miss it
    m = compute_metrics(ts, 1e-3)
    assert m["net_torque_max"] == abs(ts["torque"][7, 1] + 500.0)
    assert math.isfinite(m["net_torque_p99"]) and m["net_torque_p99"] < 2.0
    assert set(METRIC_KEYS) <= set(m) and "net_torque_max" not in METRIC_KEYS


def test_rows_past_a_divergence_do_not_count():
    ts = _ts()
    ts["p"] = ts["p"] + 0.01 * np.sin(ts["t"])[:, None]
    full = compute_metrics(ts, 1e-3)
    head = compute_metrics({k: v[:600] for k, v in ts.items()}, 1e-3)
    for k in ("p", "pose", "torque", "disturbance"):
        ts[k] = ts[k].copy()
        ts[k][600:] = np.nan
    cut = compute_metrics(ts, 1e-3)
    assert cut == head and cut != full


def test_min_clearance_equals_every_outline_point_on_a_map_of_many_shapes():
    """The pruned minimum is the brute-force minimum over every outline point, to the bit, for
    poses that graze, clear and enter obstacles of the factory map and the roundabout."""
    from wmr_mj.environment.maps import builtin_map
    from wmr_mj.environment.roundabout import Roundabout
    from wmr_mj.metrics import footprint_points, min_footprint_clearance

    rng = np.random.default_rng(3)
    footprint = (0.2, 1.7, 0.3)
    for distance in (builtin_map("factory").distance, Roundabout().distance):
        for spread in (0.3, 3.0, 12.0):
            centre = rng.uniform(-5, 5, 2)
            pose = np.column_stack([centre + rng.normal(0, spread, (500, 2)),
                                    rng.uniform(-np.pi, np.pi, 500)])
            brute = float(distance(footprint_points(pose, *footprint).reshape(-1, 2)).min())
            assert min_footprint_clearance(distance, pose, footprint) == brute
        # A smooth drive past the shapes: most poses are left out, the minimum is the same.
        t = np.linspace(0.0, 2 * np.pi, 4001)
        pose = np.column_stack([6 * np.cos(t), 4 * np.sin(t), t + np.pi / 2])
        brute = float(distance(footprint_points(pose, *footprint).reshape(-1, 2)).min())
        assert min_footprint_clearance(distance, pose, footprint) == brute
    assert min_footprint_clearance(distance, np.zeros((0, 3)), footprint) is None


def _numpy_metrics(ts: dict[str, np.ndarray], dt: float) -> dict[str, float]:
    """The figures as numpy computes them, column by column over the finite rows: the oracle of
    the one-pass kernel."""
    ok = np.isfinite(ts["p"]).all(axis=1) & np.isfinite(ts["ref"][:, :2]).all(axis=1)
    err = ts["ref"][ok, :2] - ts["p"][ok]
    e_pos = np.hypot(err[:, 0], err[:, 1])
    with np.errstate(invalid="ignore"):  # the heading's infinities: NaN, as in the kernel
        dphi = (ts["ref"][ok, 6] - ts["pose"][ok, 2] + np.pi) % (2 * np.pi) - np.pi
    tau = ts["torque"][ok]
    tau = tau[np.isfinite(tau).all(axis=1)]
    est = ts["estimate"] - ts["disturbance"]
    est = est[np.isfinite(est).all(axis=1)]
    net = np.abs(ts["torque"] + ts["disturbance"])
    net = net[np.isfinite(net).all(axis=1)]

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a * a)))

    return {"rms_x": rms(err[:, 0]), "rms_y": rms(err[:, 1]), "rms_pos": rms(e_pos),
            "max_x": float(np.abs(err[:, 0]).max()), "max_y": float(np.abs(err[:, 1]).max()),
            "max_pos": float(e_pos.max()), "rms_heading": rms(dphi),
            "iae_pos": float(e_pos.sum() * dt), "effort_rms": rms(tau),
            "disturbance_estimate_rms": rms(est), "net_torque_p99": float(np.percentile(net, 99)),
            "net_torque_max": float(net.max())}


def test_the_one_pass_metrics_are_numpys_over_the_finite_rows():
    """Over a log whose columns go non-finite at different rows, in strided views of one
    interleaved array as the loop's log is: every figure is numpy's, to rounding."""
    rng = np.random.default_rng(5)
    n = 5000
    log = rng.normal(0.0, 3.0, (n, 24))
    for col, rows in ((0, [3, 40]), (9, [41]), (12, [7, 4000]), (16, [100]), (20, [9]),
                      (21, [2])):
        log[rows, col] = rng.choice([np.nan, np.inf, -np.inf], len(rows))
    ts = {"t": np.arange(n) * 1e-3, "ref": log[:, 0:8], "p": log[:, 8:10],
          "pose": log[:, 10:13], "torque": log[:, 13:15], "disturbance": log[:, 15:17],
          "estimate": log[:, 20:22]}
    got = compute_metrics(ts, 1e-3, has_afc=True)
    assert math.isnan(got["rms_heading"])  # a heading that is not finite where P is
    for key, want in _numpy_metrics(ts, 1e-3).items():
        assert got[key] == pytest.approx(want, rel=1e-12, abs=0.0, nan_ok=True), key
    assert compute_metrics(ts, 1e-3)["disturbance_estimate_rms"] is None


def test_route_metrics_skip_non_finite_rows_of_p():
    from wmr_mj.metrics import route_metrics

    class Line:
        period, length = 1.0, 3.0

        def tabulate(self, t: np.ndarray) -> np.ndarray:
            return np.array([[3.0, 4.0, 0, 0, 0, 0, 0, 0]])

    p = np.array([[0.0, 0.0], [np.nan, 1.0], [3.0, 4.0], [6.0, 8.0], [np.inf, 0.0]])
    got = route_metrics({"p": p}, Line(), "ok")
    assert got["path_length"] == {"planned": 3.0, "driven": 10.0}
    assert got["goal_distance"] == 5.0
    assert route_metrics({"p": p}, Line(), "diverged")["goal_distance"] is None
