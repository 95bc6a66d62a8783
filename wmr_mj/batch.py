"""Many scenarios: the paper matrix of Sec. 4, on a process pool, resumable.

Each run writes its own sub-folder exactly as `wmr-mj run` does; a run whose folder passes the
completeness check for the same resolved scenario (outputs/completeness.py: every file present,
parsing and matching the sha256 its metrics.json records) is not run again; any other is redone.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from wmr_mj.divergence import reported
from wmr_mj.metrics import METRIC_KEYS
from wmr_mj.outputs.completeness import check_run
from wmr_mj.outputs.folder import FolderLock
from wmr_mj.pool import spawn_pool
from wmr_mj.registry import CONTROLLERS, DISTURBANCES, TRAJECTORIES
from wmr_mj.scenario import PLANTS, label, resolve

QUICK_DURATION = 60.0
# The contract: the four keys, status, then the metric keys; diverged_at after them.
SUMMARY_COLUMNS = ("trajectory", "controller", "disturbance", "plant", "status", *METRIC_KEYS,
                   "diverged_at")
# readings.csv: the readings of the zero-error claim (wmr_mj/readings.py), one row each.
READINGS_COLUMNS = ("reading", "trajectory", "plant", "status", *METRIC_KEYS, "diverged_at")


def paper_matrix(duration: float, trajectories: Sequence[str] | None = None,
                 controllers: Sequence[str] | None = None,
                 disturbances: Sequence[str] | None = None,
                 plants: Sequence[str] = PLANTS, base: str | Path | None = None
                 ) -> list[dict[str, Any]]:
    """The resolved scenarios of the matrix, in a fixed order (trajectory-major). A kind left
    None takes the names registered with the tag "paper" (wmr_mj/registry.py)."""
    trajectories = TRAJECTORIES.names(tag="paper") if trajectories is None else trajectories
    controllers = CONTROLLERS.names(tag="paper") if controllers is None else controllers
    disturbances = DISTURBANCES.names(tag="paper") if disturbances is None else disturbances
    out = []
    for traj, ctrl, dist, plant in itertools.product(trajectories, controllers, disturbances,
                                                      plants):
        out.append(resolve(base, {"trajectory.name": traj, "controller.name": ctrl,
                                  "disturbance.name": dist, "plant": plant,
                                  "duration": duration}))
    return out


def completed(run_dir: Path, sc: dict[str, Any], *, rerun: bool = True, video: bool = False
              ) -> dict[str, Any] | None:
    """The stored result of a finished run of exactly this scenario whose every file passes the
    completeness check (outputs/completeness.py), or None."""
    return check_run(run_dir, sc, rerun=rerun, video=video).doc


def _run_one(sc: dict[str, Any], run_dir: str) -> dict[str, Any]:
    from wmr_mj.runner import run_scenario

    return run_scenario(sc, run_dir, rerun=True, progress=False)


def summary_row(sc: dict[str, Any], doc: dict[str, Any]) -> dict[str, Any]:
    row = {"trajectory": Path(sc["trajectory"]["name"]).stem,
           "controller": sc["controller"]["name"], "disturbance": sc["disturbance"]["name"],
           "plant": sc["plant"], "status": doc["status"], "diverged_at": doc["diverged_at"]}
    # Through `reported`: no figure of a run that did not finish, even from an older file.
    m = reported(doc["status"], doc.get("metrics") or {})
    row.update({k: m.get(k) for k in METRIC_KEYS})
    # For the report; not summary.csv columns.
    row["reference"] = doc.get("reference")
    row["applied"] = doc.get("disturbance")
    return row


# CPU per simulated step of each plant, relative: bench/run.py measures MuJoCo at about 18 times
# the analytic plant (the compiled loop). Only the order of the runs depends on it.
_STEP_COST = {"mujoco": 18.0, "analytic": 1.0}


def expected_cost(sc: dict[str, Any]) -> float:
    """A scenario's expected CPU time, in units of an analytic step (for scheduling only)."""
    return float(sc["duration"]) / float(sc["dt"]) * _STEP_COST.get(sc["plant"], 18.0)


