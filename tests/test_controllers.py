import math

import numpy as np
import pytest

from wmr_mj.controllers.base import CONTROLLERS, make_controller
from wmr_mj.controllers.inertia import ConstantInertia, make_inertia
from wmr_mj.controllers.tracking import in_eigenvalue_range
from wmr_mj.errors import InputError
from wmr_mj.loop import run_loop
from wmr_mj.params import ReducedModel, robot_params
from wmr_mj.plants.analytic import AnalyticPlant
from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve
from wmr_mj.sensors import SENSOR_DEFAULTS, Sensors

P = robot_params()


def _run(**over):
    over.setdefault("trajectory.period", 360.0)  # the paper's speed on a part of the circle
    return run_scenario(resolve(overrides=over), None, rerun=False, progress=False)


def test_registry_has_the_three_schemes():
    assert {"pd", "afc", "pd-afc"} <= set(CONTROLLERS)
    with pytest.raises(InputError, match="controller.name"):
        make_controller("pid")


def test_pd_afc_rejects_the_paper_disturbance_on_the_ideal_model():
    # Over 20 s. The ratio shrinks on longer runs (about 23x at 360 s): the sampled AFC loop's
    # turning-mode bandwidth is about 1 rad/s, the disturbance's frequency, so the heading
    # swings and P drifts (docs/paper-mapping.md, "AFC bandwidth per mode").
    pd = _run(plant="analytic", **{"controller.name": "pd"}, duration=20.0)
    pdafc = _run(plant="analytic", **{"controller.name": "pd-afc"}, duration=20.0)
    ratio = pd["metrics"]["rms_pos"] / pdafc["metrics"]["rms_pos"]
    print(f"rms_pos PD {pd['metrics']['rms_pos']:.4g} m, PD-AFC {pdafc['metrics']['rms_pos']:.4g}"
          f" m: ratio {ratio:.0f}")
    assert pd["status"] == pdafc["status"] == "ok"
    assert ratio >= 100
    est = pdafc["metrics"]["disturbance_estimate_rms"]
    assert est is not None and math.isfinite(est)
    assert pd["metrics"]["disturbance_estimate_rms"] is None


def test_pd_afc_tracks_a_circle_within_1_cm_on_the_ideal_model():
    r = _run(plant="analytic", **{"disturbance.name": "none"}, duration=60.0)
    assert r["status"] == "ok"
    assert r["metrics"]["rms_pos"] < 0.01


def test_pd_afc_tracks_a_circle_within_2_cm_on_mujoco():
    r = _run(plant="mujoco", **{"disturbance.name": "none"}, duration=20.0)
    assert r["status"] == "ok"
    assert r["metrics"]["rms_pos"] < 0.02
    assert r["metrics"]["collisions"] == 0


@pytest.mark.parametrize("name", ["pd", "afc", "pd-afc"])
def test_mujoco_with_the_paper_disturbance_diverges_within_milliseconds(name):
    # 10 kN m is some 850 times what a wheel's friction passes: the robot is thrown and MuJoCo's
    # accelerations blow up within a few steps, whatever the controller (docs/paper-mapping.md).
    r = _run(plant="mujoco", duration=0.2, **{"controller.name": name})
    bad_step, joint = 4, "the right drive wheel (joint wheel_right, DOF 6)"
    assert r["status"] == "diverged"
    assert r["diverged_at"] == bad_step * 0.001 and r["timing"]["steps"] == bad_step
    assert joint in r["reason"] and f"Time = {bad_step * 0.001:.4f}." in r["reason"]
    assert r["reason"].startswith("the disturbance reached 10000 N m on a wheel")
    assert all(v is None for k, v in r["metrics"].items() if k != "collisions")
    assert r["before_divergence"]["span_s"] == pytest.approx([0.0, bad_step * 0.001])


def _afc_at_rest(inertia: float, steps: int = 3000) -> np.ndarray:
    """The AFC loop alone, robot held on a reference at rest, a common-mode disturbance.

    In the common (straight-line) mode the ideal model is a pure inertia M_s (the smaller
    eigen-inertia of Mbar) and the turning mode is not excited, so the sampled recursion
    tau_k = tau_ref + (1 - IN/M_s) tau_{k-1} - (IN/M_s) D converges iff 0 < IN/M_s < 2."""
    dt = 0.001
    plant = AnalyticPlant(P, dt=dt)
    ctrl = make_controller("afc", params=P, inertia=ConstantInertia(inertia, inertia), dt=dt)
    t = np.arange(steps) * dt
    ref = np.zeros((steps, 8))
    ref[:, 0] = P.d  # P of a robot at the origin with heading 0
    dist = np.column_stack([50.0 * np.sin(t), 50.0 * np.sin(t)])
    res = run_loop(plant, ctrl, ref, dist, Sensors(SENSOR_DEFAULTS, steps, 0), steps)
    return res.estimate[: res.steps - 1] - dist[: res.steps - 1]


