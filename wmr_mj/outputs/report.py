"""The paper reproduction's outputs: summary.csv, figures, report.md and paper.rrd.

Built from the run folders `batch.run_batch` wrote, so a report can be re-made without re-running.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj.divergence import reported
from wmr_mj.outputs.files import atomic_write_text

# What the paper claims, and the thresholds by which the report judges each claim (ours: the
# paper gives no numbers; they are printed beside every verdict).
SMALL_ERROR = 0.10   # m RMS: "small track errors"
ZERO_ERROR = 0.01    # m RMS: "track errors at zero level"
DRIFT_FACTOR = 10.0  # PD "drifts" if its RMS error is this many times PD-AFC's
START_FRACTION = 0.1  # "mostly at the start": the first 10 % of the run
FIGURE_HZ = 50.0
# paper.rrd holds what it compares, all its blueprint shows: each run's paths and robot in the
# top view and its three error series. A run's torques, disturbance, estimate, IN and wheel
# speeds are in its own run.rrd only. The pose at 10 Hz: the default 10x replay then has a new
# pose in every frame a 60 Hz display draws.
PAPER_RRD_KEYS = ("t", "ref", "p", "pose", "dt")
PAPER_RRD_HZ = {"pose": 10.0, "path": 5.0, "series": 5.0}


def write_summary_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    atomic_write_text(path, buf.getvalue())


def load_decimated(run_dir: Path, hz: float = FIGURE_HZ) -> dict[str, np.ndarray]:
    """A run's timeseries.npz, every n-th row of the file down to about `hz` (figures and the
    combined recording need no more; a file already at or below `hz` is read whole).

    Read only after its bytes match the sha256 the folder's metrics.json records
    (completeness.load_timeseries; Incomplete otherwise). The file's own row spacing is its `dt`
    key (written since the npz is decimated, see `output.timeseries_hz`), else that of its first
    two times (older, full-rate files)."""
    from wmr_mj.outputs.completeness import load_timeseries
    from wmr_mj.outputs.recording import stride_for

    with load_timeseries(run_dir) as z:
        if "dt" in z.files:
            dt = float(z["dt"])
        else:
            t = z["t"]
            dt = float(t[1] - t[0]) if len(t) > 1 and np.isfinite(t[:2]).all() else 1e-3
        stride = stride_for(dt, hz)
        out = {}
        for k in z.files:
            a = z[k]  # each z[k] reads the file anew: once per key
            # copy: a strided view would keep the whole array alive (36 full-rate runs:
            # gigabytes). 0-d entries (dt, stride) are not series.
            out[k] = a[::stride].copy() if a.ndim else a
        if "dt" in out:
            # Say the spacing of what is returned, not of the file.
            out["dt"] = np.float64(stride * dt)
            out["stride"] = np.int64(stride * int(out.get("stride", 1)))
        return out


def _err(log: dict[str, np.ndarray]) -> np.ndarray:
    e = log["ref"][:, :2] - log["p"]
    return np.hypot(e[:, 0], e[:, 1])


def _find(rows, **kw) -> dict[str, Any] | None:
    for r in rows:
        if all(r[k] == v for k, v in kw.items()):
            return r
    return None


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _outcome(r: dict[str, Any]) -> str:
    """A run's rms_pos as a claim may quote it: the figure of a finished run, otherwise how it
    ended (a run that did not finish has no error figure)."""
    if r["status"] == "ok":
        return f"{_fmt(r['rms_pos'])} m RMS"
    if r["status"] == "diverged" and r.get("diverged_at") is not None:
        return f"diverged at {r['diverged_at']:.3f} s"
    return str(r["status"])


def _below(r: dict[str, Any], limit: float) -> bool:
    """Whether a finished run's rms_pos is a number below `limit` (never for any other run)."""
    v = r.get("rms_pos")
    return r["status"] == "ok" and isinstance(v, (int, float)) and v < limit


