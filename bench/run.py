"""The performance figures of the README, measured on this machine in one run.

    .venv/bin/python bench/run.py            # 6 to 12 minutes; writes bench/results.json
    .venv/bin/python bench/run.py --quick    # about 30 s: a smoke run of the same figures

--quick times 60 s runs for the parallel figure and a 6 s clip for the video: worker start-up
(about 1.5 s: imports, numba's cache, rerun, the fuzzy table) and the renderer's and ffmpeg's
start weigh far more there than in `wmr-mj paper` or a real clip, so only the full run's figures
5 and 6 are the targets' measure.

Every figure is a ratio of two things measured here, in this process or its children, so that it
means the same on a faster or slower machine. The machine is shared and noisy: the in-process
costs are CPU time of this thread (time.thread_time), measured in interleaved rounds (ours, the
baseline, ours, the baseline, ...) and summarised by the median of the per-round ratios, so that
a neighbour's burst of load slows both sides of a ratio alike.

1. loop / bare mj_step: `run_loop` on the MuJoCo plant (PD-AFC, fuzzy IN, sensor noise on both
   sensors, a sinusoidal disturbance, the log written every step), which takes the compiled loop
   (wmr_mj/compiled_loop.py), against a plain Python `for` loop calling `mujoco.mj_step` on the
   plant's own model and data, from the same initial state. The disturbance is the paper's shape
   at 1 N m: at the paper's 10 kN m the MuJoCo chassis is thrown off the floor and the run
   diverges within 10 ms (docs/paper-mapping.md), which times nothing. For information: the
   same run in the Python loop (what a user's own controller or plant gets), and mj_step with
   the run's own torques and disturbance replayed into ctrl and qfrc_applied (a driven robot
   costs MuJoCo more per step than a coasting one: that part of the gap is physics).
2. analytic / MuJoCo: the same loop and controller on the analytic plant, per simulated second.
3. memory: peak RSS (getrusage RUSAGE_CHILDREN) of a child process doing one 360 s MuJoCo run
   end to end with `run_scenario` (all of its files: npz, rrd, metrics.json).
4. output cost: in that same child, the time of `atomic_savez` (timeseries.npz) and
   `record_runs` (run.rrd, without the first import of rerun, timed apart) against the run's
   loop time.
5. parallel efficiency: the paper matrix (36 runs) through the engine (`wmr_mj.engine.execute`),
   first serially as `paper --jobs 1` runs it, then on a pool of --jobs workers as `paper
   --jobs N` does, each in a fresh process that has done the command's own imports
   (bench/batch_child.py: the batch's wall time, its first runs' one-time imports and kernel
   loads and the workers' start included, and the engine's per-run spans): the serial wall
   over (workers x the pool's wall). With it,
   where the workers' time went (process start, kernels loaded, loops, building and writing,
   the idle tail) and the target wall <= 1.1 x (sum of loop times / workers). The figures,
   report and paper.rrd that `wmr-mj paper` writes after its runs are timed apart (one core;
   write_report's parts in `report_parts`), and the matrix's files measured by kind
   (`file_bytes`, `total_mb`).
   Beside it, the machine's own ceiling (`machine`): the bench loop alone in one process, then
   in --jobs processes at once, no engine and no files; efficiency over that ceiling is
   `parallel_efficiency_over_machine`, and the wall against the pool's own loop times (as they
   ran, sharing the cores) `wall_over_parallel_loop_bound`. On Linux the share of the vCPUs'
   time the hypervisor gave to other guests is read from /proc/stat during each (`steal`,
   `parallel_steal`), and `bytecode_cached` says whether the workers found the installed
   packages' compiled bytecode (without it each worker compiles its imports, and the bench
   warns).
   The serial phase and the pool's run a minute or two apart can meet different neighbours on
   a shared machine: the whole figure is measured in rounds (--parallel-rounds, 3; 1 with
   --quick), and the round of the median efficiency gives the figures and their breakdown,
   every round's in `per_round`. `parallel_efficiency_at_serial_loop_speed` is the engine's own
   share, for information: the efficiency had the pool's loops run as fast as the serial ones.
   `--only parallel --trajectories circle --matrix-duration 60` measures a subset.
   Then, for information (`cluster`), the same matrix twice on workers kept between batches:
   a local Dask cluster of --jobs workers started with `dask scheduler` / `dask worker` on
   127.0.0.1. The first batch pays the workers' one-time costs and the second none
   (`one_time_s`, what keeping the workers saves a command); the second batch's wall against
   1.1 x its own loop times / workers (`warm_wall_over_loop_bound`) is the bound with only each
   run's own building, metrics and writing beside the loops.
6. video: `render_video` (the whole call: scene lines, text, H.264 encoding) per frame against
   `mujoco.Renderer` alone (mj_forward, update_scene, render) on the same frames, size and options.
7. the algebraic AFC loop: `run_loop` (compiled) with controller.afc_loop = "algebraic" against
   the same scenario with the sampled loop, per step, on each plant. The bench scenario without
   its sensor noise (the algebraic loop reads the plant's response, not the sensors, and refuses
   noise), on both sides.
8. a plan on the factory map: `wmr_mj.planning.planner.plan` on a fresh `builtin_map("factory")`
   (its grid built, then the search and smoothing), wall-clock seconds, the median of a few
   rounds. A time, not a ratio: the target is one.
9. Gymnasium step / bare mj_step: `step` of `gymnasium.make("wmr_mj/Tracking-v0")` on the bench
   scenario (MuJoCo), given PD-AFC's torques of the same run as its actions (numpy arrays made
   beforehand), against the bare mj_step loop of figure 1 on the environment's model and data
   from the same initial state. For information: the same with Gymnasium's passive checker
   wrapped around it (`disable_env_checker=False`), and the Python loop of figure 1 in the same
   rounds (on a loaded machine Python code slows more than MuJoCo's C: this shows by how much
   at the time).
10. the laser: `run_loop` (compiled, MuJoCo) of the bench controller on the planned path through
   the factory map with `sensors.laser` at its defaults (31 rays at 10 Hz: MuJoCo's
   rangefinders, each scan read, and the re-planner's look at it) against the same run without
   the laser, in interleaved rounds. The factory has no obstacle its map lacks, so nothing is
   re-planned: a re-plan is an event, timed by the plan itself (figure 8, and metrics.json's
   laser.plan_s_max).

11. controllers of one's own against bare mj_step, interleaved in the same rounds as the built-in
   PD-AFC (compiled) and the bare loop, on the bench scenario (MuJoCo): `FastPD` below, written
   to the kernel contract (docs/api.md) in this file, compiled (its compilation, once per
   process, not timed: reported as `contract_compile_s`); and `PlainP`, a trivial controller
   with only reset() and step(obs, ref), called back from the compiled loop body
   (wmr_mj/callback.py; run_loop's default for such a controller).

    .venv/bin/python bench/run.py --only gym    # one figure; the others in --out are kept
    .venv/bin/python bench/run.py --only loop,controllers --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Offscreen rendering for the video figure: chosen before mujoco is first imported.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import math  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from wmr_mj.build import RunParts, build, initial_state  # noqa: E402
from wmr_mj.controllers.kinematics import wheel_accelerations  # noqa: E402
from wmr_mj.loop import run_loop  # noqa: E402
from wmr_mj.scenario import resolve  # noqa: E402
from wmr_mj.schema import PHI, PX, PY, WL, WR  # noqa: E402

# The timed scenario: the target's "PD-AFC with the fuzzy estimate, sensors and disturbance".
BENCH_OVERRIDES: dict[str, Any] = {
    "controller.name": "pd-afc",
    "disturbance.name": "paper",
    "disturbance.amplitude": 1.0,
    "sensors.accel_noise_std": 0.01,
    "sensors.torque_noise_std": 0.001,
    "trajectory.period": 360.0,  # the paper's speed on the 5 m circle, whatever the duration
}

TARGETS = {
    "loop_over_mj_step": ("<=", 1.5),
    "mujoco_over_analytic": (">=", 3.0),
    "parallel_efficiency": (">=", 0.9),
    "wall_over_loop_bound": ("<=", 1.0),
    "peak_rss_mb": ("<", 400.0),
    "output_over_loop": ("<", 0.05),
    "video_over_renderer": ("<=", 1.5),
    "algebraic_over_sampled_analytic": ("<=", 1.5),
    "algebraic_over_sampled_mujoco": ("<=", 3.0),
    "gym_over_mj_step": ("<=", 2.0),
    "plan_factory_s": ("<", 2.0),
    "laser_over_loop": ("<=", 0.10),
    "builtin_over_mj_step": ("<=", 1.1),
    "contract_over_mj_step": ("<=", 1.2),
    "python_controller_over_mj_step": ("<=", 1.5),
}


# The cases main() measures, in its order (--only picks among them).
CASES = ("run", "loop", "video", "algebraic", "parallel", "cluster", "plan", "gym", "laser",
         "controllers")


def scenario(plant: str, duration: float) -> dict[str, Any]:
    return resolve(None, {**BENCH_OVERRIDES, "plant": plant, "duration": duration})


# --- 1, 2: the loop against bare mj_step, and the analytic plant against MuJoCo ----------------

def _restart(parts: RunParts) -> None:
    """The plant and controller back at the run's initial state, as build() left them."""
    parts.plant.reset(*initial_state(parts.ref[0], parts.params))
    parts.controller.reset()


