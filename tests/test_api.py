"""The Python interface (wmr_mj.simulate, Run, load), the registries, and controllers of one's
own by object, by name in-process and as an installed package's entry point."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import wmr_mj
from wmr_mj.api import TIMESERIES_KEYS
from wmr_mj.errors import InputError
from wmr_mj.registry import CONTROLLERS, DISTURBANCES, INERTIAS, TRAJECTORIES
from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"plant": "analytic", "duration": 2.0}
# The paper's lap on part of the circle, no disturbance: what a plain controller can track.
CALM = {"duration": 2.0, "trajectory": {"period": 360.0}, "disturbance": {"name": "none"}}


class WheelSpeedPD:
    """A controller written only against the contract: P's error in the body frame becomes
    desired wheel speeds, tracked by a proportional torque. No logged extras."""

    def __init__(self, gain: float = 0.4, name: str = "wheel-speed-pd", r: float = 0.1,
                 b: float = 0.02, d: float = 0.5) -> None:
        self.gain, self.name, self.r, self.b, self.d = gain, name, r, b, d
        self.steps = 0

    def reset(self) -> None:
        self.steps = 0

    def step(self, o, ref):
        self.steps += 1
        c, s = math.cos(o.phi), math.sin(o.phi)
        ex, ey = ref[0] - o.px, ref[1] - o.py
        vx, vy = ref[2] + 2.0 * ex, ref[3] + 2.0 * ey
        v = c * vx + s * vy
        w = (c * vy - s * vx) / self.d
        wr, wl = (v + self.b * w) / self.r, (v - self.b * w) / self.r
        return self.gain * (wr - o.wr), self.gain * (wl - o.wl)


def make_wheel_speed_pd(*, params, dt, gain: float = 0.4):
    """A registered factory: options `gain`; the robot's geometry from `params`."""
    return WheelSpeedPD(gain, "mine", params.r, params.b, params.d)


class WithEstimate(WheelSpeedPD):
    """Logs an estimate (a constant) and no IN: the partial extras."""

    estimate_r = 1.0
    estimate_l = -1.0


# --- simulate ---------------------------------------------------------------------------------

def test_simulate_defaults_short_gives_the_full_rate_arrays_and_the_runs_metrics():
    run = wmr_mj.simulate(SHORT)
    assert run.status == "ok" and run.diverged_at is None and run.reason is None
    n = 2000
    assert tuple(run.timeseries) == TIMESERIES_KEYS
    shapes = {"t": (n,), "ref": (n, 8), "p": (n, 2), "pose": (n, 3), "wheel_speed": (n, 2),
              "torque": (n, 2), "disturbance": (n, 2), "estimate": (n, 2), "inertia": (n, 2)}
    assert {k: v.shape for k, v in run.timeseries.items()} == shapes
    assert run.dt == 0.001
    # The plant's clock: k dt, accumulated step by step.
    np.testing.assert_allclose(run.timeseries["t"], np.arange(n) * 0.001, rtol=0, atol=1e-12)
    # The same run as `wmr-mj run`, to the bit.
    ref = run_scenario(resolve(overrides=SHORT), None, rerun=False, progress=False)
    assert json.dumps(run.metrics, sort_keys=True) == json.dumps(
        json.loads(json.dumps(ref["metrics"])), sort_keys=True)
    assert run.scenario == json.loads(json.dumps(ref["scenario"]))
    assert run.scenario["controller"]["name"] == "pd-afc"
    assert run.document["timing"]["compiled"] is True  # the built-in cascade runs compiled
    # The IN of the fuzzy estimator within its range; the AFC estimate logged.
    inertia = run.timeseries["inertia"]
    assert np.all((inertia > 0.12) & (inertia < 0.36))
    assert np.isfinite(run.timeseries["estimate"][:-1]).all()
    assert math.isfinite(run.metrics["disturbance_estimate_rms"])


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_simulate_with_a_controller_object(plant):
    ctrl = WheelSpeedPD()
    ctrl.steps = 99  # reset() is called at the start of the run
    run = wmr_mj.simulate({**CALM, "plant": plant}, controller=ctrl)
    assert run.status == "ok", run.reason
    assert ctrl.steps == 2000
    assert run.metrics["rms_pos"] < 0.01
    assert run.scenario["controller"] == {"name": "wheel-speed-pd",
                                          "object": f"{__name__}.WheelSpeedPD"}
    # No extras: NaN in the log, no estimate metric; the Python loop ran it.
    assert np.isnan(run.timeseries["estimate"]).all()
    assert np.isnan(run.timeseries["inertia"]).all()
    assert run.metrics["disturbance_estimate_rms"] is None
    assert run.document["timing"]["compiled"] is False
    # Its torques are the ones it returned: finite, and those the plant was given.
    assert np.isfinite(run.timeseries["torque"]).all()