def claims(traj: str, plant: str, rows: Sequence[dict[str, Any]],
           logs: dict[tuple[str, str, str, str], dict[str, np.ndarray]]) -> list[str]:
    """The paper's three claims for one trajectory and plant, judged from the measured rows."""
    out = []
    pd0 = _find(rows, trajectory=traj, plant=plant, controller="pd", disturbance="none")
    pa0 = _find(rows, trajectory=traj, plant=plant, controller="pd-afc", disturbance="none")
    pa1 = _find(rows, trajectory=traj, plant=plant, controller="pd-afc", disturbance="paper")
    af0 = _find(rows, trajectory=traj, plant=plant, controller="afc", disturbance="none")
    if pd0 and pa0:
        # A run that did not finish has no figure (null): it neither drifts nor tracks.
        ok = (_below(pd0, math.inf) and _below(pa0, math.inf)
              and pd0["rms_pos"] > DRIFT_FACTOR * max(pa0["rms_pos"], 1e-12))
        out.append(f"*PD drifts even without disturbance*: **{'holds' if ok else 'does not hold'}**"
                   f" — PD {_outcome(pd0)} against PD-AFC {_outcome(pa0)}"
                   f" (criterion: more than {DRIFT_FACTOR:g}×).")
    if af0:
        log = logs.get((traj, "afc", "none", plant))
        start = rest = math.nan
        if log is not None and af0["status"] == "ok":
            e = _err(log)
            e = e[np.isfinite(e)]
            k = max(1, int(len(e) * START_FRACTION))
            if len(e) > k:
                start = float(np.sqrt(np.mean(e[:k] ** 2)))
                rest = float(np.sqrt(np.mean(e[k:] ** 2)))
        small = _below(af0, SMALL_ERROR)
        early = start > rest
        verdict = "holds" if small and early else "partly holds" if small or early else \
            "does not hold"
        split = (f"; RMS over the first {START_FRACTION:.0%} of the run {_fmt(start)} m, over "
                 f"the rest {_fmt(rest)} m" if af0["status"] == "ok" else "")
        out.append(f"*AFC has small errors, mostly at the start*: **{verdict}** — AFC "
                   f"{_outcome(af0)} (small means < {SMALL_ERROR:g} m){split}.")
    if pa0 and pa1:
        ok = _below(pa0, ZERO_ERROR) and _below(pa1, ZERO_ERROR)
        out.append(f"*PD-AFC keeps errors at zero, with and without disturbance*: "
                   f"**{'holds' if ok else 'does not hold'}** — {_outcome(pa0)} without,"
                   f" {_outcome(pa1)} with the disturbance (zero means < {ZERO_ERROR:g} m RMS).")
    return out


FEASIBLE_FACTOR = 10.0  # PD-AFC "rejects" the feasible disturbance: this many times PD's error


def reading_lines(traj: str, rows: Sequence[dict[str, Any]],
                  readings: Sequence[dict[str, Any]]) -> list[str]:
    """Claim (c) under the paper's disturbance, one verdict per reading of the AFC loop (the
    matrix's own PD-AFC runs are the default reading; wmr_mj/readings.py the others)."""
    from wmr_mj.readings import DEFAULT_READING, DEFAULT_WHAT, READINGS

    what = {r.name: r.what for r in READINGS}
    table = [({"reading": DEFAULT_READING, **r}, DEFAULT_WHAT) for r in rows
             if r["trajectory"] == traj and r["controller"] == "pd-afc"
             and r["disturbance"] == "paper"]
    table += [(r, what.get(r["reading"], "")) for r in readings if r["trajectory"] == traj]
    if not table:
        return []
    out = [f"**PD-AFC keeps errors at zero under the paper's disturbance, reading by reading** "
           f"(zero means < {ZERO_ERROR:g} m RMS over the run; `readings.csv`, "
           "`docs/paper-mapping.md`):", "",
           "| reading | what it changes | plant | outcome | max pos (m) | verdict |",
           "|---|---|---|---|---|---|"]
    for r, w in table:
        verdict = "holds" if _below(r, ZERO_ERROR) else "does not hold"
        out.append(f"| {r['reading']} | {w} | {r['plant']} | {_outcome(r)} | "
                   f"{_fmt(reported(r['status'], r).get('max_pos'))} | **{verdict}** |")
    return [*out, ""]


