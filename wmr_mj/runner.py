"""One scenario, end to end: build, loop, metrics, files. What `wmr-mj run` does."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj import __version__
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
from wmr_mj.metrics import compute_metrics
from wmr_mj.outputs.completeness import METRICS, RECORDING, SCENARIO, TIMESERIES, VIDEO, seal
from wmr_mj.outputs.files import (
    atomic_savez,
    atomic_write_json,
    atomic_write_text,
    file_digest,
    json_text,
)
from wmr_mj.outputs.folder import FolderLock, clear_run_files
from wmr_mj.outputs.recording import RECORDING_HZ, stride_for
from wmr_mj.scenario import to_toml
from wmr_mj.trajectories.registry import timing_summary


def timeseries(res: LoopResult, ref: np.ndarray) -> dict[str, np.ndarray]:
    """The log in the shape of timeseries.npz (docs/interface.md)."""
    L = res.log
    return {
        "t": L[:, 0], "ref": ref, "p": L[:, 1:3], "pose": L[:, 3:6],
        "wheel_speed": L[:, 6:8], "torque": L[:, 8:10], "disturbance": L[:, 10:12],
        "estimate": res.estimate, "inertia": L[:, 12:14],
    }


def written_timeseries(ts: dict[str, np.ndarray], dt: float, hz: float
                       ) -> tuple[dict[str, np.ndarray], int]:
    """What timeseries.npz holds: rows 0, s, 2s, ... of the full-rate log `ts` (s the stride that
    brings control steps `dt` apart to about `hz`; 0 keeps every step), plus `dt` (s between the
    written rows) and `stride` (control steps between them). Returns (arrays, stride).

    The rows run to the end of the log, past a divergence too (NaN there, as in the log), so that
    every file covers its scenario's duration the same way."""
    s = stride_for(dt, hz)
    # Strided views: np.savez writes them without a gathered copy of the 360k-row log.
    out = {k: v[::s] for k, v in ts.items()}
    out["dt"] = np.float64(s * dt)
    out["stride"] = np.int64(s)
    return out, s


def provenance(seed: int) -> dict[str, Any]:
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
            "numpy": ver("numpy"), "scikit-fuzzy": ver("scikit-fuzzy"), "seed": seed,
            "python": sys.version.split()[0]}


VIDEO_FPS = 30.0


class Progress:
    """A one-line progress bar on a terminal; silent otherwise."""

    def __init__(self, label: str, enabled: bool | None = None) -> None:
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * k / n)
        if pct != self._last:
            self._last = pct
            sys.stderr.write(f"\r{self.label}: {pct:3d}% ({k}/{n} steps)")
            if k >= n:
                sys.stderr.write("\n")
            sys.stderr.flush()


def applied_disturbance(sc: dict[str, Any], params) -> dict[str, Any]:
    """What the disturbance was, as applied: its amplitude (N m; for `feasible` a fraction of the
    friction bound, whatever `amplitude` says) and the bound mu N r a drive wheel's friction with
    MuJoCo's floor passes (N m), so that a reader can compare the two without the model."""
    from wmr_mj.disturbances import amplitude
    from wmr_mj.model import friction_bound

    spec = sc["disturbance"]
    applied = 0.0 if spec["name"] == "none" else amplitude(spec, params)
    return {"name": spec["name"], "mode": spec.get("mode", "both"), "amplitude": applied,
            "friction_bound": friction_bound(params)}


def run_scenario(sc: dict[str, Any], out: str | Path | None, *, rerun: bool = True,
                 video: bool = False, progress: bool | None = None) -> dict[str, Any]:
    """Run one resolved scenario; write its files into `out` (None: write nothing).

    `out` is held for the whole run (outputs/folder.py: a second live writer is refused with an
    InputError) and first cleared of every output of an earlier run. An OSError while writing
    is an OutputError; metrics.json, written last, lists every file with its sha256
    (outputs/completeness.py)."""
    # Built first: the builders check what validation cannot (a trajectory's options), and bad
    # input must leave no folder behind.
    try:
        parts = build(sc)
    except KeyboardInterrupt:
        # Interrupted before the run began (a long run's tables take seconds to build): the
        # earlier run's files in `out` would stand for a run that was not asked for.
        if out is not None and Path(out).is_dir():
            with FolderLock(out):
                clear_run_files(out)
        raise
    if out is None:
        return _run(sc, parts, None, rerun=rerun, video=video, progress=progress)
    with FolderLock(out):
        clear_run_files(out)
        return _run(sc, parts, Path(out), rerun=rerun, video=video, progress=progress)


