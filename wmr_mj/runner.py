"""One scenario, end to end: build, loop, metrics, files. What `wmr-mj run` does, and what
wmr_mj.simulate runs (`execute`, which can keep the arrays)."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj._version import __version__
from wmr_mj.build import RunParts, build
from wmr_mj.divergence import (
    before_divergence,
    explained,
    friction_note,
    plant_friction_bound,
    reported,
)
from wmr_mj.errors import OutputError
from wmr_mj.loop import LoopResult, run_loop
from wmr_mj.metrics import compute_metrics, route_metrics
from wmr_mj.outputs.completeness import (
    FIGURE,
    METRICS,
    RECORDING,
    SCENARIO,
    TIMESERIES,
    VIDEO,
    seal,
)
from wmr_mj.outputs.files import (
    atomic_savez,
    atomic_write_json,
    atomic_write_text,
    file_digest,
    json_text,
)
from wmr_mj.outputs.folder import FolderLock, clear_run_files
from wmr_mj.outputs.recording import stride_for
from wmr_mj.scenario import to_toml
from wmr_mj.schema import LOG_GROUPS
from wmr_mj.trajectories.registry import timing_summary


def timeseries(res: LoopResult, ref: np.ndarray) -> dict[str, np.ndarray]:
    """The log in the shape of timeseries.npz (docs/interface.md)."""
    L, g = res.log, LOG_GROUPS  # the log's layout: wmr_mj/schema.py
    return {
        "t": L[:, g["t"].start], "ref": ref, "p": L[:, g["p"]], "pose": L[:, g["pose"]],
        "wheel_speed": L[:, g["wheel_speed"]], "torque": L[:, g["torque"]],
        "disturbance": L[:, g["disturbance"]], "estimate": res.estimate,
        "inertia": L[:, g["inertia"]],
    }


# What a decimated timeseries.npz keeps in float64: the time (exact look-ups by time), and P
# and its reference, whose difference is the track error: float32's rounding of a coordinate
# (up to 1e-6 m within 16 m of the origin) is a tenth of the smallest errors of the paper
# matrix (22 um RMS, PD-AFC on the ideal model's roundabout) and more than the algebraic
# reading's (1e-7 m).
FLOAT64_KEYS = ("t", "ref", "p")


def written_timeseries(ts: dict[str, np.ndarray], dt: float, hz: float
                       ) -> tuple[dict[str, np.ndarray], int]:
    """What timeseries.npz holds: rows 0, s, 2s, ... of the log `ts` (s the stride that brings
    rows `dt` apart to about `hz`; 0 keeps every row), plus `dt` (s between the written rows) and
    `stride` (rows of `ts` between them). Returns (arrays, stride).

    Every row (s = 1) is written as it is, float64. Decimated rows are float32 (round to
    nearest: within 2**-24, 6e-8, of each value relatively; a magnitude beyond float32's 3.4e38,
    the last rows of a run blowing up, becomes an infinity) but for FLOAT64_KEYS.

    The rows run to the end of the log, past a divergence too (NaN there, as in the log), so that
    every file covers its scenario's duration the same way."""
    s = stride_for(dt, hz)
    if s == 1:
        # Views: np.savez writes them without a gathered copy of the 360k-row log.
        out = dict(ts)
    else:
        with np.errstate(over="ignore"):  # beyond float32's range: inf, as documented
            out = {k: v[::s] if k in FLOAT64_KEYS else v[::s].astype(np.float32)
                   for k, v in ts.items()}
    out["dt"] = np.float64(s * dt)
    out["stride"] = np.int64(s)
    return out, s


def provenance(seed: int) -> dict[str, Any]:
    return {**_software(), "seed": seed, "python": sys.version.split()[0]}


@functools.cache
def _software() -> dict[str, Any]:
    """The versions and the commit: once a process (a subprocess and package metadata each)."""
    def ver(pkg: str) -> str | None:
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                                capture_output=True, text=True, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"wmr_mj": __version__, "git_commit": commit, "mujoco": ver("mujoco"),
            "numpy": ver("numpy"), "scikit-fuzzy": ver("scikit-fuzzy")}


VIDEO_FPS = 30.0  # the default of video.fps (outputs/video_options.py)


class Progress:
    """A one-line progress bar on a terminal; silent otherwise."""

    def __init__(self, label: str, enabled: bool | None = None, unit: str = "steps") -> None:
        self.label = label
        self.unit = unit
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * k / n)
        if pct != self._last:
            self._last = pct
            sys.stderr.write(f"\r{self.label}: {pct:3d}% ({k}/{n} {self.unit})")
            if k >= n:
                sys.stderr.write("\n")
            sys.stderr.flush()