def contact_lines(rows: Sequence[dict[str, Any]]) -> list[str]:
    """What contact physics can compare: the paper's amplitude against the friction bound, and
    every controller under the feasible disturbance on both plants (all from the runs)."""
    out = ["## Contact physics: the paper's amplitude, and one the wheels can carry", ""]
    paper = [r for r in rows if r["disturbance"] == "paper" and r.get("applied")]
    if paper:
        a = paper[0]["applied"]
        mj = [r for r in paper if r["plant"] == "mujoco"]
        div = [r for r in mj if r["status"] == "diverged"]
        first = min((r["diverged_at"] for r in div if r["diverged_at"] is not None),
                    default=None)
        out.append(
            f"The paper's amplitude, {a['amplitude']:g} N m, is "
            f"{a['amplitude'] / a['friction_bound']:.0f}× the {a['friction_bound']:.3g} N m a "
            "drive wheel's friction with MuJoCo's floor can pass (μ N r). "
            + (f"{len(div)} of {len(mj)} MuJoCo runs under it diverged"
               + (f", the first at {first:.3f} s" if first is not None else "") + "."
               if mj else "No MuJoCo run under it was asked for."))
        out.append("")
    feas = [r for r in rows if r["disturbance"] == "feasible"]
    if not feas:
        return [*out, "No run with the feasible disturbance was asked for "
                "(`--disturbances` without `feasible`).", ""]
    a = next((r["applied"] for r in feas if r.get("applied")), None)
    if a is not None:
        out.append(f"The feasible disturbance: the paper's sinusoids at {a['amplitude']:.3g} N m, "
                   f"{a['amplitude'] / a['friction_bound']:.2g} of that bound.")
        out.append("")
    plants = list(dict.fromkeys(r["plant"] for r in feas))
    ctrls = list(dict.fromkeys(r["controller"] for r in feas))
    out += ["| trajectory | controller | " + " | ".join(plants) + " |",
            "|---|---|" + "---|" * len(plants)]
    for traj in dict.fromkeys(r["trajectory"] for r in feas):
        for c in ctrls:
            cells = [_find(feas, trajectory=traj, controller=c, plant=p) for p in plants]
            out.append(f"| {traj} | {c} | "
                       + " | ".join(_outcome(x) if x else "—" for x in cells) + " |")
    out.append("")
    for traj in dict.fromkeys(r["trajectory"] for r in feas):
        for p in plants:
            pd = _find(feas, trajectory=traj, controller="pd", plant=p)
            pa = _find(feas, trajectory=traj, controller="pd-afc", plant=p)
            if pd is None or pa is None:
                continue
            ok = _below(pa, math.inf) and (
                pd["status"] != "ok" or pd["rms_pos"] >= FEASIBLE_FACTOR * pa["rms_pos"])
            out.append(f"- {traj}, {p}: *PD-AFC rejects the feasible disturbance far better than "
                       f"PD*: **{'holds' if ok else 'does not hold'}** — PD-AFC {_outcome(pa)}, "
                       f"PD {_outcome(pd)} (criterion: PD-AFC ends ok and PD's error is at "
                       f"least {FEASIBLE_FACTOR:g}× PD-AFC's, or PD does not finish).")
    return [*out, ""]


def _paths_line(rows: Sequence[dict[str, Any]], duration: float) -> list[str]:
    """How fast each path was driven (its own speed, not the run's duration), as report lines."""
    parts = []
    for traj in dict.fromkeys(r["trajectory"] for r in rows):
        ref = next((r.get("reference") for r in rows
                    if r["trajectory"] == traj and r.get("reference")), None)
        if not ref:
            continue
        rests = ref["after_period"] == "rests"
        share = duration / ref["period"]
        driven = (f"a run lasts {100 * share:.0f} % of that" if share < 1 else
                  "a run arrives and rests there" if rests else f"a run drives {share:.3g} laps")
        parts.append(f"{traj} {ref['length']:.1f} m in {ref['period']:.0f} s "
                     f"({ref['speed']:.3g} m/s{' mean, rest to rest' if rests else ''}; {driven})")
    if not parts:
        return []
    return ["Paths, each at its own speed whatever the run's duration: " + "; ".join(parts)
            + ".", ""]


def _reason(run_dir: Path) -> str | None:
    """Why a run stopped, from its metrics.json (for the figures' key)."""
    from wmr_mj.outputs.completeness import Incomplete, read_metrics

    try:
        return read_metrics(run_dir).get("reason")
    except Incomplete:
        return None