def _loop_cost(parts: RunParts, n: int, compiled: bool = True,
               controller: Any = None) -> tuple[float, np.ndarray]:
    """CPU seconds per step of run_loop over n steps, and its log. `compiled=False`: the
    Python loop (what a user's own controller or plant runs in); `controller` instead of the
    scenario's."""
    _restart(parts)
    t0 = time.thread_time()
    res = run_loop(parts.plant, controller or parts.controller, parts.ref, parts.dist,
                   parts.sensors, n, compiled=compiled)
    cost = (time.thread_time() - t0) / n
    if res.status != "ok":
        raise RuntimeError(f"the timed run ended {res.status}: {res.reason}")
    return cost, res.log


def _bare_cost(parts: RunParts, n: int) -> float:
    """CPU seconds per step of a plain Python loop of mj_step on the plant's model and data."""
    _restart(parts)
    m, d = parts.plant.model, parts.plant.data
    t0 = time.thread_time()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return (time.thread_time() - t0) / n


def _replay_cost(parts: RunParts, log: np.ndarray, n: int) -> float:
    """CPU seconds per step of mj_step with the logged run's torques and disturbance written to
    ctrl and qfrc_applied first: the bare loop on the physics of the controlled run (a driven
    robot costs MuJoCo more per step than one coasting with zero torque)."""
    _restart(parts)
    plant = parts.plant
    m, d = plant.model, plant.data
    ctrl, qfrc = d.ctrl, d.qfrc_applied
    ar, al, vr, vl = plant._ar, plant._al, plant._vr, plant._vl
    rows = log[:n, 8:12].tolist()  # tau_r, tau_l, dist_r, dist_l
    t0 = time.thread_time()
    for tr, tl, dr, dl in rows:
        ctrl[ar] = tr
        ctrl[al] = tl
        qfrc[vr] = dr
        qfrc[vl] = dl
        mujoco.mj_step(m, d)
    return (time.thread_time() - t0) / n


def measure_loop(rounds: int, steps: int) -> dict[str, Any]:
    duration = steps * 0.001
    mj = build(scenario("mujoco", duration))
    an = build(scenario("analytic", duration))
    _loop_cost(mj, min(steps, 500))  # warm-up: first-call costs, caches
    _loop_cost(an, min(steps, 500))
    _loop_cost(mj, min(steps, 500), compiled=False)
    loop, bare, replay, analytic, python = [], [], [], [], []
    logs: dict[str, list[np.ndarray]] = {"mujoco": [], "analytic": [], "python": []}
    for _ in range(rounds):
        c, log = _loop_cost(mj, steps)
        loop.append(c)
        logs["mujoco"].append(log)
        bare.append(_bare_cost(mj, steps))
        replay.append(_replay_cost(mj, log, steps))
        c, log = _loop_cost(mj, steps, compiled=False)
        python.append(c)
        logs["python"].append(log)
        c, log = _loop_cost(an, steps)
        analytic.append(c)
        logs["analytic"].append(log)
    deterministic = all(np.array_equal(ls[0], x, equal_nan=True)
                        for ls in logs.values() for x in ls[1:])
    # The compiled loop is the Python loop compiled: the same bits (tests/test_compiled_loop.py).
    same_bits = np.array_equal(logs["mujoco"][0], logs["python"][0], equal_nan=True)
    return {
        "what": f"{rounds} interleaved rounds of {steps} steps (dt 1 ms) from the same initial "
                "state; CPU time of this thread; medians",
        "rounds": rounds, "steps": steps,
        "loop_us_per_step": 1e6 * statistics.median(loop),
        "bare_mj_step_us_per_step": 1e6 * statistics.median(bare),
        "analytic_us_per_step": 1e6 * statistics.median(analytic),
        "replayed_mj_step_us_per_step": 1e6 * statistics.median(replay),
        "loop_over_mj_step": statistics.median(a / b for a, b in zip(loop, bare, strict=True)),
        "loop_over_replayed_mj_step": statistics.median(
            a / b for a, b in zip(loop, replay, strict=True)),
        "ours_us_per_step": 1e6 * statistics.median(a - b for a, b in zip(loop, bare,
                                                                          strict=True)),
        "mujoco_over_analytic": statistics.median(a / b for a, b in zip(loop, analytic,
                                                                        strict=True)),
        "python_loop_us_per_step": 1e6 * statistics.median(python),
        "python_loop_over_mj_step": statistics.median(
            a / b for a, b in zip(python, bare, strict=True)),
        "repeat_runs_identical": deterministic,
        "compiled_equals_python": same_bits,
    }


# --- 7: the algebraic AFC loop against the sampled one ------------------------------------------

def measure_algebraic(rounds: int, steps: int) -> dict[str, Any]:
    duration = steps * 0.001
    quiet = {"sensors.accel_noise_std": 0.0, "sensors.torque_noise_std": 0.0}
    parts = {(plant, loop): build(resolve(None, {**BENCH_OVERRIDES, **quiet, "plant": plant,
                                                 "duration": duration,
                                                 "controller.afc_loop": loop}))
             for plant in ("analytic", "mujoco") for loop in ("sampled", "algebraic")}
    for p in parts.values():
        _loop_cost(p, min(steps, 500))  # warm-up: compiling, caches
    cost: dict[tuple[str, str], list[float]] = {k: [] for k in parts}
    for _ in range(rounds):
        for key, p in parts.items():
            cost[key].append(_loop_cost(p, steps)[0])
    out: dict[str, Any] = {
        "what": f"{rounds} interleaved rounds of {steps} steps per plant and AFC loop, compiled; "
                "the bench scenario without sensor noise; CPU time of this thread; medians",
        "rounds": rounds, "steps": steps,
    }
    for plant in ("analytic", "mujoco"):
        alg, smp = cost[(plant, "algebraic")], cost[(plant, "sampled")]
        out[f"{plant}_sampled_us_per_step"] = 1e6 * statistics.median(smp)
        out[f"{plant}_algebraic_us_per_step"] = 1e6 * statistics.median(alg)
        out[f"algebraic_over_sampled_{plant}"] = statistics.median(
            a / b for a, b in zip(alg, smp, strict=True))
    return out