def test_partial_extras_are_logged_and_the_rest_is_nan():
    run = wmr_mj.simulate({**CALM, "plant": "analytic", "duration": 0.2},
                          controller=WithEstimate())
    est = run.timeseries["estimate"]
    # Row k holds the estimate of the disturbance of step k (made at step k + 1).
    assert (est[:-1] == [1.0, -1.0]).all() and np.isnan(est[-1]).all()
    assert np.isnan(run.timeseries["inertia"]).all()
    assert run.metrics["disturbance_estimate_rms"] == pytest.approx(1.0)


def test_simulate_refuses_what_is_not_a_controller():
    with pytest.raises(InputError, match="reset"):
        wmr_mj.simulate(SHORT, controller=object())


def test_save_and_load_round_trip(tmp_path):
    run = wmr_mj.simulate({**SHORT, "output": {"timeseries_hz": 250.0}})
    folder = run.save(tmp_path / "saved", rerun=False, figures=())
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json", "scenario.toml",
                                                        "timeseries.npz"]
    back = wmr_mj.load(folder)
    assert (back.status, back.diverged_at, back.reason) == (run.status, None, None)
    assert back.metrics == run.metrics and back.scenario == run.scenario
    assert back.dt == pytest.approx(0.004) and back.path == folder
    assert back.rate_hz == pytest.approx(250.0) and not back.full_rate
    assert run.rate_hz == 1000.0 and run.full_rate
    assert tuple(back.timeseries) == TIMESERIES_KEYS
    for k, v in run.timeseries.items():
        # decimated rows: float32 but t, ref and p
        want = v[::4] if k in ("t", "ref", "p") else v[::4].astype(np.float32)
        np.testing.assert_array_equal(back.timeseries[k], want)
    doc = json.loads((folder / "metrics.json").read_text())
    assert doc["timeseries"] == {"hz": 250.0, "dt": 0.004, "stride": 4, "rows": 500}
    # A loaded run saves again as it is (its rows are already at the file's rate).
    again = wmr_mj.load(back.save(tmp_path / "again", rerun=False, figures=()))
    for k, v in back.timeseries.items():
        np.testing.assert_array_equal(again.timeseries[k], v)
    assert json.loads((tmp_path / "again" / "metrics.json").read_text())["timeseries"] == \
        doc["timeseries"]
    # The saved scenario repeats the run.
    assert resolve(folder / "scenario.toml") == run.scenario


def test_simulate_out_writes_what_run_writes(tmp_path):
    run = wmr_mj.simulate({**SHORT, "duration": 0.5}, out=tmp_path / "r")
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [
        "figure.png", "metrics.json", "run.rrd", "scenario.toml", "timeseries.npz"]
    assert run.path == tmp_path / "r" and run.dt == 0.001
    back = wmr_mj.load(tmp_path / "r")
    assert back.dt == pytest.approx(0.04) and back.rate_hz == pytest.approx(25.0)
    np.testing.assert_array_equal(back.timeseries["p"], run.timeseries["p"][::40])
    np.testing.assert_array_equal(back.timeseries["pose"],
                                  run.timeseries["pose"][::40].astype(np.float32))


def test_load_refuses_a_folder_without_a_run(tmp_path):
    with pytest.raises(InputError, match="metrics.json"):
        wmr_mj.load(tmp_path)


# --- resolution -------------------------------------------------------------------------------

