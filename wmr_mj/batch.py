"""The paper matrix of Sec. 4 as a batch of the engine (wmr_mj/engine.py), resumable.

`paper` is a study of four axes (trajectory × controller × disturbance × plant, plus the readings
of wmr_mj/readings.py) and its report (outputs/report.py). Each run writes its own sub-folder
exactly as `wmr-mj run` does, named by `scenario.label`; the engine's resume rule, error policy,
order and backends (in process, a local pool, Dask) are those of `sweep`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wmr_mj.divergence import reported
from wmr_mj.engine import (
    Backend,
    Job,
    Pool,
    Report,
    Serial,
    Stats,
    default_jobs,
    execute,
    expected_cost,
    terminate_pool,
)
from wmr_mj.metrics import METRIC_KEYS
from wmr_mj.outputs.completeness import check_run
from wmr_mj.progress import Progress as BatchProgress
from wmr_mj.registry import CONTROLLERS, DISTURBANCES, TRAJECTORIES
from wmr_mj.scenario import PLANTS, label, resolve

__all__ = ["PLANTS", "QUICK_DURATION", "READINGS_COLUMNS", "SUMMARY_COLUMNS", "BatchProgress",
           "completed", "count_matrix", "default_jobs", "expected_cost", "paper_matrix",
           "run_batch", "summary_row", "terminate_pool"]

QUICK_DURATION = 60.0
# The contract: the four keys, status, then the metric keys; diverged_at after them.
SUMMARY_COLUMNS = ("trajectory", "controller", "disturbance", "plant", "status", *METRIC_KEYS,
                   "diverged_at")
# readings.csv: the readings of the zero-error claim (wmr_mj/readings.py), one row each.
READINGS_COLUMNS = ("reading", "trajectory", "plant", "status", *METRIC_KEYS, "diverged_at")


def count_matrix(*axes: Sequence[Any]) -> int:
    """The matrix's run count from its axes, before any scenario is resolved."""
    return math.prod(len(a) for a in axes)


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


def summary_row(sc: dict[str, Any], doc: dict[str, Any]) -> dict[str, Any]:
    row = {"trajectory": Path(sc["trajectory"]["name"]).stem,
           "controller": sc["controller"]["name"], "disturbance": sc["disturbance"]["name"],
           "plant": sc["plant"], "status": doc["status"], "diverged_at": doc.get("diverged_at")}
    # Through `reported`: no figure of a run that did not finish, even from an older file.
    m = reported(doc["status"], doc.get("metrics") or {})
    row.update({k: m.get(k) for k in METRIC_KEYS})
    # For the report; not summary.csv columns.
    row["reference"] = doc.get("reference")
    row["applied"] = doc.get("disturbance")
    row["reason"] = doc.get("reason")
    return row


def run_batch(scenarios: list[dict[str, Any]], out: Path, jobs: int = 1,
              report: Report | None = None, *, backend: Backend | None = None,
              stats: Stats | None = None) -> list[dict[str, Any]]:
    """Run every scenario into out/<label>/ through the engine, skipping complete ones; return
    the summary rows in the order of `scenarios`. A run that diverges or fails is a row like any
    other. `backend` defaults to a local pool of `jobs` workers (this process for jobs <= 1)."""
    if backend is None:
        backend = Pool(jobs) if jobs > 1 else Serial()
    docs = execute([Job(label(sc), sc) for sc in scenarios], out, backend, rerun=True,
                   report=report, stats=stats, who="wmr-mj paper")
    return [summary_row(sc, d) for sc, d in zip(scenarios, docs, strict=True)]