# --- 8: the Gymnasium environment's step against bare mj_step ----------------------------------

def measure_gym(rounds: int, steps: int) -> dict[str, Any]:
    import gymnasium

    import wmr_mj  # noqa: F401  (registers wmr_mj/Tracking-v0)

    duration = steps * 0.001
    sc = scenario("mujoco", duration)
    env = gymnasium.make("wmr_mj/Tracking-v0", scenario=sc)
    checked = gymnasium.make("wmr_mj/Tracking-v0", scenario=sc, disable_env_checker=False)
    raw = env.unwrapped
    parts = build(sc)
    actions = [np.array(row) for row in _loop_cost(parts, steps)[1][:, 8:10].tolist()]

    def env_cost(e: Any) -> float:
        e.reset(seed=int(sc["seed"]))
        step = e.step
        t0 = time.thread_time()
        for a in actions:
            step(a)
        return (time.thread_time() - t0) / steps

    def bare_cost() -> float:
        raw.reset(seed=int(sc["seed"]))
        m, d = raw.plant.model, raw.plant.data
        t0 = time.thread_time()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        return (time.thread_time() - t0) / steps

    env_cost(env)  # warm-up
    bare_cost()
    _loop_cost(parts, min(steps, 500), compiled=False)
    env_cost(checked)
    made, wrapped, bare, python = [], [], [], []
    for _ in range(rounds):
        made.append(env_cost(env))
        bare.append(bare_cost())
        wrapped.append(env_cost(checked))
        python.append(_loop_cost(parts, steps, compiled=False)[0])
    return {
        "what": f"{rounds} interleaved rounds of {steps} steps (dt 1 ms) from the same initial "
                "state, PD-AFC's torques of the bench run as actions; CPU time of this thread; "
                "medians",
        "rounds": rounds, "steps": steps,
        "gym_us_per_step": 1e6 * statistics.median(made),
        "gym_checked_us_per_step": 1e6 * statistics.median(wrapped),
        "bare_mj_step_us_per_step": 1e6 * statistics.median(bare),
        "gym_over_mj_step": statistics.median(a / b for a, b in zip(made, bare, strict=True)),
        "gym_checked_over_mj_step": statistics.median(
            a / b for a, b in zip(wrapped, bare, strict=True)),
        # The Python loop of figure 1 (PD-AFC included) in the same rounds: how much the
        # machine's load weighs on Python against MuJoCo's C at this moment.
        "python_loop_over_mj_step": statistics.median(
            a / b for a, b in zip(python, bare, strict=True)),
    }


# --- 11: controllers of one's own --------------------------------------------------------------

class PlainP:
    """A trivial controller of one's own: reset() and step(obs, ref) only (called back from the
    compiled body)."""

    def reset(self) -> None:
        pass

    def step(self, o: Any, ref: Any) -> tuple[float, float]:
        return 0.5 * (ref[0] - o.px), 0.5 * (ref[1] - o.py)


class FastPD:
    """A PD on P of one's own, written to the kernel contract (docs/api.md): compiled."""

    def __init__(self, params: Any, kp: float = 25.0, kd: float = 10.0,
                 inertia: float = 0.24) -> None:
        self.constants = np.array([kp, kd, inertia, params.r, params.b, params.d,
                                   0.5 * params.r])
        self.state = np.zeros(0)

    def reset(self) -> None:
        pass

    def kernel(self) -> Callable[..., tuple[float, float]]:
        return fast_pd_step


def fast_pd_step(c, s, ob, ref, resp, x):
    """FastPD's step: plain scalar code over the observation array and the reference row."""
    kp, kd, inertia, r, b, d, half_r = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    co, si = math.cos(ob[PHI]), math.sin(ob[PHI])
    v, w = half_r * (ob[WR] + ob[WL]), half_r * (ob[WR] - ob[WL]) / b
    ux = ref[4] + kd * (ref[2] - (v * co - d * w * si)) + kp * (ref[0] - ob[PX])
    uy = ref[5] + kd * (ref[3] - (v * si + d * w * co)) + kp * (ref[1] - ob[PY])
    acc_r, acc_l = wheel_accelerations(ux, uy, co, si, v, w, d, b, r)
    return inertia * acc_r, inertia * acc_l


def measure_controllers(rounds: int, steps: int) -> dict[str, Any]:
    mj = build(scenario("mujoco", steps * 0.001))
    builtin, fast, plain = mj.controller, FastPD(mj.params), PlainP()
    t0 = time.perf_counter()
    _loop_cost(mj, 10, controller=fast)  # compiles (afresh in each process: not ours)
    compile_s = time.perf_counter() - t0
    for c in (builtin, plain):
        _loop_cost(mj, min(steps, 500), controller=c)  # warm-up
    cost: dict[str, list[float]] = {"bare": [], "builtin": [], "contract": [], "python": []}
    for _ in range(rounds):
        cost["bare"].append(_bare_cost(mj, steps))
        cost["builtin"].append(_loop_cost(mj, steps, controller=builtin)[0])
        cost["contract"].append(_loop_cost(mj, steps, controller=fast)[0])
        cost["python"].append(_loop_cost(mj, steps, controller=plain)[0])
    out: dict[str, Any] = {
        "what": f"{rounds} interleaved rounds of {steps} steps on MuJoCo (bench scenario): bare "
                "mj_step, PD-AFC compiled, FastPD (kernel contract) compiled, PlainP called "
                "back from the compiled body; CPU time of this thread; medians of the per-round "
                "ratios",
        "rounds": rounds, "steps": steps, "contract_compile_s": compile_s,
    }
    for key in ("bare", "builtin", "contract", "python"):
        out[f"{key}_us_per_step"] = 1e6 * statistics.median(cost[key])
    for key, name in (("builtin", "builtin_over_mj_step"),
                      ("contract", "contract_over_mj_step"),
                      ("python", "python_controller_over_mj_step")):
        out[name] = statistics.median(a / b for a, b in zip(cost[key], cost["bare"],
                                                            strict=True))
    return out


# --- 3, 4: memory and output cost of one 360 s run, in a child process --------------------------