def _write_metrics(out: Path, result: dict[str, Any], files: dict[str, Any]) -> None:
    """metrics.json, sealed with its checksum; `result` gets the same `files` and `checksum`."""
    result["files"] = files
    doc = seal(json.loads(json_text(result)))
    result["checksum"] = doc["checksum"]
    atomic_write_json(out / METRICS, doc)


def _run(sc: dict[str, Any], parts: RunParts, out: Path | None, *, rerun: bool, video: bool,
         progress: bool | None) -> dict[str, Any]:
    from wmr_mj.scenario import label

    frames: list[tuple[int, np.ndarray]] = []
    frame_every = 0
    if video:
        from wmr_mj.outputs.video import frame_times

        ft = frame_times(float(sc["duration"]), VIDEO_FPS)
        frame_every = max(1, round(float(ft[1] - ft[0]) / parts.plant.dt)) if len(ft) > 1 else 1

    def on_frame(k: int) -> None:
        frames.append((k, parts.plant.qpos()))

    t0 = time.perf_counter()
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                   parts.n, max_error=float(sc["divergence"]["max_error"]),
                   progress=Progress(label(sc), progress), on_frame=on_frame,
                   frame_every=frame_every)
    wall = time.perf_counter() - t0
    ts = timeseries(res, parts.ref)
    p = parts.params
    env = parts.environment
    metrics = compute_metrics(
        ts, parts.plant.dt, collisions=parts.plant.env_contacts,
        clearance=env.distance if env is not None else None,
        footprint=(p.chassis_rear, p.chassis_front, p.chassis_half_width),
        has_afc=parts.controller.afc)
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
        # wall_s is the whole loop, the one-time load of its compiled kernels (compile_s)
        # included: what a user waits for.
        "timing": {"wall_s": wall, "steps": res.steps,
                   "realtime_factor": res.steps * parts.plant.dt / wall if wall > 0 else None,
                   "compiled": res.compiled, "compile_s": res.compile_s},
        "provenance": provenance(sc["seed"]),
    }
    if out is not None:
        files = {SCENARIO: atomic_write_text(out / SCENARIO, to_toml(sc))}
        if res.status == "interrupted":
            # Stop within a second: only the report that says the run did not finish.
            _write_metrics(out, result, files)
            return result
        # Decimated for the file only: the metrics above, run.rrd and the video use the full
        # rate (a 360 s run at 1 kHz is 69 MB of npz, and writing it cost more than the rrd).
        written, stride = written_timeseries(ts, parts.plant.dt,
                                             float(sc["output"]["timeseries_hz"]))
        result["timeseries"] = {"hz": 1.0 / float(written["dt"]), "dt": float(written["dt"]),
                                "stride": stride, "rows": len(written["t"])}
        files[TIMESERIES] = atomic_savez(out / TIMESERIES, **written)
        if rerun:
            from wmr_mj.outputs.recording import record_runs

            meta = {"trajectory": Path(sc["trajectory"]["name"]).stem,
                    "controller": sc["controller"]["name"],
                    "disturbance": sc["disturbance"]["name"], "plant": sc["plant"],
                    "status": res.status, "diverged_at": res.diverged_at}
            # From the written rows when the recording's are among them (50 Hz of a 100 Hz
            # file: every other row): the same rows, without record_runs' scans of the full
            # log for its valid end (~25 ms for 360k rows: the log's columns are interleaved, so
            # each scan reads the whole buffer).
            rec_log = ts if stride_for(parts.plant.dt, RECORDING_HZ) % stride else written
            if rec_log is written and not video:
                # Copies of the written rows (7 MB for 360 s) let the full-rate arrays go before
                # rerun's import and the recording, together ~80 MB: a 360 s run's peak memory
                # is one of the benchmark's targets (bench/run.py).
                rec_log = {k: np.array(v) for k, v in written.items()}
                del ts, written
                res.log = res.estimate = parts.ref = parts.dist = parts.t = None
                parts.sensors.release()
            files[RECORDING] = record_runs(
                out / RECORDING, [(meta, rec_log)],
                obstacles=env.obstacle_dicts() if env is not None else None)
        if video and frames:
            from wmr_mj.outputs.video import render_video

            ks = np.array([k for k, _ in frames if k < res.steps] or [0])
            qpos = np.stack([q for k, q in frames if k < res.steps] or [frames[0][1]])
            err = np.hypot(*(parts.ref[ks, :2] - ts["p"][ks]).T)
            result["video"] = render_video(
                out / VIDEO, parts.plant.model, ks * parts.plant.dt, qpos,
                parts.ref[:, :2], ts["p"][ks], err, fps=VIDEO_FPS)
            try:
                files[VIDEO] = file_digest(out / VIDEO)
            except OSError as e:
                raise OutputError.from_os(out / VIDEO, e, action="read back") from None
        # metrics.json last: it vouches for the files it lists.
        _write_metrics(out, result, files)
    return result