def applied_disturbance(sc: dict[str, Any], params) -> dict[str, Any]:
    """What the disturbance was, as applied: its amplitude (N m; for `feasible` a fraction of the
    friction bound, whatever `amplitude` says; None for a disturbance whose factory does not
    say, through an `amplitude(spec, params)` attribute) and the bound mu N r a drive wheel's
    friction with MuJoCo's floor passes (N m), so that a reader can compare the two without the
    model."""
    from wmr_mj.model import friction_bound
    from wmr_mj.registry import DISTURBANCES

    spec = sc["disturbance"]
    says = getattr(DISTURBANCES.get(spec["name"]).factory, "amplitude", None)
    return {"name": spec["name"], "mode": spec.get("mode"),
            "amplitude": float(says(spec, params)) if callable(says) else None,
            "friction_bound": friction_bound(params)}


@dataclass
class Outcome:
    """One simulated run: `result` is what metrics.json holds (before the files' own entries),
    `timeseries` the full-rate log (timeseries()), `parts` what it was built from, `frames` the
    video's (step, qpos) snapshots, `res` the loop's result."""

    result: dict[str, Any]
    timeseries: dict[str, np.ndarray] | None
    parts: RunParts | None
    frames: list[tuple[int, np.ndarray]] = field(default_factory=list)
    res: LoopResult | None = None
    laser: dict[str, Any] | None = None  # scans and re-planned paths (laser_run.LaserRun.record)


def run_scenario(sc: dict[str, Any], out: str | Path | None, *, rerun: bool = True,
                 video: bool = False, progress: bool | None = None,
                 figures: Sequence[str] = ()) -> dict[str, Any]:
    """Run one resolved scenario; write its files into `out` (None: write nothing); `figures`:
    the formats of its figure.png (none by default: `paper` and `sweep` draw their own).

    `out` is held for the whole run (outputs/folder.py: a second live writer is refused with an
    InputError) and first cleared of every output of an earlier run. An OSError while writing
    is an OutputError; metrics.json, written last, lists every file with its sha256
    (outputs/completeness.py)."""
    return execute(sc, out, rerun=rerun, video=video, progress=progress,
                   figures=figures).result


def execute(sc: dict[str, Any], out: str | Path | None, *, rerun: bool = True,
            video: bool = False, progress: bool | None = None, controller: Any = None,
            keep: bool = False, figures: Sequence[str] = ()) -> Outcome:
    """As run_scenario, with `controller` (an object) in place of the one the scenario names,
    returning the Outcome. With `keep` it holds the full-rate arrays; without, they are let go
    while the files are written (a 360 s run's peak memory)."""
    # Built first: the builders check what validation cannot (a trajectory's options), and bad
    # input must leave no folder behind.
    try:
        parts = build(sc, controller)
    except KeyboardInterrupt:
        # Interrupted before the run began (a long run's tables take seconds to build): the
        # earlier run's files in `out` would stand for a run that was not asked for.
        if out is not None and Path(out).is_dir():
            with FolderLock(out):
                clear_run_files(out)
        raise
    if out is None:
        outcome = _simulate(sc, parts, video=video, progress=progress)
        if not keep:
            outcome.timeseries = outcome.res = outcome.parts = None
        return outcome
    with FolderLock(out):
        clear_run_files(out)
        outcome = _simulate(sc, parts, video=video, progress=progress)
        write_run(Path(out), outcome, rerun=rerun, video=video, keep=keep, progress=progress,
                  figures=figures)
        return outcome


def _write_metrics(out: Path, result: dict[str, Any], files: dict[str, Any]) -> None:
    """metrics.json, sealed with its checksum; `result` gets the same `files` and `checksum`."""
    result["files"] = files
    doc = seal(json.loads(json_text(result)))
    result["checksum"] = doc["checksum"]
    atomic_write_json(out / METRICS, doc)


