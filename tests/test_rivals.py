"""The rival controllers (controllers/rivals/): sliding-mode control and a disturbance observer,
written against the public controller contract only.

Each tracks the circle without disturbance, beats PD under the feasible disturbance by a
measured margin, on the analytic plant and on MuJoCo; the DOB's estimate follows the injected
disturbance; neither imports a plant or sees the disturbance.
"""

from __future__ import annotations

import ast
import importlib
import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import wmr_mj
from wmr_mj.controllers.rivals import (
    DisturbanceObserverController,
    SlidingModeController,
    dob,
    smc,
)
from wmr_mj.errors import InputError
from wmr_mj.params import RobotParams

ROOT = Path(__file__).resolve().parents[1]
RIVALS = ROOT / "controllers" / "rivals"
FACTORIES = {"smc": smc, "dob": dob}


def _run(name: str, plant: str, disturbance: str, duration: float, ok: bool = True,
         **options):
    """A run of the circle at its default speed under controller `name`: a rival as an object
    from its factory (as a user holds one), or a built-in by name. Returns the full-rate
    timeseries and the run (asserted "ok" unless `ok` is False)."""
    sc = {"plant": plant, "disturbance": {"name": disturbance}, "duration": duration}
    if name in FACTORIES:
        run = wmr_mj.simulate(sc, controller=FACTORIES[name](params=RobotParams(), dt=0.001,
                                                              **options))
    else:
        run = wmr_mj.simulate({**sc, "controller": {"name": name}})
    assert run.status == "ok" or not ok, run.reason
    return run.timeseries, run


def _rms_pos(ts) -> float:
    e = ts["ref"][:, :2] - ts["p"]
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))


@pytest.mark.parametrize("name", ["smc", "dob"])
def test_tracks_the_circle_without_disturbance(name):
    # On the analytic plant the nominal model is the plant: the error is round-off (measured
    # 1e-11 m over 60 s); on MuJoCo the model's small mismatch (measured 1.5e-6 m, 3e-6 m).
    ts, _ = _run(name, "analytic", "none", 5.0)
    assert _rms_pos(ts) < 1e-8
    ts, _ = _run(name, "mujoco", "none", 2.0)
    assert _rms_pos(ts) < 1e-4


@pytest.fixture(scope="module")
def feasible_baseline():
    """RMS position error of PD and PD-AFC under the feasible disturbance, per plant."""
    return {(name, plant): _rms_pos(_run(name, plant, "feasible", 10.0)[0])
            for name in ("pd", "pd-afc")
            for plant in ("analytic", "mujoco")}


@pytest.mark.parametrize("name, margins", [
    # measured over 10 s, analytic and MuJoCo: PD 1.93 m and 1.87 m, PD-AFC 27.6 mm and
    # 27.2 mm, SMC 3.2 mm on both, DOB 0.37 mm on both
    ("smc", {"pd": 300.0, "pd-afc": 5.0}),
    ("dob", {"pd": 2000.0, "pd-afc": 40.0}),
])
def test_beats_pd_and_pd_afc_under_the_feasible_disturbance(name, margins, feasible_baseline):
    for plant in ("analytic", "mujoco"):
        rms = _rms_pos(_run(name, plant, "feasible", 10.0)[0])
        for rival, margin in margins.items():
            assert rms * margin < feasible_baseline[rival, plant], (plant, rival)


def test_the_smc_error_is_what_its_boundary_layer_predicts():
    # Inside the layer |e| ~ |d| / (lam omega_s) along P's heading, d the P acceleration of the
    # disturbance's common mode: (6/sqrt 2 N m) / torque_long. Twice the bandwidths, a quarter
    # of the error (the run stays inside the layer: the law is linear there).
    base = _rms_pos(_run("smc", "analytic", "feasible", 6.3)[0])
    fast = _rms_pos(_run("smc", "analytic", "feasible", 6.3, lam=20.0, omega_s=100.0)[0])
    c = SlidingModeController(RobotParams(), 0.001)
    d_long = 6.0 / math.sqrt(2.0) / (c.k / c.constants[8])  # torque_long = k / K_long
    assert base == pytest.approx(d_long / (10.0 * 50.0) / math.sqrt(2.0), rel=0.05)
    assert fast == pytest.approx(base / 4.0, rel=0.05)