def child_run(duration: float, out: str) -> None:
    """The child's side of measure_run: one run_scenario, its output writers timed."""
    import wmr_mj.outputs.recording as recording
    import wmr_mj.runner as runner

    spent: dict[str, float] = {"npz_s": 0.0, "rrd_s": 0.0, "rerun_import_s": 0.0}

    def timed(fn: Callable[..., Any], key: str) -> Callable[..., Any]:
        def wrapper(*args: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                spent[key] += time.perf_counter() - t0
        return wrapper

    def record_runs(*args: Any, **kw: Any) -> Any:
        # rerun is imported once per process, by the first record_runs (a batch worker's first
        # run): timed apart, at the moment the real flow imports it.
        t0 = time.perf_counter()
        import rerun  # noqa: F401

        spent["rerun_import_s"] = time.perf_counter() - t0
        return timed(real_record_runs, "rrd_s")(*args, **kw)

    real_record_runs = recording.record_runs
    runner.atomic_savez = timed(runner.atomic_savez, "npz_s")
    recording.record_runs = record_runs
    t0 = time.perf_counter()
    res = runner.run_scenario(scenario("mujoco", duration), out, rerun=True, progress=False)
    total = time.perf_counter() - t0
    print(json.dumps({"status": res["status"], "loop_s": res["timing"]["wall_s"],
                      "run_scenario_s": total, **spent,
                      "self_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def measure_run(duration: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="wmr-bench-") as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, __file__, "--child-run", str(duration), tmp],
                              capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        doc = json.loads(proc.stdout.strip().splitlines()[-1])
        sizes = {p.name: p.stat().st_size for p in Path(tmp).iterdir()}
    if rss <= before:
        # An earlier child was larger: RUSAGE_CHILDREN holds the largest so far.
        rss = round(doc["self_maxrss_mb"] * 1024)
    out_s = doc["npz_s"] + doc["rrd_s"]
    return {
        "what": f"one {duration:g} s MuJoCo run (bench scenario) by run_scenario in a child "
                "process, all files written",
        "status": doc["status"],
        "peak_rss_mb": rss / 1024,
        "loop_s": doc["loop_s"], "npz_s": doc["npz_s"], "rrd_s": doc["rrd_s"],
        "run_scenario_s": doc["run_scenario_s"], "process_s": wall,
        "rerun_import_s": doc["rerun_import_s"],
        "output_over_loop": out_s / doc["loop_s"],
        "output_over_run": out_s / doc["run_scenario_s"],
        "file_bytes": sizes,
    }


# --- 5: parallel efficiency of the paper matrix -------------------------------------------------

def bench_matrix(duration: float, subset: dict[str, list[str] | None] | None = None
                 ) -> list[dict[str, Any]]:
    """The paper matrix itself (its 36 runs: the disturbances none and paper): the target is
    `wmr-mj paper`'s efficiency. A smaller matrix (`subset`) mostly measures the workers'
    start-up, which a real matrix pays once."""
    from wmr_mj.batch import paper_matrix

    return paper_matrix(duration, **_matrix_args(subset))


def _matrix_args(subset: dict[str, list[str] | None] | None) -> dict[str, Any]:
    """paper_matrix's keyword arguments for bench_matrix (JSON: the serial batch's child gets
    them too)."""
    sub = {"disturbances": ["none", "paper"], **{k: v for k, v in (subset or {}).items() if v}}
    kw = {k: v for k, v in sub.items() if k != "plants"}
    return {**kw, "plants": list(sub.get("plants") or ("mujoco", "analytic"))}


def _batch_in_child(duration: float, subset: dict[str, list[str] | None] | None,
                    names: list[str], out: Path, jobs: int) -> dict[str, Any]:
    """The matrix through the engine in a fresh process (bench/batch_child.py), as `paper
    --jobs N` runs it: the batch's wall time (wall_s), its per-run spans and their clock's
    origin (the engine's Stats.spans and started_at) and its summary rows."""
    spec, result = out.with_name(out.name + "-spec.json"), out.with_name(out.name + "-result.json")
    spec.write_text(json.dumps({"duration": duration, "matrix": _matrix_args(subset),
                                "out": str(out), "jobs": jobs}))
    subprocess.run([sys.executable, str(Path(__file__).with_name("batch_child.py")), str(spec),
                    str(result)], check=True)
    doc = json.loads(result.read_text())
    if doc["names"] != names:
        raise RuntimeError("the batch's child built another matrix than this process")
    doc["spans"] = [tuple(s) for s in doc["spans"]]
    return doc


def _loop_s(doc: dict[str, Any]) -> tuple[float, float]:
    """(the loop's time without its kernels' one-time load, that load), from a metrics.json."""
    t = doc.get("timing") or {}
    compile_s = float(t.get("compile_s") or 0.0)
    return float(t.get("wall_s") or 0.0) - compile_s, compile_s


def _timed_report(out: Path, scenarios: list[dict[str, Any]], rows: list[dict[str, Any]],
                  duration: float) -> dict[str, float]:
    """write_report as `wmr-mj paper` calls it, timed; paper.rrd (record_runs) apart."""
    import wmr_mj.outputs.recording as recording
    import wmr_mj.outputs.report as report
    from wmr_mj.environment.registry import make_environment

    spent = {"paper_rrd_s": 0.0}
    real = report.record_runs if hasattr(report, "record_runs") else recording.record_runs

    def record_runs(*args: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return real(*args, **kw)
        finally:
            spent["paper_rrd_s"] += time.perf_counter() - t0

    recording.record_runs = record_runs
    obstacles = {}
    for sc in scenarios:
        env = make_environment(sc)
        if env is not None:
            obstacles[sc["trajectory"]["name"]] = env.obstacle_dicts()
    t0 = time.perf_counter()
    try:
        parts = report.write_report(out, rows, duration, {"wall_s": 0.0, "jobs": 2}, obstacles)
    finally:
        recording.record_runs = real
    total = time.perf_counter() - t0
    sizes: dict[str, int] = {}
    for f in out.rglob("*"):
        if f.is_file() and not f.name.startswith("."):
            # paper.rrd, summary.csv, ...; figures/*.png; */timeseries.npz, */run.rrd, ...
            kind = (f.name if f.parent == out else
                    f"{f.parent.name}/*{f.suffix}" if f.parent.name == "figures" else
                    f"*/{f.name}")
            sizes[kind] = sizes.get(kind, 0) + f.stat().st_size
    return {"report_s": total, "paper_rrd_s": spent["paper_rrd_s"],
            "figures_and_report_md_s": total - spent["paper_rrd_s"],
            # write_report's own parts: import_s, load_s, figures_s, paper_rrd_s, report_md_s
            "report_parts": parts or {},
            "file_bytes": sizes, "total_mb": sum(sizes.values()) / 1e6}


def _breakdown(stats: Any, docs: list[dict[str, Any]], names: list[str], wall: float,
               jobs: int) -> dict[str, Any]:
    """Where the parallel wall time went, per worker: waiting for its process to start and its
    first run to arrive, its runs (the loops, their kernels' one-time loads, the rest: building,
    writing), the gaps between runs, and the idle tail after its last run (the order's cost)."""
    by_name = dict(zip(names, docs, strict=True))
    t0 = stats.started_at
    workers: dict[str, dict[str, float]] = {}
    for name, worker, start, end, _cpu in sorted(stats.spans, key=lambda s: s[2]):
        w = workers.setdefault(worker, {"start_s": start - t0, "runs": 0, "run_s": 0.0,
                                        "loop_s": 0.0, "kernel_load_s": 0.0, "gaps_s": 0.0,
                                        "last_end": start})
        loop, comp = _loop_s(by_name[name])
        w["gaps_s"] += max(0.0, start - w["last_end"])
        w["runs"] += 1
        w["run_s"] += end - start
        w["loop_s"] += loop
        w["kernel_load_s"] += comp
        w["last_end"] = end
    for w in workers.values():
        w["tail_idle_s"] = t0 + wall - w.pop("last_end")
    idle_workers = max(0, jobs - len(workers))
    tot = {k: sum(w[k] for w in workers.values())
           for k in ("start_s", "run_s", "loop_s", "kernel_load_s", "gaps_s", "tail_idle_s")}
    tot["run_other_s"] = tot["run_s"] - tot["loop_s"] - tot["kernel_load_s"]
    tot["never_used_workers"] = idle_workers
    return {"workers": workers, "totals": tot,
            "note": "start_s: the worker's start (a fork, or a fresh interpreter and its "
                    "imports) and the resume check until its first run began; kernel_load_s: "
                    "numba's cached kernels loaded by a worker's first run of each kind; "
                    "run_other_s: building and writing each run; gaps_s: between runs on a "
                    "worker; tail_idle_s: idle after its last run until the batch ended (the "
                    "order's cost)"}


def _cpu_ticks() -> tuple[int, int] | None:
    """(all, steal) clock ticks of every CPU so far (Linux /proc/stat), None elsewhere: the
    share a hypervisor gave other guests while this machine's vCPUs wanted to run."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    ticks = [int(f) for f in fields]
    return sum(ticks[:8]), ticks[7] if len(ticks) > 7 else 0


def _steal(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    if before is None or after is None or after[0] <= before[0]:
        return None
    return (after[1] - before[1]) / (after[0] - before[0])


def bytecode_cached() -> bool:
    """Whether the installed packages the workers import have their compiled bytecode (pip
    writes it at install; `--no-compile`, PYTHONDONTWRITEBYTECODE at install time or a cleared
    __pycache__ leave none): without it every fresh worker process compiles each module it
    imports, seconds of start-up that a normal installation does not pay."""
    import importlib.util

    import numba
    import rerun
    import scipy

    return all(Path(importlib.util.cache_from_source(m.__file__)).is_file()
               for m in (numba, rerun, scipy))


def machine_child(steps: int) -> None:
    """The child's side of measure_machine: one compiled MuJoCo loop of the bench scenario,
    timed from the parent's go (a line on stdin) once every child has said it is ready."""
    parts = build(scenario("mujoco", steps * 0.001))
    _loop_cost(parts, min(steps, 2000))  # kernels loaded, caches warm
    print("ready", flush=True)
    sys.stdin.readline()
    t0 = time.perf_counter()
    _loop_cost(parts, steps)
    print((time.perf_counter() - t0) / steps, flush=True)


def measure_machine(jobs: int, steps: int = 60_000, rounds: int = 3) -> dict[str, Any]:
    """The machine's own ceiling on parallel efficiency for this work: the same compiled loop
    alone in one process, then in `jobs` processes at once (started together), in interleaved
    rounds; wall seconds per step, medians. No engine, no files: what the cores give when
    several loops share them."""

    def once(n: int) -> list[float]:
        procs = [subprocess.Popen([sys.executable, __file__, "--machine-child", str(steps)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                 for _ in range(n)]
        try:
            for p in procs:
                if p.stdout.readline().strip() != "ready":
                    raise RuntimeError("a timing child of the machine figure failed")
            for p in procs:
                p.stdin.write("go\n")
                p.stdin.flush()
            return [float(p.stdout.readline()) for p in procs]
        except BaseException:
            for p in procs:
                p.kill()
            raise
        finally:
            for p in procs:
                p.wait()

    alone, together = [], []
    ticks = _cpu_ticks()
    for _ in range(rounds):
        alone += once(1)
        together += once(jobs)
    a, t = statistics.median(alone), statistics.median(together)
    return {"alone_us_per_step": 1e6 * a, "together_us_per_step": 1e6 * t,
            "efficiency": a / t, "jobs": jobs, "steps": steps, "rounds": rounds,
            "steal": _steal(ticks, _cpu_ticks()),
            "what": f"the bench loop ({steps} steps, MuJoCo, compiled) alone, then {jobs} at "
                    "once in as many processes, interleaved rounds, wall time per step, "
                    "medians: the most any engine could reach on this machine"}


def _parallel_round(names: list[str], jobs: int, tmp: Path,
                    machine_steps: int, machine_rounds: int, duration: float,
                    subset: dict[str, list[str] | None] | None) -> dict[str, Any]:
    """One round of the parallel figure: the matrix serially, then on a pool of `jobs`, each in
    a fresh process (_batch_in_child, the same matrix rebuilt there from `duration` and
    `subset`), then the machine's ceiling; the pool's folder is left in `tmp` for the report."""
    from types import SimpleNamespace

    from wmr_mj.outputs.completeness import read_metrics

    for old in (tmp / "serial", tmp / "parallel"):
        shutil.rmtree(old, ignore_errors=True)
    serial = _batch_in_child(duration, subset, names, tmp / "serial", 1)
    serial_wall, spans = serial["wall_s"], serial["spans"]
    serial_docs = [read_metrics(tmp / "serial" / n) for n in names]
    times = [end - start for _, _, start, end, _ in spans]
    serial_cpu = sum(cpu for *_, cpu in spans)
    ticks = _cpu_ticks()
    pool = _batch_in_child(duration, subset, names, tmp / "parallel", jobs)
    steal = _steal(ticks, _cpu_ticks())
    parallel_wall, rows = pool["wall_s"], pool["rows"]
    par = SimpleNamespace(spans=pool["spans"], started_at=pool["started_at"])
    par_docs = [read_metrics(tmp / "parallel" / n) for n in names]
    machine = measure_machine(jobs, machine_steps, machine_rounds)
    breakdown = _breakdown(par, par_docs, names, parallel_wall, jobs)
    single = sum(times)
    loop_sum = sum(_loop_s(d)[0] for d in serial_docs)
    pool_loops = breakdown["totals"]["loop_s"]
    bound = 1.1 * loop_sum / jobs
    # Like with like: the serial batch and the pool's each in fresh processes, each timed
    # from the engine's call, so that each pays the one-time imports and kernel loads of the
    # processes it runs in.
    efficiency = serial_wall / (jobs * parallel_wall)
    return {
        "single_core_run_s": times, "sum_single_core_s": single, "serial_wall_s": serial_wall,
        "sum_loop_s": loop_sum,
        # CPU of every thread of the process during the serial runs: above their wall time,
        # the runs used a second core (threads of the libraries), which a busy pool lacks.
        "serial_cpu_s": serial_cpu, "serial_cpu_over_wall": serial_cpu / single,
        "parallel_cpu_s": sum(cpu for *_, cpu in par.spans),
        "parallel_wall_s": parallel_wall,
        # The vCPUs' time the hypervisor gave to other guests meanwhile (Linux).
        "parallel_steal": steal,
        "parallel_efficiency": efficiency,
        "machine": machine,
        "parallel_efficiency_over_machine": efficiency / machine["efficiency"],
        # The engine's own share: the wall less what the pool's loops took beyond the serial
        # loops (per worker), i.e. the efficiency had the loops run as fast two at a time as
        # one at a time. Information: not the target's figure.
        "parallel_efficiency_at_serial_loop_speed": serial_wall / (
            jobs * (parallel_wall - (pool_loops - loop_sum) / jobs)),
        # The parallel loops' own time, from the workers' spans: what the loops cost with
        # `jobs` of them sharing the machine.
        "wall_over_parallel_loop_bound": parallel_wall / (1.1 * pool_loops / jobs),
        "wall_over_loop_bound": parallel_wall / bound,
        "loop_bound_s": bound,
        "breakdown": breakdown,
        "_rows": rows,
    }


ROUND_FIGURES = ("parallel_efficiency", "wall_over_loop_bound", "parallel_efficiency_over_machine",
                 "parallel_efficiency_at_serial_loop_speed", "wall_over_parallel_loop_bound",
                 "parallel_steal")


def measure_parallel(duration: float, jobs: int = 2,
                     subset: dict[str, list[str] | None] | None = None,
                     machine_steps: int = 60_000, machine_rounds: int = 3,
                     rounds: int = 1) -> dict[str, Any]:
    """`rounds` rounds of serial, pool and machine (_parallel_round), one after another: the
    round of the median efficiency (the lower one of an even count) gives the figures and
    their breakdown; `per_round` holds every round's. This machine is shared, and a serial
    phase and a pool phase minutes apart can meet different neighbours: one round alone has
    swung by a fifth either way."""
    from wmr_mj.scenario import label

    scenarios = bench_matrix(duration, subset)
    names = [label(sc) for sc in scenarios]
    cached = bytecode_cached()
    if not cached:
        print("bench: warning: the installed packages have no cached bytecode: every worker "
              "will compile what it imports (reinstall them, or python -m compileall the "
              "environment's site-packages)", file=sys.stderr, flush=True)
    done: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="wmr-bench-") as tmp:
        for r in range(rounds):
            done.append(_parallel_round(names, jobs, Path(tmp), machine_steps,
                                        machine_rounds, duration, subset))
            if rounds > 1:
                print(f"bench: parallel round {r + 1}/{rounds}: efficiency "
                      f"{done[-1]['parallel_efficiency']:.3f}", file=sys.stderr, flush=True)
        # The report of the last round's pool folder (its figures do not depend on the round).
        report = _timed_report(Path(tmp) / "parallel", scenarios, done[-1]["_rows"], duration)
    order = sorted(range(rounds), key=lambda i: done[i]["parallel_efficiency"])
    chosen = done[order[(rounds - 1) // 2]]
    per_round = [{k: d[k] for k in (*ROUND_FIGURES, "serial_wall_s", "sum_single_core_s",
                                    "parallel_wall_s", "sum_loop_s")}
                 | {"pool_loop_s": d["breakdown"]["totals"]["loop_s"],
                    "machine_efficiency": d["machine"]["efficiency"]} for d in done]
    return {
        "what": f"the paper matrix, {len(scenarios)} runs of {duration:g} s, through the engine: "
                f"serially as `paper --jobs 1` runs it (wall, its one-time imports and kernel "
                f"loads included), then on a pool of {jobs} as `paper --jobs {jobs}` does (wall, "
                f"the workers' start and first loads included), each in a fresh process past the "
                f"command's own imports, then the machine's ceiling, {rounds} round(s), the "
                "median round's figures; then the report as `paper` writes it, timed apart",
        "runs": len(scenarios), "duration": duration, "jobs": jobs, "subset": subset or {},
        "rounds": rounds, "bytecode_cached": cached,
        **{k: v for k, v in chosen.items() if k != "_rows"},
        "per_round": per_round,
        **report,
    }


def measure_cluster(duration: float, jobs: int = 2,
                    subset: dict[str, list[str] | None] | None = None) -> dict[str, Any]:
    """The paper matrix on workers kept between batches: a local Dask cluster of `jobs`
    workers, the matrix run twice into fresh folders. The first batch pays each worker's
    one-time costs (imports, kernels, reference tables), the second none: their difference is
    what keeping the workers saves a command, and the second batch's wall against 1.1 x its
    own loop times / workers is the bound with only the per-run work (building, metrics,
    writing; the spans end before the files' trip to the client) beside the loops. For
    information: no target."""
    from distributed import Client

    from wmr_mj.dask_cluster import local_cluster
    from wmr_mj.engine import Dask, Job, Stats, execute
    from wmr_mj.scenario import label

    jobs_ = [Job(label(sc), sc) for sc in bench_matrix(duration, subset)]
    walls, stats, docs = [], [], []
    with local_cluster(jobs) as address, tempfile.TemporaryDirectory(prefix="wmr-bench-") as tmp:
        with Client(address, timeout=30, set_as_default=False) as client:
            for name in ("cold", "warm"):
                st = Stats()
                t0 = time.perf_counter()
                docs.append(execute(jobs_, Path(tmp) / name, Dask(client, address), stats=st))
                walls.append(time.perf_counter() - t0)
                stats.append(st)
    if [d.get("metrics") for d in docs[0]] != [d.get("metrics") for d in docs[1]]:
        raise RuntimeError("the cluster's two batches of one matrix differ")
    loops = sum(_loop_s(d)[0] for d in docs[1])
    runs = sum(end - start for _, _, start, end, _ in stats[1].spans)
    return {
        "what": f"the paper matrix, {len(jobs_)} runs of {duration:g} s, twice on a local Dask "
                f"cluster of {jobs} workers kept between the batches (`dask scheduler` / `dask "
                "worker` on 127.0.0.1): the first batch pays the workers' one-time costs, the "
                "second none",
        "runs": len(jobs_), "duration": duration, "jobs": jobs, "subset": subset or {},
        "cold_wall_s": walls[0], "warm_wall_s": walls[1], "one_time_s": walls[0] - walls[1],
        "warm_loop_s": loops, "warm_run_s": runs,
        "warm_other_per_run_ms": 1e3 * (runs - loops) / len(jobs_),
        "warm_wall_over_loop_bound": walls[1] / (1.1 * loops / jobs),
    }


# --- 6: video ----------------------------------------------------------------------------------

def _renderer_alone(model: mujoco.MjModel, qpos: np.ndarray, width: int, height: int) -> float:
    """Wall seconds per frame of mujoco.Renderer on the same frames, size and options as
    render_video (its model copy: MSAA off, no shadows; a free camera behind the robot)."""
    from wmr_mj.outputs.video import _render_model

    m = _render_model(model, width, height, shadows=False)
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.elevation = 6.0, -35.0
    frame = np.empty((height, width, 3), dtype=np.uint8)
    with mujoco.Renderer(m, height, width) as renderer:
        t0 = time.perf_counter()
        for q in qpos:
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            cam.lookat[:] = d.qpos[:3]
            renderer.update_scene(d, cam)
            renderer.render(out=frame)
        return (time.perf_counter() - t0) / len(qpos)


def measure_video(seconds: float, width: int = 640, height: int = 480) -> dict[str, Any]:
    from wmr_mj.outputs.video import render_video

    parts = build(scenario("mujoco", seconds))
    every = 33  # ~30 frames per simulated second: a real-time clip
    frames: list[tuple[int, np.ndarray]] = []
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors, parts.n,
                   on_frame=lambda k: frames.append((k, parts.plant.qpos())), frame_every=every)
    ks = np.array([k for k, _ in frames])
    qpos = np.stack([q for _, q in frames])
    p_xy = res.log[ks, 1:3]
    err = np.hypot(*(parts.ref[ks, :2] - p_xy).T)
    # Interleaved: Renderer alone, ours, alone, ours, alone. Each of ours is set against the mean
    # of the passes either side of it (ffmpeg runs beside us and feels the machine's load).
    alone = [_renderer_alone(parts.plant.model, qpos, width, height)]
    ours: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="wmr-bench-") as tmp:
        for _ in range(2):
            ours.append(render_video(Path(tmp) / "v.mp4", parts.plant.model, ks * parts.plant.dt,
                                     qpos, parts.ref[:, :2], p_xy, err, fps=30.0, width=width,
                                     height=height))
            alone.append(_renderer_alone(parts.plant.model, qpos, width, height))
    ratios = [o["seconds_per_frame"] / statistics.mean(alone[i:i + 2])
              for i, o in enumerate(ours)]
    loop_ratios = [o["loop_seconds_per_frame"] / statistics.mean(alone[i:i + 2])
                   for i, o in enumerate(ours)]
    doc = min(ours, key=lambda o: o["seconds_per_frame"])
    base = statistics.mean(alone)
    return {
        "what": f"{len(ks)} frames at {width}x{height}, no shadows; render_video's whole call "
                "(lines, text, H.264 encoding, set-up) per frame vs Renderer alone, 2 interleaved "
                "rounds, the mean of the two ratios; wall time",
        "frames": len(ks),
        "render_video_s_per_frame": doc["seconds_per_frame"],
        "render_video_loop_s_per_frame": doc["loop_seconds_per_frame"],
        "render_video_render_s_per_frame": doc["render_seconds_per_frame"],
        "renderer_alone_s_per_frame": base,
        "video_over_renderer": statistics.mean(ratios),
        "video_loop_over_renderer": statistics.mean(loop_ratios),
    }


def _laser_loop_cost(parts: RunParts, n: int) -> tuple[float, int]:
    """CPU seconds per step of run_loop with the laser's scans read and watched (as a run does,
    wmr_mj/laser_run.py), and the re-plans it made."""
    from wmr_mj.laser_run import LaserRun

    _restart(parts)
    laser = LaserRun(parts)
    t0 = time.thread_time()
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors, n,
                   on_scan=laser.on_scan, scan_every=parts.laser.period)
    cost = (time.thread_time() - t0) / n
    if res.status != "ok":
        raise RuntimeError(f"the timed run ended {res.status}: {res.reason}")
    return cost, laser.replans


def measure_laser(rounds: int, steps: int) -> dict[str, Any]:
    base = {**BENCH_OVERRIDES, "plant": "mujoco", "duration": steps * 0.001,
            "trajectory.name": "planned", "environment.name": "factory",
            "disturbance.amplitude": 0.1}
    del base["trajectory.period"]  # the planned path's own speed, the paper run's
    plain = build(resolve(None, base))
    laser = build(resolve(None, {**base, "sensors.laser": {"rays": 31}}))
    _loop_cost(plain, min(steps, 500))  # warm-up: compiling, caches
    _laser_loop_cost(laser, min(steps, 500))
    without, with_, replans = [], [], 0
    for _ in range(rounds):
        without.append(_loop_cost(plain, steps)[0])
        c, r = _laser_loop_cost(laser, steps)
        with_.append(c)
        replans += r
    spec = laser.laser
    return {
        "what": f"{rounds} interleaved rounds of {steps} steps (dt 1 ms), MuJoCo, compiled, the "
                f"planned path through the factory map, with and without a {spec.rays}-ray laser "
                f"at {spec.rate:g} Hz; CPU time of this thread; medians",
        "rounds": rounds, "steps": steps, "replans": replans,
        "loop_us_per_step": 1e6 * statistics.median(without),
        "laser_loop_us_per_step": 1e6 * statistics.median(with_),
        "laser_over_loop": statistics.median(
            (a - b) / b for a, b in zip(with_, without, strict=True)),
    }


def measure_plan(rounds: int) -> dict[str, Any]:
    from wmr_mj.environment.maps import builtin_map
    from wmr_mj.planning.planner import plan

    walls, cpus = [], []
    for _ in range(rounds):
        w0, c0 = time.perf_counter(), time.thread_time()
        p = plan(builtin_map("factory"))
        walls.append(time.perf_counter() - w0)
        cpus.append(time.thread_time() - c0)
    return {"plan_factory_s": statistics.median(walls), "plan_factory_cpu_s":
            statistics.median(cpus), "nodes": len(p.nodes), "length_m": p.length,
            "what": "plan on the factory map, grid built, median of the rounds (wall s)"}


# --- the table ---------------------------------------------------------------------------------

def _verdict(key: str, value: float) -> bool:
    op, target = TARGETS[key]
    return {"<=": value <= target, ">=": value >= target, "<": value < target}[op]


def _percent(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _rows(results: dict[str, Any]) -> list[tuple[str, str | None, float, str]]:
    """The table's rows of the figures in `results` (a run with --only has some of them)."""
    rows: list[tuple[str, str | None, float, str]] = []
    if "loop" in results:
        loop = results["loop"]
        rows += [
            ("loop / bare mj_step (per step)", "loop_over_mj_step", loop["loop_over_mj_step"],
             f"{loop['loop_us_per_step']:.2f} us vs {loop['bare_mj_step_us_per_step']:.2f} us"),
            ("  (vs mj_step on the run's torques)", None, loop["loop_over_replayed_mj_step"],
             f"replayed {loop['replayed_mj_step_us_per_step']:.2f} us: information only"),
            ("  (the Python loop / bare mj_step)", None, loop["python_loop_over_mj_step"],
             f"{loop['python_loop_us_per_step']:.2f} us: a user's own controller or plant; "
             f"same bits as compiled: {loop['compiled_equals_python']}"),
            ("MuJoCo / analytic (per sim. s)", "mujoco_over_analytic",
             loop["mujoco_over_analytic"], f"analytic {loop['analytic_us_per_step']:.2f} us/step"),
        ]
    if "parallel" in results:
        par = results["parallel"]
        b = par["breakdown"]["totals"]
        rows += [
            (f"parallel efficiency ({par['jobs']} jobs)", "parallel_efficiency",
             par["parallel_efficiency"],
             f"serial {par['serial_wall_s']:.1f} s, pool {par['parallel_wall_s']:.1f} s"),
            ("wall / (1.1 x loops / jobs)", "wall_over_loop_bound", par["wall_over_loop_bound"],
             f"loops {par['sum_loop_s']:.1f} s; the report {par['report_s']:.1f} s apart "
             f"(paper.rrd {par['paper_rrd_s']:.1f} s)"),
            ("  (the machine: loops at once / alone)", None, par["machine"]["efficiency"],
             f"{par['machine']['together_us_per_step']:.2f} us vs "
             f"{par['machine']['alone_us_per_step']:.2f} us per step; efficiency / machine's "
             f"{par['parallel_efficiency_over_machine']:.3f}; steal "
             f"{_percent(par['machine'].get('steal'))} then, {_percent(par.get('parallel_steal'))}"
             " in the pool's run"),
            ("  (wall / 1.1 x the pool's own loops)", None, par["wall_over_parallel_loop_bound"],
             f"the loops as they ran on the pool, {b['loop_s']:.1f} s"),
            ("  (efficiency, loops at serial speed)", None,
             par["parallel_efficiency_at_serial_loop_speed"],
             "the engine's own share: the wall less the pool loops' excess over the serial ones"),
            (f"  (efficiency, each of {par.get('rounds', 1)} rounds)", None,
             par["parallel_efficiency"],
             ", ".join(f"{r['parallel_efficiency']:.3f}" for r in par.get("per_round", []))
             + "; the median round's figures above"),
            ("  where the workers' time went (s)", None, par["parallel_wall_s"] * par["jobs"],
             f"start {b['start_s']:.1f}, loops {b['loop_s']:.1f}, kernel load "
             f"{b['kernel_load_s']:.1f}, build+write {b['run_other_s']:.1f}, gaps "
             f"{b['gaps_s']:.1f}, idle tail {b['tail_idle_s']:.1f}"
             + ("" if par.get("bytecode_cached", True) else
                "; NO cached bytecode: each worker compiled its imports")),
        ]
    if "cluster" in results:
        cl = results["cluster"]
        rows.append(("  (kept workers: wall / 1.1 x loops)", None,
                     cl["warm_wall_over_loop_bound"],
                     f"a local Dask cluster, the matrix twice: {cl['cold_wall_s']:.1f} s, then "
                     f"{cl['warm_wall_s']:.1f} s warm (loops {cl['warm_loop_s']:.1f} s, "
                     f"{cl['warm_other_per_run_ms']:.0f} ms a run besides)"))
    if "run" in results:
        run = results["run"]
        rows += [
            ("peak RSS, 360 s run (MB)", "peak_rss_mb", run["peak_rss_mb"], ""),
            ("npz + rrd / loop time", "output_over_loop", run["output_over_loop"],
             f"npz {run['npz_s']:.2f} s, rrd {run['rrd_s']:.2f} s, loop {run['loop_s']:.2f} s, "
             f"whole run {run['run_scenario_s']:.2f} s"),
        ]
    if "video" in results:
        vid = results["video"]
        rows.append(("video / Renderer alone (per frame)", "video_over_renderer",
                     vid["video_over_renderer"],
                     f"{1e3 * vid['render_video_s_per_frame']:.1f} ms vs "
                     f"{1e3 * vid['renderer_alone_s_per_frame']:.1f} ms"))
    if "algebraic" in results:
        alg = results["algebraic"]
        rows += [(f"algebraic / sampled AFC, {plant}", f"algebraic_over_sampled_{plant}",
                  alg[f"algebraic_over_sampled_{plant}"],
                  f"{alg[f'{plant}_algebraic_us_per_step']:.2f} us vs "
                  f"{alg[f'{plant}_sampled_us_per_step']:.2f} us per step")
                 for plant in ("analytic", "mujoco")]
    if "plan" in results:
        pl = results["plan"]
        rows.append(("plan on the factory map (s)", "plan_factory_s", pl["plan_factory_s"],
                     f"CPU {pl['plan_factory_cpu_s']:.2f} s, {pl['nodes']} nodes, "
                     f"{pl['length_m']:.1f} m"))
    if "gym" in results:
        gym = results["gym"]
        rows += [
            ("Gymnasium step / bare mj_step", "gym_over_mj_step", gym["gym_over_mj_step"],
             f"{gym['gym_us_per_step']:.2f} us vs {gym['bare_mj_step_us_per_step']:.2f} us"),
            ("  (with the passive env checker)", None, gym["gym_checked_over_mj_step"],
             f"{gym['gym_checked_us_per_step']:.2f} us: make(..., disable_env_checker=False)"),
            ("  (the Python loop, same rounds)", None, gym["python_loop_over_mj_step"],
             "PD-AFC in the Python loop: information only"),
        ]
    if "laser" in results:
        las = results["laser"]
        rows.append(("laser / loop time (default rate)", "laser_over_loop",
                     las["laser_over_loop"], f"{las['laser_loop_us_per_step']:.2f} us vs "
                     f"{las['loop_us_per_step']:.2f} us per step"))
    if "controllers" in results:
        con = results["controllers"]
        bare = f" vs {con['bare_us_per_step']:.2f} us"
        rows += [
            ("PD-AFC compiled / bare mj_step", "builtin_over_mj_step",
             con["builtin_over_mj_step"], f"{con['builtin_us_per_step']:.2f} us{bare}"),
            ("kernel-contract PD / bare mj_step", "contract_over_mj_step",
             con["contract_over_mj_step"], f"{con['contract_us_per_step']:.2f} us{bare}; "
             f"compiled in {con['contract_compile_s']:.1f} s"),
            ("plain Python P / bare mj_step", "python_controller_over_mj_step",
             con["python_controller_over_mj_step"], f"{con['python_us_per_step']:.2f} us{bare}"
             "; called back from the compiled body"),
        ]
    return rows


def table(results: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    rows = _rows(results)
    lines = [f"{'figure':36} {'measured':>9} {'target':>8}  {'':4}  detail"]
    summary = {}
    for name, key, value, detail in rows:
        if key is None:
            lines.append(f"{name:36} {value:9.3f} {'':>8}  {'':4}  {detail}")
            continue
        op, target = TARGETS[key]
        ok = _verdict(key, value)
        summary[key] = {"measured": value, "target": f"{op} {target:g}", "pass": ok}
        lines.append(f"{name:36} {value:9.3f} {op + ' ' + format(target, 'g'):>8}  "
                     f"{'pass' if ok else 'FAIL':4}  {detail}")
    lines.append("")
    lines += [f"{key}: {results[key]['what']}" for key in CASES
              if key in results and "what" in results[key]]
    return "\n".join(lines), summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller samples, about 40 s")
    ap.add_argument("--out", help="where to write the results (default bench/results.json)")
    ap.add_argument("--only", metavar="CASE[,CASE]",
                    help=f"measure only these of {','.join(CASES)}; the others' entries in --out "
                         "are kept")
    ap.add_argument("--rounds", type=int, help="interleaved rounds of the in-process figures")
    ap.add_argument("--child-run", nargs=2, metavar=("DURATION", "DIR"), help=argparse.SUPPRESS)
    ap.add_argument("--machine-child", type=int, metavar="STEPS", help=argparse.SUPPRESS)
    ap.add_argument("--jobs", type=int, default=2, help="workers of the parallel figure")
    ap.add_argument("--parallel-rounds", type=int, metavar="N",
                    help="rounds of the parallel figure, its median taken (default 3, 1 with "
                         "--quick)")
    ap.add_argument("--matrix-duration", type=float,
                    help="seconds per run of the parallel figure (default 360, 60 with --quick)")
    for kind in ("trajectories", "controllers", "disturbances", "plants"):
        ap.add_argument(f"--{kind}", help=f"the parallel figure on a subset of the matrix's "
                                          f"{kind} (comma-separated; its results go to "
                                          f"bench/results-partial.json unless --out says)")
    a = ap.parse_args(argv)
    subset = {k: getattr(a, k).split(",") for k in ("trajectories", "controllers",
                                                     "disturbances", "plants")
              if getattr(a, k)}
    if a.machine_child:
        machine_child(a.machine_child)
        return 0
    if a.child_run:
        child_run(float(a.child_run[0]), a.child_run[1])
        return 0
    # A subset of the matrix never stands for the matrix's own figure.
    a.out = a.out or str(ROOT / "bench" / ("results-partial.json" if subset or a.matrix_duration
                                           or a.jobs != 2 else "results.json"))
    plan = ({"rounds": 7, "steps": 2000, "matrix_s": 60.0, "video_s": 6.0, "par": 1} if a.quick
            else {"rounds": 15, "steps": 4000, "matrix_s": 360.0, "video_s": 10.0, "par": 3})
    if a.parallel_rounds is not None and a.parallel_rounds < 1:
        print(f"bench: --parallel-rounds: got {a.parallel_rounds}; allowed: an integer >= 1",
              file=sys.stderr)
        return 2
    if a.rounds:
        plan["rounds"] = a.rounds
    t_all = time.perf_counter()
    results: dict[str, Any] = {}
    # The child first: RUSAGE_CHILDREN keeps the largest child so far (batch workers are larger).
    steps = [("run", lambda: measure_run(360.0)),
             ("loop", lambda: measure_loop(plan["rounds"], plan["steps"])),
             ("video", lambda: measure_video(plan["video_s"])),
             ("algebraic", lambda: measure_algebraic(plan["rounds"], plan["steps"])),
             ("parallel", lambda: measure_parallel(a.matrix_duration or plan["matrix_s"],
                                                    a.jobs, subset,
                                                    rounds=a.parallel_rounds or plan["par"])),
             ("cluster", lambda: measure_cluster(a.matrix_duration or plan["matrix_s"],
                                                  a.jobs, subset)),
             ("plan", lambda: measure_plan(3 if a.quick else 5)),
             ("gym", lambda: measure_gym(plan["rounds"], plan["steps"])),
             ("laser", lambda: measure_laser(plan["rounds"], plan["steps"])),
             ("controllers", lambda: measure_controllers(plan["rounds"], plan["steps"]))]
    if a.only:
        only = a.only.split(",")
        unknown = sorted(set(only) - set(CASES))
        if unknown:
            print(f"bench: --only: got {unknown[0]!r}; allowed: {', '.join(CASES)}",
                  file=sys.stderr)
            return 2
        steps = [(key, fn) for key, fn in steps if key in only]
    for key, fn in steps:
        t0 = time.perf_counter()
        print(f"bench: {key} ...", file=sys.stderr, flush=True)
        load = os.getloadavg()[0]
        results[key] = fn()
        # The load average says how much else ran meanwhile (this machine is shared).
        results[key]["load_average_1min"] = [load, os.getloadavg()[0]]
        print(f"bench: {key} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr,
              flush=True)
    text, summary = table(results)
    print(text)
    if a.only and Path(a.out).is_file():
        # The figures not measured now keep their last measure.
        old = json.loads(Path(a.out).read_text())
        summary = {**old.get("summary", {}), **summary}
        results = {**{k: v for k, v in old.items() if k in CASES}, **results}
    doc = {"summary": summary, **results, "quick": a.quick,
           "bench_s": time.perf_counter() - t_all,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "mujoco": mujoco.__version__, "platform": platform.platform()}}
    Path(a.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"bench: {a.out} ({doc['bench_s']:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