def test_resolution_does_not_depend_on_key_order():
    a = resolve(overrides={"trajectory.period": 100.0, "trajectory.name": "leaf"})
    b = resolve(overrides={"trajectory.name": "leaf", "trajectory.period": 100.0})
    assert a == b and a["trajectory"]["name"] == "leaf" and a["trajectory"]["period"] == 100.0
    # A nested table, a dotted key under it, and the same through the API's dict.
    c = resolve({"trajectory": {"period": 100.0, "name": "leaf"}})
    d = resolve({"trajectory.period": 100.0, "trajectory": {"name": "leaf"}})
    assert c == d == a
    e = resolve(overrides={"disturbance.amplitude": 5.0, "disturbance.name": "feasible",
                           "controller.kp": 2.0, "controller.name": "pd"})
    assert e["disturbance"]["amplitude"] == 5.0 and e["controller"]["kp"] == [2.0] * 3
    # A higher layer naming another path still starts that path from its defaults.
    f = resolve({"trajectory": {"name": "leaf", "period": 100.0}}, {"trajectory.name": "circle"})
    assert f["trajectory"]["period"] == 0.0


# --- registries -------------------------------------------------------------------------------

def test_the_built_ins_are_registered_and_tagged():
    assert CONTROLLERS.names(tag="paper")[:3] == ("pd", "afc", "pd-afc")
    assert TRAJECTORIES.names(tag="paper")[:3] == ("circle", "leaf", "roundabout")
    assert DISTURBANCES.names(tag="paper")[:3] == ("none", "paper", "feasible")
    assert INERTIAS.names()[:3] == ("fuzzy", "constant", "model")
    with pytest.raises(InputError) as e:
        resolve(overrides={"controller.name": "pd_afc"})
    assert e.value.field == "controller.name" and "did you mean 'pd-afc'" in str(e.value)


@pytest.fixture
def mine():
    wmr_mj.register_controller("mine", make_wheel_speed_pd)
    yield
    CONTROLLERS.unregister("mine")


def test_a_controller_registered_in_process_by_name(mine, tmp_path):
    sc = resolve({"controller": {"name": "mine"}})
    assert sc["controller"] == {"name": "mine", "gain": 0.4}  # its factory's defaults
    run = wmr_mj.simulate({**CALM, "plant": "analytic", "controller": {"name": "mine",
                                                                        "gain": 0.5}})
    assert run.status == "ok" and run.metrics["rms_pos"] < 0.01
    assert run.scenario["controller"] == {"name": "mine", "gain": 0.5}
    # An option it does not take is refused, naming it.
    with pytest.raises(InputError) as e:
        resolve({"controller": {"name": "mine", "gian": 1.0}})
    assert e.value.field == "controller.gian" and "did you mean 'gain'" in str(e.value)
    # From a TOML file, through the API and through run_scenario.
    cfg = tmp_path / "mine.toml"
    cfg.write_text('plant = "analytic"\nduration = 0.5\n[controller]\nname = "mine"\n'
                   '[disturbance]\nname = "none"\n[trajectory]\nperiod = 360.0\n')
    by_file = wmr_mj.simulate(cfg)
    assert by_file.scenario["controller"]["name"] == "mine" and by_file.status == "ok"
    # Switching back to a built-in restores the cascade's table.
    assert resolve(cfg, {"controller.name": "pd"})["controller"]["kp"] == [0.98] * 3


def test_a_controller_registered_in_process_through_the_cli(mine, tmp_path, capsys):
    from wmr_mj import cli

    out = tmp_path / "run"
    assert cli.main(["run", "--controller", "mine", "--plant", "analytic", "--duration", "0.5",
                     "--disturbance", "none", "--no-rerun", "--out", str(out)]) == 0
    assert "mine" in capsys.readouterr().out
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "ok" and doc["scenario"]["controller"]["name"] == "mine"
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    assert "mine" in capsys.readouterr().out