def test_the_dob_estimate_converges_to_the_injected_disturbance():
    ts, run = _run("dob", "analytic", "feasible", 10.0)
    amplitude = float(np.abs(ts["disturbance"]).max())
    assert amplitude == pytest.approx(6.0, rel=0.05)
    late = ts["t"] > 0.2  # ten time constants of the Q-filter
    err = ts["estimate"][late] - ts["disturbance"][late]
    err = err[np.isfinite(err).all(axis=1)]
    # The filter's lag, omega (1/omega_q + dt) of the amplitude: 0.09 N m RMS per wheel.
    assert float(np.sqrt(np.mean(err**2))) < 0.15 < amplitude / 30
    # The whole run's figure, as metrics.json reports it (the Q-filter's first 0.2 s included:
    # measured 0.155 N m).
    assert run.metrics["disturbance_estimate_rms"] < 0.25
    # The SMC estimates nothing: NaN, logged as absent, and no estimate figure.
    ts, run = _run("smc", "analytic", "feasible", 0.1)
    assert np.isnan(ts["estimate"]).all()
    assert run.metrics["disturbance_estimate_rms"] is None


def test_contact_physics_bounds_the_inner_bandwidths():
    # Within a step MuJoCo's wheels answer a differential torque about 12 times more than the
    # nominal M̄ says (its soft contact lets them turn against the floor): the turning mode's
    # loop gain is that much higher than designed, which is why omega_s and omega_q are 50 rad/s
    # (docs/api.md). Measured: the DOB diverges from omega_q near 130 rad/s, the SMC's layer
    # chatters (its torque bounded by k) between omega_s = 120 and 150 rad/s; neither on the
    # analytic plant.
    from wmr_mj.build import build
    from wmr_mj.params import ReducedModel
    from wmr_mj.scenario import resolve

    parts = build(resolve({"plant": "mujoco", "duration": 0.01}))
    a = np.array(parts.plant.response_matrix()).reshape(2, 2)
    gains = sorted(np.linalg.eigvals(np.array(ReducedModel(parts.params).M) @ a).real)
    assert gains[0] == pytest.approx(1.0, abs=0.05) and 8.0 < gains[1] < 16.0

    ts, run = _run("dob", "mujoco", "feasible", 1.0, ok=False, omega_q=150.0)
    assert run.status == "diverged" and run.diverged_at < 0.5
    _run("dob", "mujoco", "feasible", 1.0)  # the default: ok
    _run("dob", "analytic", "feasible", 1.0, omega_q=150.0)

    def effort(plant, omega_s):
        tau = _run("smc", plant, "feasible", 1.0, omega_s=omega_s)[0]["torque"]
        return float(np.sqrt(np.mean(tau**2)))

    assert effort("mujoco", 50.0) == pytest.approx(effort("analytic", 50.0), rel=0.01)
    assert effort("mujoco", 150.0) > 1.2 * effort("analytic", 150.0)


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(modules imported at run time, modules imported under TYPE_CHECKING only)."""
    tree = ast.parse(path.read_text())
    typing_only: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for sub in ast.walk(node):
                if isinstance(sub, ast.ImportFrom):
                    typing_only.add(sub.module)
    every: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            every.add(node.module)
        elif isinstance(node, ast.Import):
            every.update(a.name for a in node.names)
    return every - typing_only, typing_only


def test_the_rivals_use_only_the_public_contract():
    # What a user's package may import: the standard library's arithmetic and typing, and the
    # project's robot parameters and error type, and the kernel contract's public modules (the
    # layouts, the jitable mark, P's kinematics). The observation type only for annotations.
    allowed = {"__future__", "math", "collections.abc", "dataclasses", "typing",
               "wmr_mj.params", "wmr_mj.errors", "wmr_mj.schema", "wmr_mj.jitable",
               "wmr_mj.controllers.kinematics", "wmr_mj.controllers.rivals.dob",
               "wmr_mj.controllers.rivals.options", "wmr_mj.controllers.rivals.smc",
               "wmr_mj.controllers.rivals.wheelspace"}
    files = sorted(RIVALS.glob("*.py"))
    assert {f.name for f in files} == {"__init__.py", "dob.py", "options.py", "smc.py",
                                       "wheelspace.py"}
    for f in files:
        runtime, typing_only = _imports(f)
        assert runtime <= allowed, (f.name, runtime - allowed)
        assert typing_only <= {"wmr_mj.plants.base"}, (f.name, typing_only)
        # No reach into another object's private state.
        text = f.read_text()
        for attr in ast.walk(ast.parse(text)):
            if isinstance(attr, ast.Attribute) and attr.attr.startswith("_"):
                assert getattr(attr.value, "id", None) == "self", (f.name, attr.attr)


PROBE = """
import json, sys
from wmr_mj.controllers.rivals import dob, smc
from wmr_mj.params import RobotParams


