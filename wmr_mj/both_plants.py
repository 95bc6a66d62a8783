"""One scenario on both plants, side by side: what `wmr-mj run --plant both` and
`wmr_mj.compare` write into OUT.

    OUT/mujoco/, OUT/analytic/  each a complete run folder, as `wmr-mj run --plant P` writes it
    OUT/compare.png             (and .svg, .pdf) both plants in one figure (figures.figure_run)
    OUT/run.rrd                 both plants in one recording: entity paths name the plant
                                (world/<trajectory>/<plant>/..., plots/.../<plant>/...), and the
                                default blueprint overlays them in one tab
    OUT/compare.json            written last: what each plant's run came to, the distance
                                between the plants' paths of P, and every file above with its
                                sha256 (and the document's own checksum, as metrics.json)
    OUT/.wmr-mj.lock            while the command runs (outputs/folder.py)

The figure and the recording are made from the runs' verified timeseries.npz, so they show what
the folders hold. A run that is interrupted leaves no compare file: only its own folder says so.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj.divergence import reported
from wmr_mj.outputs.completeness import COMPARE_FILES, RECORDING, seal
from wmr_mj.outputs.files import atomic_write_json, file_digest, json_text
from wmr_mj.outputs.folder import FolderLock, clear_run_files
from wmr_mj.scenario import PLANTS

COMPARE_JSON, COMPARE_FIGURE = COMPARE_FILES[:2]
# The figures of compare.json's `plants` entries: the headline ones of metrics.json.
SHOWN_METRICS = ("rms_pos", "max_pos", "rms_heading", "effort_rms", "disturbance_estimate_rms")


def both_scenarios(sc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The resolved scenario `sc` on each plant, mujoco first."""
    return {plant: {**copy.deepcopy(sc), "plant": plant} for plant in PLANTS}


def clear_comparison(out: Path) -> None:
    """Remove an earlier comparison's files from `out` (held by the caller), and those of a
    single run written there before (outputs/folder.py: compare.json among the first)."""
    clear_run_files(out)


def run_both(sc: dict[str, Any], out: str | Path, *, rerun: bool = True, video: bool = False,
             progress: bool | None = None, figures: Sequence[str] = ("png",),
             controller: Any = None, keep: bool = False) -> dict[str, Any]:
    """Run `sc` on each plant into out/<plant>/ (runner.execute; `video` on the MuJoCo plant
    only), then write the comparison. Returns {plant: Outcome}; an interrupted run stops there
    (the later plant is not run, no comparison is written)."""
    from wmr_mj.runner import execute

    out = Path(out)
    outcomes: dict[str, Any] = {}
    with FolderLock(out):
        clear_comparison(out)
        for plant, sc_p in both_scenarios(sc).items():
            outcomes[plant] = execute(sc_p, out / plant, rerun=rerun,
                                      video=video and plant == "mujoco", progress=progress,
                                      controller=controller, keep=keep, figures=figures)
            if outcomes[plant].result["status"] == "interrupted":
                return outcomes
        write_comparison(out, figures=figures, rerun=rerun)
    return outcomes


def _gap(logs: dict[str, dict[str, np.ndarray]], docs: dict[str, dict[str, Any]]
         ) -> dict[str, Any] | None:
    """RMS and largest distance between the plants' P at the written rows (m), when both runs
    finished and their rows are at the same times; else None (no figure of a run that did not
    finish)."""
    if any(d["status"] != "ok" for d in docs.values()):
        return None
    a, b = (logs[p] for p in PLANTS)
    if len(a["t"]) != len(b["t"]) or not np.array_equal(a["t"], b["t"]):
        return None
    d = np.hypot(*(np.asarray(a["p"], float) - np.asarray(b["p"], float)).T)
    d = d[np.isfinite(d)]
    if not len(d):
        return None
    return {"rms": float(np.sqrt(np.mean(d * d))), "max": float(d.max()),
            "rows": int(len(d)), "dt": float(a["dt"]) if "dt" in a else None}


def write_comparison(out: str | Path, *, figures: Sequence[str] = ("png",),
                     rerun: bool = True) -> dict[str, Any]:
    """compare.png (in `figures` formats), run.rrd (`rerun`) and compare.json from the two
    complete run folders out/mujoco and out/analytic (InputError if one is not complete)."""
    from wmr_mj.environment.registry import make_environment
    from wmr_mj.errors import InputError, OutputError
    from wmr_mj.outputs.completeness import check_run
    from wmr_mj.outputs.figures import figure_run
    from wmr_mj.outputs.report import load_decimated
    from wmr_mj.runner import run_meta

    out = Path(out)
    docs: dict[str, dict[str, Any]] = {}
    logs: dict[str, dict[str, np.ndarray]] = {}
    for plant in PLANTS:
        doc, problem = check_run(out / plant, rerun=rerun)
        if doc is None:
            raise InputError("--out", str(out / plant), f"a complete run folder ({problem})")
        docs[plant] = doc
        logs[plant] = load_decimated(out / plant, hz=0)  # every written row
    runs = [(run_meta(docs[p]), logs[p]) for p in PLANTS]
    env = make_environment(docs[PLANTS[0]]["scenario"])
    obstacles = env.obstacle_dicts() if env is not None else None
    files: dict[str, Any] = {}
    try:
        if figures:
            for path in figure_run(out / COMPARE_FIGURE, runs, obstacles=obstacles or (),
                                   formats=figures):
                files[path.name] = file_digest(path)
    except OSError as e:
        raise OutputError.from_os(out / COMPARE_FIGURE, e, action="read back") from None
    if rerun:
        from wmr_mj.outputs.recording import record_runs

        files[RECORDING] = record_runs(out / RECORDING, runs, obstacles=obstacles,
                                       recording_name=f"{out.name} (both plants)",
                                       detail=True)
    doc = {
        "plants": {p: {"folder": p, "status": docs[p]["status"],
                       "diverged_at": docs[p]["diverged_at"], "reason": docs[p]["reason"],
                       "metrics": {k: reported(docs[p]["status"], docs[p]["metrics"]).get(k)
                                   for k in SHOWN_METRICS}}
                   for p in PLANTS},
        # m: how far apart the two plants' P are, row by row (null unless both finished)
        "gap_p": _gap(logs, docs),
        "files": files,
    }
    atomic_write_json(out / COMPARE_JSON, seal(json.loads(json_text(doc))))
    return doc
