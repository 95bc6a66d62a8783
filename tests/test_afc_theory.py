"""The AFC loop's theory, tested on the real controller: the algebraic loop cancels any
disturbance for any positive IN (on a toy plant with nothing else in it, then on MuJoCo), and
the sampled loop's stability bound on the eigenvalues of IN Mbar^-1 holds on the analytic
plant where the theory says it does."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from wmr_mj.build import build, initial_state
from wmr_mj.controllers.base import make_controller
from wmr_mj.controllers.inertia import ConstantInertia, ModelInertia, make_inertia, switch_kind
from wmr_mj.errors import InputError
from wmr_mj.loop import run_loop
from wmr_mj.params import ReducedModel, robot_params
from wmr_mj.plants.base import RESPONSE_SIZE, Observation
from wmr_mj.scenario import resolve
from wmr_mj.sensors import SENSOR_DEFAULTS, Sensors
from wmr_mj.trajectories.registry import make_reference

P = robot_params()


class OneWheelToys:
    """Each wheel its own one-wheel plant J theta'' = tau + D(t), nothing else: no coupling,
    no Coriolis; the pose of A follows the wheel speeds by the kinematics of Eqs. 1-2 (Euler).
    Its acceleration response is exact: (tau + D) / J."""

    name = "toy"

    def __init__(self, j: float, dt: float) -> None:
        self.j, self.dt = j, dt
        self.obs = Observation()
        self.response = [math.nan] * RESPONSE_SIZE

    def reset(self, x: float, y: float, phi: float, wr: float = 0.0, wl: float = 0.0) -> None:
        o = self.obs
        o.t, o.x, o.y, o.phi, o.wr, o.wl = 0.0, x, y, phi, wr, wl
        o.ar = o.al = o.tr = o.tl = 0.0
        o.px, o.py = x + P.d * math.cos(phi), y + P.d * math.sin(phi)

    def respond(self, dist_r: float, dist_l: float) -> None:
        inv = 1.0 / self.j
        self.response[:] = (inv, 0.0, 0.0, inv, dist_r * inv, dist_l * inv, 0.0, 0.0)

    def step(self, tau_r: float, tau_l: float, dist_r: float, dist_l: float) -> None:
        o, h = self.obs, self.dt
        o.ar, o.al = (tau_r + dist_r) / self.j, (tau_l + dist_l) / self.j
        v, w = P.r * (o.wr + o.wl) / 2, P.r * (o.wr - o.wl) / (2 * P.b)
        o.x += h * v * math.cos(o.phi)
        o.y += h * v * math.sin(o.phi)
        o.phi += h * w
        o.wr += h * o.ar
        o.wl += h * o.al
        o.px, o.py = o.x + P.d * math.cos(o.phi), o.y + P.d * math.sin(o.phi)
        o.t += h
        o.tr, o.tl = tau_r, tau_l

    step_responded = step

    def health(self) -> str | None:
        return None if self.obs.is_finite() else "non-finite state"

    @property
    def env_contacts(self) -> int:
        return 0


def _toy_run(j: float, inertia: float, dist: np.ndarray, afc_loop: str, n: int = 2000):
    dt = 0.001
    t = np.arange(n) * dt
    ref = make_reference({"name": "circle", "radius": 5.0, "period": 360.0}).tabulate(t)
    plant = OneWheelToys(j, dt)
    plant.reset(*initial_state(ref[0], P))
    ctrl = make_controller("pd-afc", params=P, inertia=ConstantInertia(inertia, inertia), dt=dt,
                           afc_loop=afc_loop)
    sensors = Sensors(SENSOR_DEFAULTS, n, 0)
    return run_loop(plant, ctrl, ref, dist, sensors, n, max_error=1e6)


def _disturbances(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    t = np.arange(n) * 0.001
    return {
        "none": np.zeros((n, 2)),
        "paper": 1e4 * np.c_[np.sin(t), np.cos(t)],
        "random": 1e3 * rng.standard_normal((n, 2)),
        "steps": np.where((t > 0.3)[:, None], [[-5e3, 2e4]], [[0.0, 0.0]]),
    }


def test_the_algebraic_loop_cancels_any_disturbance_for_any_positive_in():
    j, n = 0.5, 2000
    dists = _disturbances(n)
    free = _toy_run(j, j, dists["none"], "algebraic", n)
    assert free.status == "ok"
    scale = np.abs(free.log[:, 1:8]).max()
    for name, d in dists.items():
        for inertia in (1e-3 * j, j, 1e3 * j):
            res = _toy_run(j, inertia, d, "algebraic", n)
            assert res.status == "ok", (name, inertia)
            # Poses and wheel speeds as if there were no disturbance, whatever IN is: the
            # wheels do the outer loop's accelerations exactly (to rounding, which grows with
            # the disturbance: eps |D| / J a step).
            np.testing.assert_allclose(res.log[:, 1:8], free.log[:, 1:8], rtol=0,
                                       atol=1e-9 * scale, err_msg=f"{name}, IN = {inertia}")
            # The estimate is of the same step: IN a - tau, which with IN = J is D itself.
            if inertia == j:
                np.testing.assert_allclose(res.estimate, d, rtol=0, atol=1e-8 * (1 + abs(d).max()))
    # The sampled loop on the same toy: the disturbance leaks through (one step's change of
    # it), and with IN/J = 1000 > 2 the recursion diverges.
    leaky = _toy_run(j, j, dists["paper"], "sampled", n)
    assert leaky.status == "ok"
    assert np.abs(leaky.log[:, 1:3] - free.log[:, 1:3]).max() > 1e-3
    assert _toy_run(j, 1e3 * j, dists["paper"], "sampled", n).status == "diverged"


def _analytic(scale: float, predict: str = "none", duration: float = 1.0, **over):
    sc = resolve(overrides={"plant": "analytic", "duration": duration, "trajectory.period": 360.0,
                            "controller.inertia.kind": "model", "controller.inertia.scale": scale,
                            "controller.afc_predict": predict, "divergence.max_error": 1e6,
                            **over})
    parts = build(sc)
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors, parts.n,
                   max_error=1e6)
    return parts, res


@pytest.mark.parametrize("predict, bound", [("none", 2.0), ("linear", 4.0 / 3.0)])
def test_the_matrix_in_stability_bound_holds_on_the_analytic_plant(predict, bound, capsys):
    # IN = s Mbar: IN Mbar^-1 = s in both modes, so the bound is on s itself.
    inside_parts, inside = _analytic(0.97 * bound, predict)
    assert "warning" not in capsys.readouterr().err
    _, outside = _analytic(1.03 * bound, predict)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "outside (0, " in err[0] and f"{1.03 * bound:.4g}" in err[0]
    assert inside.status == "ok"
    # Inside, the estimate locks on to the disturbance (to its change over a step or two).
    e = np.abs(inside.estimate[-500:-1] - inside_parts.dist[-500:-1])  # the last: none
    assert np.isfinite(e).all() and e.max() < 50.0
    # Outside, the estimate's error grows by |root| > 1 a step until the run ends.
    assert outside.status == "diverged"


def test_the_model_in_is_the_reduced_inertia_matrix():
    m = ReducedModel(P).M
    est = ModelInertia(P, 1.5)
    assert est.matrix == ((1.5 * m[0][0], 1.5 * m[0][1]), (1.5 * m[1][0], 1.5 * m[1][1]))
    assert est.estimate(2.0) == (1.5 * m[0][0], 1.5 * m[1][1])
    assert make_inertia(est.spec(), params=P).matrix == est.matrix
    with pytest.raises(InputError, match="controller.inertia.value"):
        make_inertia({"kind": "model", "value": 0.2}, params=P)
    with pytest.raises(InputError, match="controller.inertia.scale"):
        make_inertia({"kind": "model", "scale": -1.0}, params=P)
    assert switch_kind({"kind": "fuzzy", "scale": 2.0, "mf": {}}, "model") == {
        "kind": "model", "scale": 2.0}
    # The robot's own parameters: a heavier robot, a larger IN.
    heavy = robot_params({"m": 72.0})
    assert ModelInertia(heavy).matrix[0][0] > est.matrix[0][0] / 1.5


def test_model_in_with_prediction_tracks_where_the_sampled_loop_cannot():
    # The readings of docs/paper-mapping.md over 20 s of the paper's circle: metres for the
    # sampled loop with the model IN, millimetres with the one-step prediction, nothing
    # measurable algebraically.
    rms = {}
    for name, over in {"sampled": {}, "linear": {"controller.afc_predict": "linear"},
                       "algebraic": {"controller.afc_loop": "algebraic",
                                     "controller.inertia.kind": "fuzzy"}}.items():
        sc = resolve(overrides={"plant": "analytic", "duration": 20.0, "trajectory.period": 360.0,
                                "controller.inertia.kind": "model", **over})
        parts = build(sc)
        res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                       parts.n)
        assert res.status == "ok"
        e = np.hypot(*(parts.ref[:, :2] - res.log[:, 1:3]).T)
        rms[name] = float(np.sqrt(np.mean(e**2)))
    assert rms["sampled"] > 1.0
    assert rms["linear"] < 0.01
    assert rms["algebraic"] < 1e-4


def test_the_algebraic_loop_cancels_the_paper_disturbance_on_mujoco():
    logs = {}
    for dist in ("none", "paper"):
        parts = build(resolve(overrides={"plant": "mujoco", "duration": 0.5,
                                         "trajectory.period": 360.0, "disturbance.name": dist,
                                         "controller.afc_loop": "algebraic"}))
        res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                       parts.n)
        assert res.status == "ok"
        logs[dist] = res.log
    # 10 kN m on the wheel hinges, and P where it is without it (the motor on the same hinge
    # takes it all, solved from MuJoCo's own response within each step).
    assert np.abs(logs["paper"][:, 1:3] - logs["none"][:, 1:3]).max() < 1e-9
    assert np.abs(logs["paper"][:, 8:10]).max() > 5e3


@pytest.mark.parametrize("over, field", [
    ({"controller.afc_loop": "closed"}, "controller.afc_loop"),
    ({"controller.afc_predict": "quadratic"}, "controller.afc_predict"),
    ({"controller.afc_loop": "algebraic", "sensors.accel_noise_std": 0.1},
     "sensors.accel_noise_std"),
    ({"controller.afc_loop": "algebraic", "sensors.torque_bias": 0.1}, "sensors.torque_bias"),
])
def test_afc_loop_options_are_refused_where_they_cannot_hold(over, field):
    with pytest.raises(InputError) as e:
        resolve(overrides=over)
    assert e.value.field == field
    # pd has no AFC loop: the option is accepted and changes nothing.
    if "sensors.torque_bias" in over:
        resolve(overrides={**over, "controller.name": "pd"})


@pytest.mark.parametrize("kw, field", [
    ({"accel_filter_hz": 20.0}, "controller.accel_filter_hz"),
    ({"afc_predict": "linear"}, "controller.afc_predict"),
])
def test_the_algebraic_loop_refuses_what_would_break_it(kw, field):
    # The controller itself, built without a scenario, as resolve() does with one.
    with pytest.raises(InputError) as e:
        make_controller("pd-afc", params=P, inertia=ConstantInertia(0.2, 0.2), dt=0.001,
                        afc_loop="algebraic", **kw)
    assert e.value.field == field
    with pytest.raises(InputError) as e:
        resolve(overrides={"controller.afc_loop": "algebraic",
                           f"controller.{next(iter(kw))}": next(iter(kw.values()))})
    assert e.value.field == field


def test_the_cli_refuses_a_bad_afc_loop_in_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "wmr_mj.cli", "run", "--plant", "analytic",
                        "--duration", "0.01", "--out", str(tmp_path / "r"), "--no-rerun",
                        "--set", "controller.afc_loop=algebraic",
                        "--set", "controller.accel_filter_hz=10"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.accel_filter_hz" in lines[0]
    assert "Traceback" not in p.stderr