class Obs:  # what a plant fills: the sensors only
    t = 0.0; x = -0.5; y = -5.0; phi = 0.0; px = 0.0; py = -5.0
    wr = wl = 0.87; ar = al = 0.0; tr = tl = 0.0


out = {}
for make in (smc, dob):
    c = make(params=RobotParams(), dt=0.001)
    c.reset()
    out[c.name] = c.step(Obs(), [0.0, -5.0, 0.087, 0.0, 0.0, 0.0015, 0.0, 0.017])
print(json.dumps({"torques": out, "modules": sorted(sys.modules)}))
"""


def test_the_rivals_never_import_a_plant_or_the_disturbance():
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert all(math.isfinite(t) for pair in doc["torques"].values() for t in pair)
    loaded = set(doc["modules"])
    for forbidden in ("mujoco", "numpy", "wmr_mj.plants", "wmr_mj.plants.analytic",
                      "wmr_mj.plants.mujoco_plant", "wmr_mj.disturbances", "wmr_mj.loop",
                      "wmr_mj.build", "wmr_mj.controllers.tracking"):
        assert forbidden not in loaded, forbidden


@pytest.mark.parametrize("make, key, value", [
    (smc, "lam", 0.0), (smc, "k", -1.0), (smc, "omega_s", math.inf), (smc, "omega_s", 1500.0),
    (dob, "omega_n", 0.0), (dob, "zeta", "1"), (dob, "omega_q", math.nan),
])
def test_bad_gains_are_refused_naming_the_key(make, key, value):
    with pytest.raises(InputError) as e:
        make(params=RobotParams(), dt=0.001, **{key: value})
    assert e.value.field == f"controller.{key}"


@pytest.mark.parametrize("make, key, value", [
    (smc, "omega_s", 1500.0), (dob, "zeta", -1.0), (smc, "lam", True), (dob, "omega_q", 0),
])
def test_bad_gains_are_refused_when_the_scenario_is_resolved(make, key, value):
    # The factory's check, which the registry calls as a scenario is resolved (before any run of
    # a sweep): it builds the controller for the scenario's robot and step.
    def scenario(dt):
        return {"robot": {}, "dt": dt, "controller": {"name": make.__name__, key: value}}

    with pytest.raises(InputError) as e:
        make.check(scenario(0.001))
    assert e.value.field == f"controller.{key}"
    if key == "omega_s":
        make.check(scenario(0.0001))  # 1500 rad/s is within the layer's bound at 0.1 ms
    make.check({"robot": {}, "dt": 0.001, "controller": {"name": make.__name__}})


def test_a_robot_without_lever_arm_is_refused():
    with pytest.raises(InputError) as e:
        DisturbanceObserverController(RobotParams(d=0.0), 0.001)
    assert e.value.field == "robot.d"


# --- by name, through the entry points pyproject.toml declares --------------------------------


def _declared() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_pyproject_declares_them_as_entry_points_of_the_package():
    doc = _declared()
    eps = doc["project"]["entry-points"]["wmr_mj.controllers"]
    assert eps == {"smc": "wmr_mj.controllers.rivals:smc",
                   "dob": "wmr_mj.controllers.rivals:dob"}
    for name, target in eps.items():
        module, attr = target.split(":")
        assert getattr(importlib.import_module(module), attr) is FACTORIES[name]
    assert "wmr_mj.controllers.rivals" in doc["tool"]["setuptools"]["packages"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The environment `pip install` of this checkout makes, as far as these names go: a
    dist-info whose entry_points.txt holds pyproject's `wmr_mj.controllers` group (the install
    the tests run under may predate it; where it has them, both agree)."""
    site = tmp_path_factory.mktemp("site")
    info = site / "wmr_mj_rivals_probe-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: wmr-mj-rivals-probe\n"
                                   "Version: 1.0\n")
    eps = _declared()["project"]["entry-points"]["wmr_mj.controllers"]
    (info / "entry_points.txt").write_text(
        "[wmr_mj.controllers]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))


def _cli(env, *args, cwd):
    return subprocess.run([sys.executable, "-m", "wmr_mj.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_by_name_in_run(installed, tmp_path):
    r = _cli(installed, "run", "--help", cwd=tmp_path)
    assert r.returncode == 0 and "smc" in r.stdout and "dob" in r.stdout
    r = _cli(installed, "run", "--controller", "smc", "--plant", "analytic", "--disturbance",
             "feasible", "--duration", "2", "--no-rerun", "--out", "smc", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "smc" / "metrics.json").read_text())
    assert doc["scenario"]["controller"] == {"name": "smc", "lam": 10.0, "k": 6.0,
                                             "omega_s": 50.0}
    assert doc["status"] == "ok" and doc["metrics"]["rms_pos"] < 6e-3
    assert doc["metrics"]["disturbance_estimate_rms"] is None
    r = _cli(installed, "run", "--controller", "dob", "--plant", "mujoco", "--disturbance",
             "feasible", "--duration", "2", "--set", "controller.omega_q=80", "--no-rerun",
             "--out", "dob", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "dob" / "metrics.json").read_text())
    assert doc["scenario"]["controller"]["omega_q"] == 80
    assert doc["metrics"]["rms_pos"] < 1e-3 and doc["metrics"]["disturbance_estimate_rms"] < 0.3
    # A bad gain: one line naming it, exit 2, nothing run.
    r = _cli(installed, "run", "--controller", "smc", "--plant", "analytic", "--set",
             "controller.omega_s=1500", "--out", "bad", cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "controller.omega_s" in r.stderr and not (tmp_path / "bad" / "metrics.json").exists()


def test_by_name_in_paper_beside_pd_afc(installed, tmp_path):
    r = _cli(installed, "paper", "--controllers", "pd-afc,smc,dob", "--trajectories", "circle",
             "--disturbances", "feasible", "--plants", "analytic,mujoco", "--readings", "none",
             "--duration", "10", "--jobs", "1", "--out", "paper", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "paper" / "summary.csv").read_text().splitlines()
    head = rows[0].split(",")
    got = {(g["controller"], g["plant"]): g for g in
           (dict(zip(head, line.split(","), strict=True)) for line in rows[1:])}
    assert set(got) == {(c, p) for c in ("pd-afc", "smc", "dob") for p in ("analytic", "mujoco")}
    for plant in ("analytic", "mujoco"):
        pd_afc = float(got["pd-afc", plant]["rms_pos"])
        assert float(got["smc", plant]["rms_pos"]) * 5 < pd_afc
        assert float(got["dob", plant]["rms_pos"]) * 40 < pd_afc
    report = (tmp_path / "paper" / "report.md").read_text()
    feasible = report[report.index("The feasible disturbance"):]
    assert "| circle | smc |" in feasible and "| circle | dob |" in feasible