def test_an_in_process_registration_reaches_the_pool_workers(mine, tmp_path, start_method):
    """A forked worker inherits the registration; a factory that pickles (module-level) is
    registered again in each spawned worker."""
    from wmr_mj import batch

    scenarios = [resolve(overrides={"plant": "analytic", "duration": 0.2,
                                    "controller.name": name, "disturbance.name": "none"})
                 for name in ("mine", "pd")]
    rows = batch.run_batch(scenarios, tmp_path, jobs=2)
    assert [(r["controller"], r["status"]) for r in rows] == [("mine", "ok"), ("pd", "ok")]


def test_registered_disturbance_trajectory_and_inertia_in_process():
    from wmr_mj.trajectories.base import Timing
    from wmr_mj.trajectories.spline import WaypointSpline

    def step_torque(t, *, params, dt, level: float = 2.0):
        out = np.zeros((len(t), 2))
        out[t >= 0.1] = level
        return out

    def line(timing, length: float = 3.0):
        return WaypointSpline([[0.0, 0.0], [length / 2, 0.0], [length, 0.0]], timing)

    class Fixed:
        def __init__(self, value):
            self.value = (value, value)

        def estimate(self, phi):
            return self.value

    wmr_mj.register_disturbance("step", step_torque)
    wmr_mj.register_trajectory("line", line, timing=Timing(speed=0.5))
    wmr_mj.register_inertia("fixed", lambda *, params, value=0.2: Fixed(value))
    try:
        run = wmr_mj.simulate({"plant": "analytic", "duration": 0.5,
                               "disturbance": {"name": "step", "level": 3.0},
                               "trajectory": {"name": "line"},
                               "controller": {"inertia": {"kind": "fixed", "value": 0.25}}})
        assert run.status == "ok", run.reason
        dist = run.timeseries["disturbance"]
        assert (dist[:100] == 0).all() and (dist[100:] == 3.0).all()
        assert (run.timeseries["inertia"] == 0.25).all()
        assert run.document["reference"]["speed"] == pytest.approx(0.5)
        assert run.document["timing"]["compiled"] is False  # a user's IN: the Python loop
    finally:
        DISTURBANCES.unregister("step")
        TRAJECTORIES.unregister("line")
        INERTIAS.unregister("fixed")


# --- entry points -----------------------------------------------------------------------------

