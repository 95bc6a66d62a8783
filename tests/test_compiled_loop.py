"""The compiled loop against the Python loop: the same run gives the same bits, whichever way
it ends; runs the kernels do not cover fall back to Python."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_mj.build import build
from wmr_mj.compiled_loop import OBS, compile_loop
from wmr_mj.controllers.kinematics import wheel_accelerations
from wmr_mj.controllers.tracking import TrackingController
from wmr_mj.loop import run_loop
from wmr_mj.scenario import resolve
from wmr_mj.schema import AL, AR, ESTIMATE_L, ESTIMATE_R, PHI, PX, PY, TL, TR, WL, WR

_SLOW_CIRCLE = {"trajectory.period": 360.0}  # the paper's lap, as the default

CASES = {
    "mujoco-pd-afc-noise": {"plant": "mujoco", "disturbance.name": "none", "duration": 1.0,
                            "sensors.accel_noise_std": 0.01, "sensors.torque_bias": 0.1,
                            **_SLOW_CIRCLE},
    "mujoco-position-filter": {"plant": "mujoco", "disturbance.name": "none", "duration": 1.0,
                               "controller.form": "position",
                               "controller.accel_filter_hz": 20.0,
                               "controller.inertia.kind": "constant",
                               "controller.inertia.value": [0.2, 0.3],
                               "trajectory.name": "leaf", **_SLOW_CIRCLE},
    "mujoco-paper-diverges": {"plant": "mujoco", "controller.name": "afc", "duration": 0.5},
    "mujoco-max-error": {"plant": "mujoco", "controller.name": "pd", "disturbance.name": "none",
                         "duration": 1.0, "divergence.max_error": 1e-4},
    "analytic-pd-paper": {"plant": "analytic", "controller.name": "pd", "duration": 2.0},
    # Non-finite at once, then finite but beyond the analytic plant's 1e150 bound (amplitudes
    # past the scenario's bounds, set on the disturbance table: DIST_SCALE).
    "analytic-nonfinite-diverges": {"plant": "analytic", "duration": 0.2},
    "analytic-beyond-diverges": {"plant": "analytic", "duration": 0.2},
    "analytic-afc-noise": {"plant": "analytic", "controller.name": "afc", "duration": 2.0,
                           "sensors.accel_noise_std": 0.01, "sensors.torque_noise_std": 0.1},
    # The AFC loop's options: closed algebraically, the model IN, the linear prediction.
    "analytic-algebraic-paper": {"plant": "analytic", "controller.afc_loop": "algebraic",
                                 "duration": 2.0, **_SLOW_CIRCLE},
    "analytic-model-linear-paper": {"plant": "analytic", "controller.inertia.kind": "model",
                                    "controller.afc_predict": "linear", "duration": 2.0,
                                    "sensors.torque_bias": 0.1, **_SLOW_CIRCLE},
    "analytic-algebraic-nonfinite-diverges": {"plant": "analytic", "duration": 0.2,
                                              "controller.afc_loop": "algebraic"},
    # Its first step takes Newton iterations (the disturbance alone makes a wheel slip).
    "mujoco-algebraic-paper": {"plant": "mujoco", "controller.afc_loop": "algebraic",
                               "duration": 0.5, **_SLOW_CIRCLE},
    # MuJoCo's soft contacts make its turning response ~12x Mbar^-1's: IN = Mbar is outside
    # the sampled loop's bound there (docs/paper-mapping.md).
    "mujoco-model-linear-diverges": {"plant": "mujoco", "disturbance.name": "none",
                                     "duration": 1.0, "controller.inertia.kind": "model",
                                     "controller.afc_predict": "linear", **_SLOW_CIRCLE},
    "mujoco-model-scaled-linear": {"plant": "mujoco", "disturbance.amplitude": 1.0,
                                   "duration": 1.0, "controller.inertia.kind": "model",
                                   "controller.inertia.scale": 0.05,
                                   "controller.afc_predict": "linear", **_SLOW_CIRCLE},
    # A lap in 1 s asks more than friction gives: no torques solve the algebraic loop.
    "mujoco-algebraic-unsolved-diverges": {"plant": "mujoco", "disturbance.name": "none",
                                           "controller.afc_loop": "algebraic", "duration": 0.1,
                                           "trajectory.period": 1.0},
}


# The loops must agree on any disturbance a plant is given, beyond what a scenario may ask for
# (its amplitude is bounded): these cases scale the paper's 10 kN m table after the build.
DIST_SCALE = {"analytic-nonfinite-diverges": 1e296, "analytic-beyond-diverges": 1e116,
              "analytic-algebraic-nonfinite-diverges": 1e296}


def _run(overrides: dict, compiled: bool, **kw):
    parts = build(resolve(overrides=overrides))
    name = next((k for k, v in CASES.items() if v is overrides), None)
    parts.dist *= DIST_SCALE.get(name, 1.0)
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                   parts.n, max_error=float(parts.scenario["divergence"]["max_error"]),
                   compiled=compiled, **kw)
    return parts, res


def _same(a, b) -> None:
    (pa, ra), (pb, rb) = a, b
    assert np.array_equal(ra.log, rb.log, equal_nan=True)
    assert np.array_equal(ra.estimate, rb.estimate, equal_nan=True)
    assert (ra.status, ra.reason, ra.diverged_at, ra.steps) == (
        rb.status, rb.reason, rb.diverged_at, rb.steps)
    # After the run the objects read as the Python loop leaves them.
    oa, ob = pa.plant.obs.as_dict(), pb.plant.obs.as_dict()
    assert oa.keys() == ob.keys() and all(
        oa[k] == ob[k] or (math.isnan(oa[k]) and math.isnan(ob[k])) for k in oa)
    assert np.array_equal(pa.controller.state, pb.controller.state, equal_nan=True)
    ca, cb = pa.controller, pb.controller
    assert np.array_equal([ca.inertia_r, ca.inertia_l, ca.estimate_r, ca.estimate_l],
                          [cb.inertia_r, cb.inertia_l, cb.estimate_r, cb.estimate_l],
                          equal_nan=True)
    assert pa.plant.env_contacts == pb.plant.env_contacts
    assert np.array_equal(pa.plant.response, pb.plant.response, equal_nan=True)


@pytest.mark.parametrize("name", sorted(CASES))
def test_compiled_and_python_loops_give_the_same_bits(name):
    over = CASES[name]
    compiled = _run(over, True)
    assert compile_loop(compiled[0].plant, compiled[0].controller, compiled[0].sensors,
                        compiled[0].ref, compiled[0].dist, np.zeros((compiled[0].n, 16)),
                        math.inf) is not None
    _same(compiled, _run(over, False))
    if over.get("controller.inertia.kind") == "constant":
        assert type(compiled[0].controller.inertia).__name__ == "ConstantInertia"
    status = compiled[1].status
    if "diverges" in name or "max-error" in name:
        assert status == "diverged"
    else:
        assert status == "ok"
    if "unsolved" in name:
        assert "algebraic AFC loop did not converge" in compiled[1].reason


def test_contacts_with_the_environment_are_counted_alike():
    # The island collision of tests/test_restricted_environment.py, within 3 s: the route driven
    # in 3 s (at the paper's speed the robot would reach the island after minutes).
    over = {"trajectory.name": "roundabout", "trajectory.offset": 3.0, "trajectory.period": 3.0,
            "plant": "mujoco", "disturbance.name": "none", "duration": 3.0}
    compiled = _run(over, True)
    _same(compiled, _run(over, False))
    assert compiled[0].plant.env_contacts > 0


def test_video_frames_are_taken_at_the_same_steps():
    over = CASES["mujoco-pd-afc-noise"]
    seen: dict[bool, list[tuple[int, float]]] = {True: [], False: []}
    for compiled in (True, False):
        parts = build(resolve(overrides=over))

        def frame(k: int, parts=parts, compiled=compiled) -> None:
            seen[compiled].append((k, float(parts.plant.qpos()[0])))

        run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors, parts.n,
                 on_frame=frame, frame_every=33, compiled=compiled)
    assert seen[True] == seen[False]
    assert [k for k, _ in seen[True]] == list(range(0, 1000, 33))


def test_runs_the_kernels_do_not_cover_take_the_python_loop(monkeypatch):
    parts = build(resolve(overrides={"plant": "analytic", "duration": 0.1}))
    args = (parts.sensors, parts.ref, parts.dist, np.zeros((parts.n, 16)), math.inf)
    assert compile_loop(parts.plant, parts.controller, *args) is not None

    class Custom(TrackingController):  # may override step: the kernel would bypass it
        pass

    custom = Custom(parts.params, parts.controller.inertia, parts.plant.dt)
    assert compile_loop(parts.plant, custom, *args) is None

    class MyInertia:
        def estimate(self, phi: float) -> tuple[float, float]:
            return 0.2, 0.2

    parts.controller.inertia = MyInertia()
    assert compile_loop(parts.plant, parts.controller, *args) is None
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors, parts.n)
    assert res.status == "ok" and np.all(res.log[:, 12] == 0.2)

    monkeypatch.setenv("WMR_MJ_NO_COMPILE", "1")
    fresh = build(resolve(overrides={"plant": "analytic", "duration": 0.1}))
    assert compile_loop(fresh.plant, fresh.controller, *args) is None


def test_obs_layout_is_the_observation():
    from wmr_mj.plants.base import Observation

    assert OBS == Observation.__slots__


def test_without_the_kernels_a_run_says_so_once_and_takes_the_python_loop(monkeypatch, capsys):
    import sys

    from wmr_mj import compiled_loop

    monkeypatch.setattr(compiled_loop, "_AVAILABLE", [])
    monkeypatch.setitem(sys.modules, "wmr_mj.kernels", None)  # import fails: ImportError
    over = {"plant": "analytic", "duration": 0.2}
    _, res = _run(over, True)
    _run(over, True)
    assert res.status == "ok" and not res.compiled
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "compiled loop is unavailable" in err[0]


# --- the kernel contract (docs/api.md, "Fast controllers: the kernel contract") ----------------

class ContractPD:
    """A controller of one's own written to the kernel contract, in this file only: a PD on P
    through the public kinematics helper, a scalar IN, a filtered acceleration as its state and
    a disturbance estimate as a logged extra. Nothing in the project names it."""

    inertia_r = inertia_l = math.nan

    def __init__(self, params, dt: float, kp: float = 25.0, kd: float = 10.0,
                 inertia: float = 0.24) -> None:
        alpha = 1.0 - math.exp(-2.0 * math.pi * 20.0 * dt)
        self.constants = np.array([kp, kd, inertia, params.r, params.b, params.d,
                                   0.5 * params.r, alpha])
        self.state = np.zeros(2)
        self.reset()

    def reset(self) -> None:
        self.state[:] = 0.0
        self.estimate_r = self.estimate_l = math.nan

    def kernel(self):
        return contract_pd_step

    def step(self, obs, ref):  # the plain contract too; the loop runs the kernel
        raise AssertionError("a contract controller's step() is not what the loop calls")


def contract_pd_step(c, s, ob, ref, resp, x):
    """The kernel: plain scalar code over arrays, compiled by numba as it is."""
    kp, kd, inertia, r, b, d, half_r, alpha = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    phi = ob[PHI]
    co, si = math.cos(phi), math.sin(phi)
    v = half_r * (ob[WR] + ob[WL])
    w = half_r * (ob[WR] - ob[WL]) / b
    ux = ref[4] + kd * (ref[2] - (v * co - d * w * si)) + kp * (ref[0] - ob[PX])
    uy = ref[5] + kd * (ref[3] - (v * si + d * w * co)) + kp * (ref[1] - ob[PY])
    acc_r, acc_l = wheel_accelerations(ux, uy, co, si, v, w, d, b, r)
    s[0] += alpha * (ob[AR] - s[0])
    s[1] += alpha * (ob[AL] - s[1])
    x[ESTIMATE_R] = inertia * s[0] - ob[TR]
    x[ESTIMATE_L] = inertia * s[1] - ob[TL]
    return inertia * acc_r, inertia * acc_l


def test_a_contract_controller_of_ones_own_runs_compiled_to_the_bit():
    # Compiled afresh in each process (its kernel is not the project's): MuJoCo only.
    over = {"plant": "mujoco", "disturbance.name": "none", "duration": 1.0,
            "sensors.accel_noise_std": 0.01, **_SLOW_CIRCLE}
    runs = []
    for compiled in (True, False):
        parts = build(resolve(overrides=over))
        ctrl = ContractPD(parts.params, parts.plant.dt)
        res = run_loop(parts.plant, ctrl, parts.ref, parts.dist, parts.sensors, parts.n,
                       compiled=compiled)
        assert res.status == "ok" and res.compiled is compiled
        runs.append((parts, res, ctrl))
    (pa, ra, ca), (pb, rb, cb) = runs
    assert np.array_equal(ra.log, rb.log, equal_nan=True)
    assert np.array_equal(ra.estimate, rb.estimate, equal_nan=True)
    assert np.isfinite(ra.estimate[:-1]).all() and np.isnan(ra.log[:, 12]).all()
    assert np.array_equal(ca.state, cb.state) and ca.state[0] != 0.0
    assert (ca.estimate_r, ca.estimate_l) == (cb.estimate_r, cb.estimate_l)
    assert pa.plant.obs.as_dict() == pb.plant.obs.as_dict()
    err = np.hypot(ra.log[:, 1] - pa.ref[:, 0], ra.log[:, 2] - pa.ref[:, 1])
    assert err.max() < 0.05  # it tracks: a real controller, not a stand-in


@pytest.mark.parametrize("name", ["smc", "dob"])
def test_the_rival_controllers_run_compiled_to_the_bit(name):
    over = {"plant": "mujoco", "controller.name": name, "duration": 0.5,
            "disturbance.name": "none", **_SLOW_CIRCLE}
    compiled, python = _run(over, True), _run(over, False)
    assert compiled[1].compiled and not python[1].compiled
    _same(compiled, python)


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_the_cascade_by_its_step_method_matches_its_kernel(plant):
    # A subclass declares no kernel: the loop calls its step(obs, ref), as any controller's.
    over = {"plant": plant, "duration": 0.5, "sensors.torque_noise_std": 0.01, **_SLOW_CIRCLE}
    kernel = _run(over, True)
    parts = build(resolve(overrides=over))

    class ViaStep(TrackingController):
        pass

    parts.controller = ViaStep(parts.params, parts.controller.inertia, parts.plant.dt)
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                   parts.n)
    assert kernel[1].compiled and not res.compiled
    _same(kernel, (parts, res))
