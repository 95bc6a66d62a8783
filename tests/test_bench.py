"""The hot path's fast forms give the same results as the plain ones; bench/run.py measures.

No absolute time is asserted anywhere: the machine is shared and noisy.
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from wmr_mj.build import build
from wmr_mj.loop import LOG_COLUMNS, run_loop
from wmr_mj.params import robot_params
from wmr_mj.plants.analytic import AnalyticPlant, ode3_step
from wmr_mj.plants.base import Observation
from wmr_mj.scenario import resolve
from wmr_mj.sensors import SENSOR_DEFAULTS, Sensors

ROOT = Path(__file__).resolve().parent.parent


def _bench():
    spec = importlib.util.spec_from_file_location("wmr_bench_run", ROOT / "bench" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_compiled_ode3_gives_the_same_bits_as_python():
    pytest.importorskip("numba")
    sc = resolve(overrides={"plant": "analytic", "duration": 3.0, "trajectory.period": 360.0,
                            "sensors.accel_noise_std": 0.2, "seed": 4})
    logs = []
    for compiled in (True, False):
        parts = build(sc)
        parts.plant = AnalyticPlant(parts.params, dt=parts.plant.dt, compiled=compiled)
        assert parts.plant.compiled is compiled
        from wmr_mj.build import initial_state

        parts.plant.reset(*initial_state(parts.ref[0], parts.params))
        res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                       parts.n)
        assert res.status == "ok"
        logs.append((res.log, res.estimate, parts.plant.state))
    (la, ea, sa), (lb, eb, sb) = logs
    np.testing.assert_array_equal(la, lb)
    np.testing.assert_array_equal(ea, eb)
    assert sa == sb


def test_ode3_step_raises_on_an_infinite_heading_as_math_cos_does():
    k = (0.001, 0.1, 2.5, 0.3, 3.0, -0.5, 0.5)
    with pytest.raises(ValueError):
        ode3_step([0.0, 0.0, math.inf, 0.0, 0.0, 1.0, 1.0], k, 0.0, 0.0)
    plant = AnalyticPlant(robot_params())
    plant._s[2] = math.inf  # a heading gone infinite (the compiled kernel would give NaN)
    with pytest.raises(ValueError):
        plant.step(0.0, 0.0, 0.0, 0.0)


class _Counting:
    """A controller stub whose estimate at step k is k and whose IN is 2k."""

    name = "stub"

    def __init__(self) -> None:
        self.k = -1
        self.estimate_r = self.estimate_l = self.inertia_r = self.inertia_l = math.nan

    def reset(self) -> None: ...

    def step(self, o: Observation, ref) -> tuple[float, float]:
        self.k += 1
        self.estimate_r, self.estimate_l = float(self.k), -float(self.k)
        self.inertia_r = self.inertia_l = 2.0 * self.k
        return 0.01, 0.01


def test_log_rows_and_the_estimate_shift():
    n = 50
    plant = AnalyticPlant(robot_params())
    ref = np.zeros((n, 8))
    dist = np.column_stack([np.arange(n), -np.arange(n)]).astype(float)
    res = run_loop(plant, _Counting(), ref, dist, Sensors(SENSOR_DEFAULTS, n, 0), n)
    assert res.log.shape == (n, len(LOG_COLUMNS)) and res.estimate.shape == (n, 2)
    col = {c: i for i, c in enumerate(LOG_COLUMNS)}
    np.testing.assert_array_equal(res.log[:, col["dist_r"]], dist[:, 0])
    np.testing.assert_array_equal(res.log[:, col["in_r"]], 2.0 * np.arange(n))
    np.testing.assert_allclose(res.log[:, col["t"]], np.arange(n) * plant.dt, atol=1e-12)
    # The estimate made at step k is of the disturbance of step k - 1.
    np.testing.assert_array_equal(res.estimate[:-1, 0], np.arange(1, n))
    np.testing.assert_array_equal(res.estimate[:-1, 1], -np.arange(1, n))
    assert np.isnan(res.estimate[-1]).all()


def test_bench_loop_figures_are_ratios_of_repeatable_runs():
    bench = _bench()
    doc = bench.measure_loop(rounds=2, steps=300)
    for key in ("loop_over_mj_step", "mujoco_over_analytic", "loop_us_per_step",
                "bare_mj_step_us_per_step", "analytic_us_per_step", "python_loop_over_mj_step"):
        assert math.isfinite(doc[key]) and doc[key] > 0, key
    assert doc["repeat_runs_identical"] and doc["compiled_equals_python"]
    text, summary = bench.table({
        "loop": doc,
        "run": {"peak_rss_mb": 1.0, "output_over_loop": 0.5, "npz_s": 1.0, "rrd_s": 0.1,
                "loop_s": 2.2, "run_scenario_s": 3.5},
        "parallel": {"jobs": 2, "parallel_efficiency": 0.9, "sum_single_core_s": 8.8,
                     "serial_wall_s": 9.0, "parallel_wall_s": 5.0, "wall_over_loop_bound": 1.2,
                     "sum_loop_s": 8.0,
                     "report_s": 2.0, "paper_rrd_s": 0.5,
                     "machine": {"efficiency": 0.8, "alone_us_per_step": 20.0,
                                 "together_us_per_step": 25.0},
                     "parallel_efficiency_over_machine": 1.1,
                     "wall_over_parallel_loop_bound": 1.1,
                     "parallel_efficiency_at_serial_loop_speed": 0.95,
                     "breakdown": {"totals": dict.fromkeys(
                         ("start_s", "loop_s", "kernel_load_s", "run_other_s", "gaps_s",
                          "tail_idle_s"), 1.0)}},
        "video": {"video_over_renderer": 1.2, "render_video_s_per_frame": 0.02,
                  "renderer_alone_s_per_frame": 0.016},
        "algebraic": {k: v for p in ("analytic", "mujoco")
                      for k, v in ((f"algebraic_over_sampled_{p}", 1.1),
                                   (f"{p}_sampled_us_per_step", 1.0),
                                   (f"{p}_algebraic_us_per_step", 1.1))},
        "gym": {"gym_over_mj_step": 1.8, "gym_checked_over_mj_step": 1.9,
                "python_loop_over_mj_step": 1.9,
                "gym_us_per_step": 12.0, "gym_checked_us_per_step": 12.5,
                "bare_mj_step_us_per_step": 6.9},
        "plan": {"plan_factory_s": 0.9, "plan_factory_cpu_s": 0.8, "nodes": 50,
                 "length_m": 25.0},
        "laser": {"laser_over_loop": 0.05, "laser_loop_us_per_step": 21.0,
                  "loop_us_per_step": 20.0},
        "controllers": {"builtin_over_mj_step": 1.07, "contract_over_mj_step": 1.1,
                        "python_controller_over_mj_step": 1.6, "bare_us_per_step": 7.0,
                        "builtin_us_per_step": 7.5, "contract_us_per_step": 7.7,
                        "python_us_per_step": 11.2, "contract_compile_s": 9.0},
    })
    assert set(summary) == set(bench.TARGETS)
    assert summary["output_over_loop"]["pass"] is False and "FAIL" in text
    assert summary["parallel_efficiency"]["pass"] is True
    assert summary["python_controller_over_mj_step"]["pass"] is False


def test_bench_laser_figure_is_a_ratio_of_loops_with_and_without_it():
    bench = _bench()
    doc = bench.measure_laser(rounds=1, steps=300)
    assert doc["replans"] == 0
    for key in ("loop_us_per_step", "laser_loop_us_per_step"):
        assert math.isfinite(doc[key]) and doc[key] > 0, key
    assert math.isfinite(doc["laser_over_loop"])
    text, summary = bench.table({"laser": doc})  # one case alone (--only laser)
    assert set(summary) == {"laser_over_loop"} and "laser / loop time" in text


def test_bench_parallel_figure_on_a_subset_says_where_the_time_went():
    bench = _bench()
    doc = bench.measure_parallel(0.5, 2, {"trajectories": ["circle"], "controllers": ["pd", "afc"],
                                          "disturbances": ["none"], "plants": ["analytic"]},
                                machine_steps=300, machine_rounds=1, rounds=2)
    assert doc["runs"] == 2 and len(doc["single_core_run_s"]) == 2
    # Two rounds: the lower of their efficiencies gives the figures, both are kept.
    effs = [r["parallel_efficiency"] for r in doc["per_round"]]
    assert len(effs) == 2 and doc["parallel_efficiency"] == min(effs)
    assert doc["bytecode_cached"] in (True, False)
    text, summary = bench.table({"parallel": doc})
    assert "each of 2 rounds" in text and {"parallel_efficiency", "wall_over_loop_bound"} <= set(
        summary)
    assert 0 < doc["parallel_efficiency"] and doc["sum_loop_s"] <= doc["sum_single_core_s"]
    # The serial side ran in its own process: the batch's wall holds its runs, one after another.
    assert doc["serial_wall_s"] >= doc["sum_single_core_s"] > 0
    assert doc["parallel_efficiency"] == pytest.approx(
        doc["serial_wall_s"] / (2 * doc["parallel_wall_s"]))
    b = doc["breakdown"]
    assert sum(w["runs"] for w in b["workers"].values()) == 2
    t = b["totals"]
    # Every second of the workers' time is in one of the parts (the never-used workers aside).
    used = len(b["workers"])
    parts = t["start_s"] + t["run_s"] + t["gaps_s"] + t["tail_idle_s"]
    assert parts == pytest.approx(used * doc["parallel_wall_s"], rel=0.05, abs=0.2)
    assert doc["report_s"] >= doc["paper_rrd_s"] > 0
    m = doc["machine"]
    assert m["alone_us_per_step"] > 0 and m["together_us_per_step"] > 0
    assert doc["parallel_efficiency_over_machine"] == pytest.approx(
        doc["parallel_efficiency"] / m["efficiency"])


def test_bench_cluster_figure_runs_the_matrix_twice_on_kept_workers():
    pytest.importorskip("distributed")
    bench = _bench()
    doc = bench.measure_cluster(0.5, 2, {"trajectories": ["circle"], "controllers": ["pd", "afc"],
                                         "plants": ["analytic"]})
    assert doc["runs"] == 4  # the disturbances none and paper
    # The second batch is the first one's (measure_cluster compares their metrics), without
    # the workers' start: it cannot take longer than the first by more than the noise.
    assert doc["warm_wall_s"] < doc["cold_wall_s"]
    assert doc["one_time_s"] == pytest.approx(doc["cold_wall_s"] - doc["warm_wall_s"])
    assert 0 < doc["warm_loop_s"] < doc["warm_run_s"]
    assert doc["warm_wall_over_loop_bound"] == pytest.approx(
        doc["warm_wall_s"] / (1.1 * doc["warm_loop_s"] / 2))
    text, summary = bench.table({"cluster": doc})
    assert summary == {} and "kept workers" in text  # information: no target of its own


def test_bench_algebraic_figures_are_ratios_per_plant():
    bench = _bench()
    doc = bench.measure_algebraic(rounds=1, steps=200)
    for plant in ("analytic", "mujoco"):
        for key in (f"algebraic_over_sampled_{plant}", f"{plant}_sampled_us_per_step",
                    f"{plant}_algebraic_us_per_step"):
            assert math.isfinite(doc[key]) and doc[key] > 0, key


def test_bench_gym_figure_is_a_ratio_to_bare_mj_step():
    bench = _bench()
    doc = bench.measure_gym(rounds=1, steps=200)
    for key in ("gym_over_mj_step", "gym_checked_over_mj_step", "gym_us_per_step",
                "bare_mj_step_us_per_step"):
        assert math.isfinite(doc[key]) and doc[key] > 0, key
    text, summary = bench.table({"gym": doc})  # one case alone (--only gym)
    assert set(summary) == {"gym_over_mj_step"} and "Gymnasium step" in text


def test_inertia_table_is_kept_on_disk_and_read_back_exactly(tmp_path, monkeypatch):
    from wmr_mj.controllers import inertia

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("WMR_MJ_NO_CACHE", raising=False)
    # A coarse table (quick to compute), whose error estimate warns: the warning must survive.
    cfg = inertia.FuzzyInertiaConfig(table_points=65)
    monkeypatch.delitem(inertia._TABLES, cfg, raising=False)
    coarse = pytest.warns(RuntimeWarning, match="raise table_points")
    with coarse:
        computed = inertia.FuzzyInertia(cfg)
    files = list((tmp_path / "wmr-mj").glob("inertia-table-*.npz"))
    assert len(files) == 1
    inertia._TABLES.pop(cfg)
    with pytest.warns(RuntimeWarning, match="raise table_points"):
        loaded = inertia.FuzzyInertia(cfg)
    for name in ("table_phi", "table_inr", "table_inl"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(computed, name))
    assert loaded.table_error_estimate == computed.table_error_estimate
    assert loaded.estimate(0.3) == computed.estimate(0.3)
    # A damaged file is recomputed (and replaced), never trusted.
    files[0].write_bytes(b"not an npz")
    inertia._TABLES.pop(cfg)
    with pytest.warns(RuntimeWarning, match="raise table_points"):
        again = inertia.FuzzyInertia(cfg)
    np.testing.assert_array_equal(again.table_inr, computed.table_inr)
    # WMR_MJ_NO_CACHE: nothing read or written.
    monkeypatch.setenv("WMR_MJ_NO_CACHE", "1")
    assert inertia._disk_cache_path(cfg) is None
    inertia._TABLES.pop(cfg)