def _simulate(sc: dict[str, Any], parts: RunParts, *, video: bool, progress: bool | None
              ) -> Outcome:
    from wmr_mj.scenario import label

    frames: list[tuple[int, np.ndarray]] = []
    frame_every = 0
    if video:
        from wmr_mj.outputs.video import frame_times

        ft = frame_times(float(sc["duration"]), float(sc["video"]["fps"]))
        frame_every = max(1, round(float(ft[1] - ft[0]) / parts.plant.dt)) if len(ft) > 1 else 1

    def on_frame(k: int) -> None:
        frames.append((k, parts.plant.qpos()))

    laser = None
    if parts.laser is not None:
        from wmr_mj.laser_run import LaserRun

        laser = LaserRun(parts)
    t0 = time.perf_counter()
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                   parts.n, max_error=float(sc["divergence"]["max_error"]),
                   progress=Progress(label(sc), progress), on_frame=on_frame,
                   frame_every=frame_every,
                   on_scan=laser.on_scan if laser is not None else None,
                   scan_every=parts.laser.period if laser is not None else 0)
    wall = time.perf_counter() - t0
    ts = timeseries(res, parts.ref)
    p = parts.params
    env = parts.environment
    # Whether the controller estimates the disturbance: its own word (`afc`), else whether it
    # logged an estimate at all (controllers/base.py).
    has_afc = getattr(parts.controller, "afc", None)
    if has_afc is None:
        has_afc = bool(np.isfinite(res.estimate).any())
    metrics = compute_metrics(
        ts, parts.plant.dt, collisions=parts.plant.env_contacts,
        clearance=env.distance if env is not None else None,
        footprint=(p.chassis_rear, p.chassis_front, p.chassis_half_width),
        has_afc=bool(has_afc))
    if res.status == "diverged":
        res.reason = explained(res.reason, friction_note(
            plant_friction_bound(parts.plant), parts.dist, res.steps))
    result = {
        "status": res.status,
        "diverged_at": res.diverged_at,
        "reason": res.reason,
        "scenario": sc,
        # the path's own timing, which a period or speed of 0 in the scenario leaves implicit
        "reference": timing_summary(parts.reference),
        "disturbance": applied_disturbance(sc, parts.params),
        # A run that did not finish has no result figures (wmr_mj/divergence.py).
        "metrics": reported(res.status, metrics),
        **({"before_divergence": before_divergence(ts["t"], metrics)}
           if res.status == "diverged" else {}),
        **route_metrics(ts, parts.reference, res.status, laser),
        # wall_s is the whole loop, the one-time load of its compiled kernels (compile_s)
        # included: what a user waits for.
        "timing": {"wall_s": wall, "steps": res.steps,
                   "realtime_factor": res.steps * parts.plant.dt / wall if wall > 0 else None,
                   "compiled": res.compiled, "compile_s": res.compile_s},
        "provenance": provenance(sc["seed"]),
    }
    return Outcome(result, ts, parts, frames, res, laser.record() if laser is not None else None)


def run_meta(result: dict[str, Any]) -> dict[str, Any]:
    """What a figure or recording names a run by, from its result (metrics.json's document)."""
    sc = result["scenario"]
    return {"trajectory": Path(sc["trajectory"]["name"]).stem,
            "controller": sc["controller"]["name"],
            "disturbance": sc["disturbance"]["name"], "plant": sc["plant"],
            "status": result["status"], "diverged_at": result["diverged_at"],
            "reason": result.get("reason"), "duration": float(sc["duration"])}