def write_report(out: Path, rows: Sequence[dict[str, Any]], duration: float,
                 timing: dict[str, float], obstacles: dict[str, list[dict[str, Any]]],
                 readings: Sequence[dict[str, Any]] = (),
                 formats: Sequence[str] = ("png",)) -> dict[str, float]:
    """Figures (in each of `formats`), paper.rrd and report.md from the run folders under `out`.

    A run's series are drawn only from a timeseries.npz that matches its metrics.json's sha256;
    a folder damaged since its row was read is left out of the figures and of paper.rrd.
    Returns the wall time of each part (s): `import_s` (matplotlib, rerun), `load_s` (reading
    the run folders), `figures_s`, `paper_rrd_s`, `report_md_s`, and `report_s`, all of it."""
    import time

    t0 = time.perf_counter()
    import rerun  # noqa: F401 - imported by record_runs: timed here, apart from the recording

    from wmr_mj.outputs.completeness import Incomplete
    from wmr_mj.outputs.figures import figure_paths_and_errors
    from wmr_mj.outputs.files import make_dir
    from wmr_mj.outputs.recording import Rates, record_runs

    spent = {"import_s": time.perf_counter() - t0}
    figdir = make_dir(out / "figures")
    logs: dict[tuple[str, str, str, str], dict[str, np.ndarray]] = {}
    runs = []
    for r in rows:
        key = (r["trajectory"], r["controller"], r["disturbance"], r["plant"])
        run_dir = out / "-".join(key)
        try:
            log = load_decimated(run_dir)
        except Incomplete:
            continue
        logs[key] = log
        runs.append(({"trajectory": key[0], "controller": key[1], "disturbance": key[2],
                      "plant": key[3], "status": r["status"], "diverged_at": r["diverged_at"],
                      "reason": _reason(run_dir) if r["status"] == "diverged" else None,
                      "duration": duration},
                     log))
    spent["load_s"] = time.perf_counter() - t0 - spent["import_s"]
    trajectories = list(dict.fromkeys(r["trajectory"] for r in rows))
    disturbances = list(dict.fromkeys(r["disturbance"] for r in rows))
    plants = list(dict.fromkeys(r["plant"] for r in rows))
    figures: list[tuple[str, str, str]] = []
    drawings = []
    for traj in trajectories:
        for dist in disturbances:
            sel = [run for run in runs if run[0]["trajectory"] == traj
                   and run[0]["disturbance"] == dist]
            if not sel:
                continue
            name = f"{traj}-{dist}.png"
            title = (f"{traj} path, disturbance {dist}: reference and actual paths of P, x, y "
                     f"and heading errors")
            drawings.append((figdir / name, sel, title, obstacles.get(traj, ())))
            figures.append((traj, dist, f"figures/{name}"))
    t1 = time.perf_counter()
    # One after another in this process: drawn by a pool of fresh processes they took longer
    # (each worker pays matplotlib's imports and its first figure's font set-up).
    for path, sel, title, obs in drawings:
        figure_paths_and_errors(path, sel, title, obstacles=obs, formats=formats,
                                duration=duration)
    spent["figures_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    compared = [(meta, {k: log[k] for k in PAPER_RRD_KEYS if k in log}) for meta, log in runs]
    record_runs(out / "paper.rrd", compared, obstacles=obstacles,
                decimate_to_hz=Rates(**PAPER_RRD_HZ))
    spent["paper_rrd_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()

    lines = [
        "# Paper reproduction: PD, AFC and PD-AFC on MuJoCo and on the ideal model", "",
        f"{len(rows)} runs of {duration:g} s (trajectory × controller × disturbance × plant). "
        f"Wall time {timing['wall_s']:.0f} s on {timing['jobs']} worker(s). Errors are reference "
        "minus actual for the tracked point P. Replay every run side by side: "
        "`wmr-mj replay paper.rrd`. How each reading of the paper was made: "
        "`docs/paper-mapping.md`.", "",
        *_paths_line(rows, duration),
        "## Metrics", "",
        "| trajectory | controller | disturbance | plant | status | rms x (m) | rms y (m) | "
        "rms pos (m) | max x (m) | max y (m) | max pos (m) | rms heading (rad) | effort rms "
        "(N m) | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        status = r["status"] + (f" at {r['diverged_at']:.3f} s" if r["status"] == "diverged"
                                else "")
        shown = reported(r["status"], r)  # "—" for every figure of a run that did not finish
        lines.append("| " + " | ".join([r["trajectory"], r["controller"], r["disturbance"],
                                        r["plant"], status] + [_fmt(shown.get(k)) for k in (
                                            "rms_x", "rms_y", "rms_pos", "max_x", "max_y",
                                            "max_pos", "rms_heading", "effort_rms",
                                            "collisions")]) + " |")
    lines += ["", "## The paper's claims, per trajectory and plant", ""]
    for traj in trajectories:
        lines += [f"### {traj}", ""]
        for plant in plants:
            lines.append(f"**{plant} plant**")
            lines.append("")
            lines += [f"- {c}" for c in claims(traj, plant, rows, logs)]
            lines.append("")
        lines += reading_lines(traj, rows, readings)
        for t, dist, fig in figures:
            if t == traj:
                lines += [f"![{traj}, disturbance {dist}]({fig})", ""]
    lines += contact_lines(rows)
    lines += ["Why the plants differ and why each reading gives what it gives, with the "
              "measurements behind it: `docs/paper-mapping.md`.", ""]
    atomic_write_text(out / "report.md", "\n".join(lines))
    spent["report_md_s"] = time.perf_counter() - t1
    spent["report_s"] = time.perf_counter() - t0
    return spent
