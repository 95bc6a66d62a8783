"""Metrics beyond the contract's keys: the net wheel torque, at the full rate."""

import math

import numpy as np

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