def write_run(out: Path, outcome: Outcome, *, rerun: bool = True, video: bool = False,
              keep: bool = True, row_dt: float | None = None,
              progress: bool | None = None, figures: Sequence[str] = ()) -> None:
    """Write a run's files into `out` (held and cleared by the caller) as `wmr-mj run` does:
    scenario.toml, timeseries.npz (rows at about output.timeseries_hz), figure.png (and .svg,
    .pdf: the `figures` formats, drawn from the written rows), run.rrd (`rerun`), video.mp4
    (`video`, from the outcome's frames and plant), metrics.json last. `row_dt`: the
    spacing of the outcome's rows (s), the control step unless given (a run read back from its
    files). Without `keep` the outcome's full-rate arrays are let go once written. `progress`:
    the video's progress bar (default: on a terminal). The result's timing gains `total_wall_s`
    and `total_realtime_factor`: the loop and the writing of every file, video included."""
    t_write = time.perf_counter()
    result, ts, parts = outcome.result, outcome.timeseries, outcome.parts
    sc = result["scenario"]
    files = {SCENARIO: atomic_write_text(out / SCENARIO, to_toml(sc))}
    if result["status"] == "interrupted" or ts is None:
        # Stop within a second: only the report that says the run did not finish.
        _write_metrics(out, result, files)
        return
    dt = float(sc["dt"]) if row_dt is None else float(row_dt)
    hz = float(sc["output"]["timeseries_hz"])
    # Decimated for the file only: the metrics above, run.rrd and the video use the full
    # rate (a 360 s run at 1 kHz is 69 MB of npz, and writing it cost more than the rrd).
    written, stride = written_timeseries(ts, dt, hz)
    if row_dt is not None:
        # The file counts its rows' spacing in control steps, as a run's own file does.
        written["stride"] = np.int64(round(float(written["dt"]) / float(sc["dt"])))
    result["timeseries"] = {"hz": 1.0 / float(written["dt"]), "dt": float(written["dt"]),
                            "stride": int(written["stride"]), "rows": len(written["t"])}
    # Deflated when the run did not finish: its rows past the divergence are NaN and take no
    # room then. A finished run's rows deflate by a fifth only, for many times the time of
    # writing them.
    files[TIMESERIES] = atomic_savez(out / TIMESERIES, compress=result["status"] != "ok",
                                     **written)
    meta = run_meta(result)
    if outcome.laser is not None:
        meta["laser"] = outcome.laser
    env = parts.environment if parts is not None else _environment(sc)
    if figures:
        from wmr_mj.outputs.figures import figure_single_run

        for path in figure_single_run(out / FIGURE, meta, written, formats=figures,
                                      obstacles=env.obstacle_dicts() if env is not None else ()):
            try:
                files[path.name] = file_digest(path)
            except OSError as e:
                raise OutputError.from_os(path, e, action="read back") from None
    del written
    if rerun:
        from wmr_mj.outputs.recording import RUN_RATES, record_runs

        # The recording's rows at its finest rate (the robot's pose), float64 from the log in
        # memory: record_runs then scans 18k rows, not 360k, for the valid end (~25 ms: the
        # log's columns are interleaved, so each scan of the full log reads the whole buffer).
        s_rec = stride_for(dt, RUN_RATES.pose)
        rec_log: dict[str, np.ndarray] = {k: v[::s_rec] for k, v in ts.items()}
        rec_log["dt"] = np.float64(s_rec * dt)
        if not video and not keep:
            # Copies of those rows (3.5 MB for 360 s) let the full-rate arrays go before
            # rerun's import and the recording, together ~80 MB: a 360 s run's peak memory
            # is one of the benchmark's targets (bench/run.py).
            rec_log = {k: np.array(v) for k, v in rec_log.items()}
            del ts
            outcome.timeseries = None
            if outcome.res is not None:
                outcome.res.log = outcome.res.estimate = None
            if parts is not None:
                parts.ref = parts.dist = parts.t = None
                parts.sensors.release()
        files[RECORDING] = record_runs(
            out / RECORDING, [(meta, rec_log)], decimate_to_hz=RUN_RATES,
            obstacles=env.obstacle_dicts() if env is not None else None)
    frames, res = outcome.frames, outcome.res
    if video and frames and parts is not None and res is not None:
        from wmr_mj.outputs.video import render_video
        from wmr_mj.scenario import label

        ts = outcome.timeseries
        ks = np.array([k for k, _ in frames if k < res.steps] or [0])
        qpos = np.stack([q for k, q in frames if k < res.steps] or [frames[0][1]])
        err = np.hypot(*(parts.ref[ks, :2] - ts["p"][ks]).T)
        v = sc["video"]
        result["video"] = render_video(
            out / VIDEO, parts.plant.model, ks * parts.plant.dt, qpos,
            whole_path(parts.reference), ts["p"][ks], err, fps=float(v["fps"]),
            camera=v["camera"],
            width=int(v["width"]), height=int(v["height"]),
            progress=Progress(f"{label(sc)} video", progress, unit="frames"),
            **_video_laser(outcome))
        try:
            files[VIDEO] = file_digest(out / VIDEO)
        except OSError as e:
            raise OutputError.from_os(out / VIDEO, e, action="read back") from None
    timing = result["timing"]
    if "total_wall_s" not in timing:  # a run read back keeps the figures of its own writing
        timing["total_wall_s"] = timing["wall_s"] + time.perf_counter() - t_write
        timing["total_realtime_factor"] = (timing["steps"] * float(sc["dt"])
                                           / timing["total_wall_s"])
    # metrics.json last: it vouches for the files it lists.
    _write_metrics(out, result, files)


def _video_laser(outcome: Outcome) -> dict[str, Any]:
    """render_video's `lines` for a run with a laser: its scans and re-planned paths."""
    if outcome.laser is None:
        return {}
    from wmr_mj.outputs.laser_recording import video_lines

    return {"lines": video_lines(outcome.laser)}


def whole_path(reference: Any, samples: int = 4001) -> np.ndarray:
    """P's whole path (x, y), one traversal, whatever part of it the run drives: what the video
    draws as the reference."""
    t = np.linspace(0.0, float(reference.period), samples)
    return np.asarray(reference.tabulate(t), dtype=float)[:, :2]


def save_run(out: str | Path, outcome: Outcome, *, rerun: bool = True,
             row_dt: float | None = None, figures: Sequence[str] = ()) -> None:
    """Write `outcome` into `out` as a run's folder (held, cleared, then written: write_run)."""
    with FolderLock(out):
        clear_run_files(out)
        write_run(Path(out), outcome, rerun=rerun, keep=True, row_dt=row_dt, figures=figures)


def _environment(sc: dict[str, Any]) -> Any:
    from wmr_mj.environment.registry import make_environment

    return make_environment(sc)