def run_batch(scenarios: list[dict[str, Any]], out: Path, jobs: int,
              report: Callable[[int, int, str, dict[str, Any] | None], None] | None = None
              ) -> list[dict[str, Any]]:
    """Run every scenario into out/<label>/, skipping complete ones; return the summary rows in
    the order of `scenarios`. A run that diverges is a row like any other. `out` is held for the
    whole batch (outputs/folder.py)."""
    with FolderLock(out):
        return _run_batch(scenarios, out, jobs, report)


def _run_batch(scenarios: list[dict[str, Any]], out: Path, jobs: int,
               report: Callable[[int, int, str, dict[str, Any] | None], None] | None
               ) -> list[dict[str, Any]]:
    rows: list[dict[str, Any] | None] = [None] * len(scenarios)
    todo = []
    redo = []
    for i, sc in enumerate(scenarios):
        doc, problem = check_run(out / label(sc), sc, rerun=True)
        if doc is not None:
            rows[i] = summary_row(sc, doc)
        else:
            todo.append(i)
            if (out / label(sc) / "metrics.json").exists():
                redo.append(f"{label(sc)} ({problem})")
    done = len(scenarios) - len(todo)
    if report:
        report(done, len(scenarios), f"{done} already complete", None)
        for what in redo:
            report(done, len(scenarios), f"redoing {what}", None)
    if jobs <= 1 or len(todo) <= 1:
        for i in todo:
            sc = scenarios[i]
            if report:
                report(done, len(scenarios), f"running {label(sc)}", None)
            doc = _run_one(sc, str(out / label(sc)))
            if doc["status"] == "interrupted":
                # The loop took the Ctrl-C or SIGTERM: stop the batch, not only this run.
                raise KeyboardInterrupt
            rows[i] = summary_row(sc, doc)
            done += 1
            if report:
                report(done, len(scenarios), label(sc), rows[i])
    else:
        pool = spawn_pool(min(jobs, len(todo)))  # never more workers than runs to do
        try:
            # Longest first (LPT): a long run submitted last would leave the other workers idle
            # at the end, which costs more with every core.
            futures = {pool.submit(_run_one, scenarios[i], str(out / label(scenarios[i]))): i
                       for i in sorted(todo, key=lambda i: -expected_cost(scenarios[i]))}
            for fut in cf.as_completed(futures):
                i = futures[fut]
                doc = fut.result()
                if doc["status"] == "interrupted":  # its worker took a SIGINT or SIGTERM
                    raise KeyboardInterrupt
                rows[i] = summary_row(scenarios[i], doc)
                done += 1
                if report:
                    report(done, len(scenarios), label(scenarios[i]), rows[i])
        except BaseException:
            # Ctrl-C or SIGTERM: stop now, not after the running 360 s runs. Their folders hold
            # no metrics.json (or an "interrupted" one), so a re-run redoes exactly those.
            terminate_pool(pool)
            raise
        pool.shutdown()
    return [r for r in rows if r is not None]


def terminate_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a pool's workers now (Ctrl-C, SIGTERM), not after their runs."""
    procs = list(getattr(pool, "_processes", {}).values())  # no public handle on the workers
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=2)


class BatchProgress:
    """`[ 7/36] circle-pd-afc-none-mujoco: ok, rms_pos=...` per finished run (`diverged at
    0.004 s` for one that diverged), on stderr."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr  # looked up now, so that a test can capture it
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int, what: str, row: dict[str, Any] | None) -> None:
        elapsed = time.perf_counter() - self.t0
        if row is None:
            msg = f"[{done:>2}/{total}] {what}"
        elif row["status"] == "ok":
            rms = row.get("rms_pos")
            rms_s = f"{rms:.4g} m" if isinstance(rms, float) else "n/a"
            msg = f"[{done:>2}/{total}] {what}: ok, rms_pos={rms_s}"
        else:
            # No figure for a run that did not finish: its status and when.
            extra = (f" at {row['diverged_at']:.3f} s" if row["status"] == "diverged"
                     and row.get("diverged_at") is not None else "")
            msg = f"[{done:>2}/{total}] {what}: {row['status']}{extra}"
        print(f"{msg}  ({elapsed:.0f} s)", file=self.stream, flush=True)


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))