PLUGIN = '''
import numpy as np


class Plain:
    """Proportional wheel-speed tracking of P's reference velocity."""

    def __init__(self, gain, r, b, d):
        self.gain, self.r, self.b, self.d = gain, r, b, d

    def reset(self):
        pass

    def step(self, o, ref):
        import math
        c, s = math.cos(o.phi), math.sin(o.phi)
        vx, vy = ref[2] + 2.0 * (ref[0] - o.px), ref[3] + 2.0 * (ref[1] - o.py)
        v, w = c * vx + s * vy, (c * vy - s * vx) / self.d
        wr, wl = (v + self.b * w) / self.r, (v - self.b * w) / self.r
        return self.gain * (wr - o.wr), self.gain * (wl - o.wl)


def make(*, params, dt, gain=0.4):
    return Plain(gain, params.r, params.b, params.d)


def nudge(t, *, params, dt, level=1.0):
    return np.full((len(t), 2), float(level))


class Fixed:
    def __init__(self, value):
        self.value = (value, value)

    def estimate(self, phi):
        return self.value


def fixed(*, params, value=0.2):
    return Fixed(value)
'''


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """An installed distribution, as pip would leave it: a module and a dist-info folder whose
    entry_points.txt declares a controller, a disturbance and an IN estimator."""
    site = tmp_path_factory.mktemp("site")
    (site / "wmr_plugin_test.py").write_text(PLUGIN)
    info = site / "wmr_plugin_test-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: wmr-plugin-test\n"
                                   "Version: 1.0\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [wmr_mj.controllers]
        mine = wmr_plugin_test:make

        [wmr_mj.disturbances]
        nudge = wmr_plugin_test:nudge

        [wmr_mj.inertia]
        fixed = wmr_plugin_test:fixed
        """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    return site, env


def _cli(env, *args, cwd):
    return subprocess.run([sys.executable, "-m", "wmr_mj.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_an_entry_point_controller_in_run_and_help(plugin, tmp_path):
    _, env = plugin
    r = _cli(env, "run", "--help", cwd=tmp_path)
    assert r.returncode == 0 and "mine" in r.stdout and "nudge" in r.stdout
    r = _cli(env, "paper", "--help", cwd=tmp_path)
    assert r.returncode == 0 and "mine" in r.stdout
    r = _cli(env, "run", "--controller", "mine", "--disturbance", "nudge", "--plant", "analytic",
             "--duration", "0.5", "--no-rerun", "--out", "r", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert doc["scenario"]["controller"] == {"name": "mine", "gain": 0.4}
    assert doc["scenario"]["disturbance"] == {"name": "nudge", "level": 1.0}
    assert doc["status"] == "ok" and doc["metrics"]["rms_pos"] < 0.05
    # The IN estimator of the package, in the built-in cascade.
    r = _cli(env, "run", "--plant", "analytic", "--duration", "0.2", "--no-rerun", "--out", "c",
             "--set", "controller.inertia.kind=fixed", "--set", "controller.inertia.value=0.3",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "c" / "timeseries.npz") as z:
        assert (z["inertia"] == 0.3).all()
    # A name that is nowhere: one line, exit 2, the installed ones listed.
    r = _cli(env, "run", "--controller", "yours", "--plant", "analytic", cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "mine" in r.stderr


def test_an_entry_point_controller_in_paper_and_sweep(plugin, tmp_path):
    _, env = plugin
    r = _cli(env, "paper", "--controllers", "mine,pd", "--trajectories", "circle",
             "--disturbances", "none", "--plants", "analytic", "--duration", "0.5",
             "--jobs", "1", "--out", "paper", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "paper" / "summary.csv").read_text().splitlines()
    assert [line.split(",")[1] for line in rows[1:]] == ["mine", "pd"]
    assert "mine" in (tmp_path / "paper" / "report.md").read_text()
    cfg = tmp_path / "short.toml"
    cfg.write_text('plant = "analytic"\nduration = 0.5\n[disturbance]\nname = "none"\n')
    r = _cli(env, "sweep", "--config", str(cfg), "--param", "controller.name=mine,pd",
             "--jobs", "2", "--out", "sweep", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "sweep" / "sweep.csv").read_text().splitlines()
    head = rows[0].split(",")
    got = [dict(zip(head, line.split(","), strict=True)) for line in rows[1:]]
    assert [(g["controller.name"], g["status"]) for g in got] == [("mine", "ok"), ("pd", "ok")]


# --- no side effects at import ----------------------------------------------------------------

IMPORT_PROBE = """
import sys, time
t0 = time.perf_counter()
import wmr_mj
print(time.perf_counter() - t0)
heavy = sorted(m for m in sys.modules if m.split('.')[0] in
               ('numpy', 'mujoco', 'controllers', 'scipy', 'matplotlib', 'numba', 'rerun'))
print(heavy)
print(sorted(m for m in sys.modules if m.startswith('wmr_mj')))
import mujoco
import wmr_mj.plants.mujoco_plant
print(mujoco.get_mju_user_warning())
seen = []


class Probe:
    def reset(self):
        pass

    def step(self, o, ref):
        seen.append(mujoco.get_mju_user_warning() is not None)
        return 0.0, 0.0


wmr_mj.simulate({"duration": 0.01, "disturbance": {"name": "none"}}, controller=Probe())
print(all(seen), len(seen), mujoco.get_mju_user_warning())
"""


def test_import_is_light_and_mujocos_warning_handler_is_set_only_while_stepping(tmp_path):
    r = subprocess.run([sys.executable, "-c", IMPORT_PROBE], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    seconds, heavy, mine, before, stepping = r.stdout.strip().splitlines()
    print(f"import wmr_mj: {float(seconds) * 1e3:.0f} ms; modules {mine}")
    assert heavy == "[]"
    assert eval(mine) == ["wmr_mj", "wmr_mj._checkout", "wmr_mj._version", "wmr_mj.api",
                          "wmr_mj.errors", "wmr_mj.gym_registration", "wmr_mj.registry"]
    assert before == "None"  # importing the plant module sets nothing
    assert stepping == "True 10 None"  # set while the run stepped, and put back after
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