def test_afc_recursion_stability_bound():
    m_s = ReducedModel(P).eigen_inertias[0]
    inside = _afc_at_rest(1.8 * m_s)
    outside = _afc_at_rest(2.2 * m_s, steps=400)
    # Inside: the estimate locks on; its error stays below the one-step lag A w dt (50 N m,
    # 1 rad/s, 1 ms) throughout, and the disturbance is cancelled, not merely bounded.
    assert np.isfinite(inside).all() and len(inside) == 2999
    assert np.abs(inside).max() < 50.0 * 1.0 * 0.001
    # Outside: every step of the 400 runs (1e30 is far from the plant's 1e150 bound), and the
    # error grows geometrically by |1 - IN/M_s| = 1.2 a step once the transient has passed.
    assert np.isfinite(outside).all() and len(outside) == 399
    e = np.abs(outside[:, 0])
    np.testing.assert_allclose(e[101:] / e[100:-1], 1.2, rtol=1e-6)
    assert e[-1] > 1e25 * e[5]


def test_same_scenario_and_seed_give_identical_metrics():
    over = {"plant": "mujoco", "duration": 2.0, "disturbance.name": "none",
            "sensors.accel_noise_std": 0.5, "seed": 7}
    a, b = _run(**over), _run(**over)
    assert a["metrics"] == b["metrics"]
    c = _run(**{**over, "seed": 8})
    assert c["metrics"] != a["metrics"]


class _SteppedInertia:
    """An IN that jumps each step, as the fuzzy IN does between 0.14 and 0.34 at phi = +-pi."""

    def __init__(self) -> None:
        self.k = 0

    def estimate(self, phi: float) -> tuple[float, float]:
        self.k += 1
        return (0.14, 0.34) if self.k % 2 else (0.34, 0.14)


def test_afc_estimate_pairs_each_measurement_with_the_in_in_force_when_it_was_made():
    dt = 0.001
    plant = AnalyticPlant(P, dt=dt)
    ctrl = make_controller("pd-afc", params=P, inertia=_SteppedInertia(), dt=dt)
    o = plant.obs
    ref = [P.d, 0.0, 0.1, 0.0, 0.5, 0.2]  # P accelerating: the torques are not zero
    prev, unpaired = None, []
    for _ in range(6):
        ar, al, tr, tl = o.ar, o.al, o.tr, o.tl  # of the step just taken
        tau = ctrl.step(o, ref)
        if prev is not None:
            assert (ctrl.estimate_r, ctrl.estimate_l) == (prev[0] * ar - tr, prev[1] * al - tl)
            unpaired.append((ctrl.estimate_r, ctrl.inertia_r * ar - tr))
        prev = (ctrl.inertia_r, ctrl.inertia_l)
        plant.step(*tau, 0.0, 0.0)
    # The IN did jump, and this step's IN would have given another estimate.
    assert all(e != pytest.approx(u, rel=1e-3) for e, u in unpaired)


def _eigen_range_by_hand(response, inertia, coupling):
    """in_eigenvalue_range written out heading by heading, the 2x2 eigenvalues in closed form."""
    headings = getattr(inertia, "table_phi", None)
    if headings is None:
        headings = [-math.pi + 2.0 * math.pi * k / 1024 for k in range(1025)]
    lo, hi = math.inf, -math.inf
    a = np.reshape(response, (2, 2))
    for phi in headings:
        inr, inl = inertia.estimate(float(phi))
        g = np.array([[inr, coupling], [coupling, inl]]) @ a
        tr, det = g[0, 0] + g[1, 1], g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
        root = math.sqrt(max(tr * tr / 4 - det, 0.0))
        lo, hi = min(lo, tr / 2 - root), max(hi, tr / 2 + root)
    return lo, hi


class _TurningInertia:
    """A third party's estimator: no table, an IN that depends on the heading."""

    def estimate(self, phi: float) -> tuple[float, float]:
        return 0.2 + 0.1 * math.cos(phi), 0.25 - 0.05 * math.sin(phi)


@pytest.mark.parametrize("make", [
    lambda: make_inertia({"kind": "fuzzy"}),
    lambda: make_inertia({"kind": "fuzzy", "scale": 0.5}),
    lambda: ConstantInertia(0.2, 0.3),
    lambda: make_inertia({"kind": "model"}, params=P),
    _TurningInertia,
], ids=["fuzzy", "fuzzy-half", "constant", "model", "third-party"])
def test_in_eigenvalue_range_matches_the_eigenvalues_heading_by_heading(make):
    rng = np.random.default_rng(3)
    for _ in range(3):
        inertia = make()  # a fresh estimator each time: a batch's runs each build their own
        response = rng.uniform(-20.0, 20.0, 4)
        response[1] = response[2]  # symmetric, as the plants' are
        coupling = float(getattr(inertia, "coupling", 0.0))
        got = in_eigenvalue_range(response, inertia, coupling)
        np.testing.assert_allclose(got, _eigen_range_by_hand(response, inertia, coupling),
                                   rtol=1e-9, atol=1e-12)


def test_in_eigenvalue_range_follows_a_changed_table():
    # Kept estimates are per table: another scale is another table, never the first one's.
    response = (8.0, -2.0, -2.0, 8.0)
    one = in_eigenvalue_range(response, make_inertia({"kind": "fuzzy"}))
    two = in_eigenvalue_range(response, make_inertia({"kind": "fuzzy", "scale": 2.0}))
    assert two == pytest.approx((2.0 * one[0], 2.0 * one[1]), rel=1e-12)
