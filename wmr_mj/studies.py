"""Named sweeps with a written conclusion: `wmr-mj sweep --study NAME` (docs/sweep.md).

A study is a preset of the sweep (fixed scenario keys and axes, in `--param` syntax) plus a report
that reads the measured rows. `--param` replaces a study axis of the same key (a smaller grid, a
shorter test) or adds one; `--config` still supplies everything the study does not fix.

friction-limit
    The paper's disturbance [A sin t, A cos t] on the right and left wheel, swept over five decades
    of A for PD, AFC and PD-AFC on both plants. `study.md` gives, per controller and plant, the
    amplitude at which tracking fails (rms_pos > 0.1 m over the run, or divergence), next to the
    torque one drive wheel can pass to the floor before it slips (model.friction_bound),
    and the amplitude at which MuJoCo parts from the ideal model. The ideal model has no friction
    limit and no chassis to take the torque's reaction; MuJoCo has both (docs/paper-mapping.md,
    "MuJoCo and the paper's disturbance").
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from wmr_mj.sweep.grid import Axis
    from wmr_mj.sweep.plan import Task


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.{digits}g}"


@dataclass(frozen=True)
class Study:
    """A sweep preset: fixed keys, axes (as `--param` items), the metric and the fail threshold."""

    name: str
    title: str
    base: dict[str, Any]
    axes: tuple[str, ...]
    metric: str = "rms_pos"
    threshold: float = 0.1
    notes: tuple[str, ...] = field(default_factory=tuple)

    def fails(self, row: dict[str, Any]) -> bool | None:
        """True if the run failed (diverged, or metric > threshold); None if it did not finish."""
        if row["status"] == "diverged":
            return True
        v = row.get(self.metric)
        if row["status"] != "ok" or not isinstance(v, (int, float)):
            return None
        return not (v <= self.threshold)  # NaN counts as a failure

    def write_report(self, out: Path, axes: Sequence[Axis], tasks: Sequence[Task],
                     rows: Sequence[dict[str, Any]], wall: float,
                     stats: dict[str, int] | None = None) -> Path:
        """Write out/study.md from the measured rows; return its path."""
        from wmr_mj.outputs.files import atomic_write_text

        path = Path(out) / "study.md"
        atomic_write_text(path, friction_limit_report(self, axes, tasks, rows, wall, stats,
                                                      out=Path(out)))
        return path


AMPLITUDE = "disturbance.amplitude"
PLANT = "plant"

FRICTION_LIMIT = Study(
    name="friction-limit",
    title="Where each controller stops coping with the disturbance, on each plant",
    # 30 s of the paper's circle at the paper's speed (one lap in 360 s, 0.087 m/s): about five
    # periods of the 1 rad/s disturbance, long enough for the late slips (PD and PD-AFC on MuJoCo
    # just past their limits diverge after several seconds: docs/sweep.md). Four amplitudes a decade
    # (a factor 1.78), so the limit is located to better than the friction bound's own size.
    # 126 runs, about 11 s on 2 cores, 72 MB (the timeseries.npz of each run, at 100 Hz).
    base={"trajectory.name": "circle", "trajectory.period": 360.0, "duration": 30.0,
          "disturbance.name": "paper"},
    axes=("disturbance.amplitude=1e-1:1e4:log:21", "controller.name=pd,afc,pd-afc",
          "plant=analytic,mujoco"),
    metric="rms_pos",
    threshold=0.1,
)

STUDIES: dict[str, Study] = {s.name: s for s in (FRICTION_LIMIT,)}


# --- the friction-limit report --------------------------------------------------------------

def _timing_text(trajectory: dict[str, Any]) -> str:
    """The path's own timing, which a period or speed of 0 in the scenario leaves implicit."""
    from wmr_mj.trajectories.registry import make_reference, timing_summary

    t = timing_summary(make_reference(trajectory))
    return f"one traversal of {t['length']:.3g} m in {t['period']:.4g} s, {t['speed']:.3g} m/s"


@dataclass
class _Group:
    """The rows of one combination of the keys other than the amplitude, by amplitude."""

    values: dict[str, Any]
    by_amp: dict[float, list[dict[str, Any]]]
    bound: float

    def verdicts(self, study: Study) -> list[tuple[float, bool | None]]:
        out = []
        for a in sorted(self.by_amp):
            vs = [study.fails(r) for r in self.by_amp[a]]
            known = [v for v in vs if v is not None]
            # Any failing repeat fails the amplitude: a limit should hold for every seed.
            out.append((a, any(known) if known else None))
        return out


def _groups(axes: Sequence[Axis], tasks: Sequence[Task], rows: Sequence[dict[str, Any]]
            ) -> list[_Group]:
    from wmr_mj.model import friction_bound
    from wmr_mj.params import robot_params

    others = [a for a in axes if a.key != AMPLITUDE]
    groups = []
    for combo in itertools.product(*(a.values for a in others)):
        fixed = dict(zip((a.key for a in others), combo, strict=True))
        mine = [(t, r) for t, r in zip(tasks, rows, strict=True)
                if all(r.get(k) == v for k, v in fixed.items())]
        if not mine:
            continue
        by_amp: dict[float, list[dict[str, Any]]] = {}
        for _, r in mine:
            by_amp.setdefault(float(r[AMPLITUDE]), []).append(r)
        bound = friction_bound(robot_params(mine[0][0].scenario["robot"]))
        groups.append(_Group(fixed, by_amp, bound))
    return groups


def _limit(verdicts: list[tuple[float, bool | None]]) -> tuple[float | None, float | None, bool]:
    """(largest amplitude that holds below the first failure, the first failure, whether a larger
    amplitude holds again)."""
    first = next((a for a, f in verdicts if f), None)
    if first is None:
        passing = [a for a, f in verdicts if f is False]
        return (max(passing) if passing else None), None, False
    below = [a for a, f in verdicts if f is False and a < first]
    again = any(f is False and a > first for a, f in verdicts)
    return (max(below) if below else None), first, again


def _cell(rows: list[dict[str, Any]], metric: str) -> str:
    div = [r for r in rows if r["status"] == "diverged"]
    ok = [float(r[metric]) for r in rows if r["status"] == "ok"
          and isinstance(r.get(metric), (int, float))]
    parts = []
    if ok:
        parts.append(_fmt(sum(ok) / len(ok)))
    if div:
        t = min(float(r["diverged_at"]) for r in div if r["diverged_at"] is not None)
        parts.append(f"div@{t:.3g}s" + (f" ({len(div)}/{len(rows)})" if len(rows) > 1 else ""))
    if not parts:
        parts.append(rows[0]["status"] if rows else "—")
    return " ".join(parts)


def _label(values: dict[str, Any], shown: set[str] | None = None) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items()
                     if shown is None or k in shown) or "all runs"


def _shown(study: Study, axes: Sequence[Axis]) -> set[str]:
    """Keys named in labels: the study's own and every varying one (not a one-value --param)."""
    own = {a.partition("=")[0] for a in study.axes}
    return own | {a.key for a in axes if len(a.values) > 1}


def _plant_split(study: Study, axes: Sequence[Axis], groups: Sequence[_Group],
                 shown: set[str]) -> list[str]:
    """Per combination of the non-plant keys: the smallest amplitude where the plants disagree."""
    plants = next((a.values for a in axes if a.key == PLANT), ())
    if not {"mujoco", "analytic"} <= set(plants):
        return []
    lines = ["", "## Where MuJoCo parts from the ideal model", "",
             "The smallest swept amplitude from which on the two plants disagree at every larger "
             "amplitude: one fails and the other does not, or their "
             f"{study.metric} differ by more than a factor of {SPLIT_FACTOR:g}.", "",
             "| combination | plants agree up to (N m) | part at (N m) | there: MuJoCo | "
             "there: analytic |", "|---|---|---|---|---|"]
    pairs: dict[str, dict[str, _Group]] = {}
    for g in groups:
        rest = {k: v for k, v in g.values.items() if k != PLANT}
        pairs.setdefault(_label(rest, shown), {})[g.values[PLANT]] = g
    for name, pg in pairs.items():
        if "mujoco" not in pg or "analytic" not in pg:
            continue
        m, a = pg["mujoco"], pg["analytic"]
        amps = sorted(set(m.by_amp) & set(a.by_amp))
        differ = [_differ(study, m.by_amp[x], a.by_amp[x]) for x in amps]
        # The split is where they stop agreeing for good; a lone disagreement below it (one
        # controller's own error wandering by 1.5x) is listed, not taken for the split.
        k = len(amps)
        while k > 0 and differ[k - 1]:
            k -= 1
        split = amps[k] if k < len(amps) else None
        agree = amps[k - 1] if k > 0 else None
        lone = [x for x, d in zip(amps[:k], differ[:k], strict=True) if d]
        also = f" (they also differ at {', '.join(_fmt(x) for x in lone)})" if lone else ""
        if split is None:
            lines.append(f"| {name} | {_fmt(agree)} (all swept){also} | — | | |")
        else:
            lines.append(f"| {name} | {_fmt(agree) if agree is not None else '—'}{also} | "
                         f"{_fmt(split)} | {_cell(m.by_amp[split], study.metric)} | "
                         f"{_cell(a.by_amp[split], study.metric)} |")
    return lines


SPLIT_FACTOR = 1.5


def _net_torque_stats(run_dir: Path) -> tuple[float, float] | None:
    """(99th percentile, max) over the run of |tau + tau_d| per wheel, N m: what the wheel hinge
    passes on to the floor (motor torque plus disturbance), up to a divergence."""
    from wmr_mj.metrics import net_torque_stats
    from wmr_mj.outputs.completeness import Incomplete, load_timeseries, read_metrics

    # From metrics.json, where the run computed them at the full control rate: timeseries.npz is
    # decimated (output.timeseries_hz), and a maximum over every 10th step misses peaks a step or
    # two long. Writing the study's runs at full rate instead would cost 126 × 6.2 MB of npz for
    # two numbers a run.
    # Both files only once they pass their checksums (outputs/completeness.py).
    try:
        doc = read_metrics(run_dir)
        m = doc["metrics"]
    except (Incomplete, KeyError):
        return None
    try:
        if doc.get("status") == "diverged":
            # Not a result of the run: its rows up to the divergence, filed apart.
            m = (doc.get("before_divergence") or {}).get("metrics", m)
        p99, peak = m["net_torque_p99"], m["net_torque_max"]
    except (KeyError, TypeError, AttributeError):
        p99 = peak = None
    if p99 is None or peak is None:
        # A folder written before these metrics existed holds a full-rate npz: compute them so.
        try:
            with load_timeseries(run_dir) as z:
                if "stride" in z.files and int(z["stride"]) != 1:
                    return None  # decimated: its maximum would be an under-estimate
                p99, peak = net_torque_stats(z["torque"], z["disturbance"])
        except (Incomplete, KeyError, ValueError):
            return None
    if p99 is None or peak is None:
        return None
    return float(p99), float(peak)


def _net_torque(groups: Sequence[_Group], shown: set[str], out: Path) -> list[str]:
    """MuJoCo rows: the net wheel torque of the last run that held and the first that diverged."""
    mj = [g for g in groups if g.values.get(PLANT) == "mujoco"]
    if not mj:
        return []
    L = ["", "## Net wheel torque on MuJoCo", "",
         "The net torque |τ + τd| per wheel (controller torque plus disturbance: what the wheel "
         "must pass to the "
         "floor), 99th percentile / maximum over the run, in N m, next to the friction bound. "
         "A controller that cancels the disturbance with its own torque on the same hinge (AFC) "
         "leaves only the net torque to the contact, so it can hold at amplitudes beyond the "
         "bound; the maximum includes the first step, before any estimate exists, when the cos "
         "term is already at A.", "",
         "| combination | largest A that did not diverge | its net torque, p99 / max | "
         "smallest A that diverged | its net torque (to the divergence) | friction bound |",
         "|---|---|---|---|---|---|"]

    def stats_at(g: _Group, a: float) -> str:
        vals = [_net_torque_stats(out / r["run"]) for r in g.by_amp[a] if r.get("run")]
        vals = [v for v in vals if v is not None]
        if not vals:
            return "n/a"
        return f"{_fmt(max(v[0] for v in vals))} / {_fmt(max(v[1] for v in vals))}"

    for g in mj:
        amps = sorted(g.by_amp)
        div = [a for a in amps if any(r["status"] == "diverged" for r in g.by_amp[a])]
        held = [a for a in amps if all(r["status"] == "ok" for r in g.by_amp[a])
                and (not div or a < div[0])]
        h = (f"{_fmt(held[-1])} | {stats_at(g, held[-1])}" if held else "— | —")
        d = (f"{_fmt(div[0])} | {stats_at(g, div[0])}" if div else "— | —")
        L.append(f"| {_label(g.values, shown)} | {h} | {d} | {g.bound:.3g} |")
    return L


def _differ(study: Study, m_rows: list[dict[str, Any]], a_rows: list[dict[str, Any]]) -> bool:
    fm = [study.fails(r) for r in m_rows]
    fa = [study.fails(r) for r in a_rows]
    if any(fm) != any(fa):
        return True
    vm = [r.get(study.metric) for r in m_rows if r["status"] == "ok"]
    va = [r.get(study.metric) for r in a_rows if r["status"] == "ok"]
    if len(vm) != len(m_rows) or len(va) != len(a_rows):
        # diverged on one plant: already a failure on both by now (any(fm) == any(fa))
        return any(r["status"] == "diverged" for r in m_rows) != any(
            r["status"] == "diverged" for r in a_rows)
    mm, ma = sum(vm) / len(vm), sum(va) / len(va)
    if not (mm > 0 and ma > 0):
        return mm != ma
    return max(mm / ma, ma / mm) > SPLIT_FACTOR


def friction_limit_report(study: Study, axes: Sequence[Axis], tasks: Sequence[Task],
                          rows: Sequence[dict[str, Any]], wall: float,
                          stats: dict[str, int] | None = None, out: Path | None = None) -> str:
    """study.md: thresholds per combination vs the friction bound, the plant split, the table.

    With `out` (the sweep folder), also the net wheel torque of the MuJoCo runs, read from their
    metrics.json."""
    from wmr_mj.model import build_model, wheel_floor_friction
    from wmr_mj.params import robot_params, static_wheel_load

    if len(rows) != len(tasks):
        raise ValueError("one row per task expected")
    sc = tasks[0].scenario
    p = robot_params(sc["robot"])
    groups = _groups(axes, tasks, rows)
    bounds = sorted({round(g.bound, 9) for g in groups})
    bound_txt = " / ".join(f"{b:.3g}" for b in bounds)
    amps = sorted({float(r[AMPLITUDE]) for r in rows})
    repeats = max(t.repeat for t in tasks) + 1
    model = build_model(p)
    mu, g = wheel_floor_friction(model), float(-model.opt.gravity[2])
    load = static_wheel_load(p, g)
    shown = _shown(study, axes)
    fixed = [f"`{a.key} = {a.values[0]}`" for a in axes
             if len(a.values) == 1 and a.key not in shown]
    ran = (stats or {}).get("ran", len(rows))
    if ran == 0:
        when = f"{len(rows)} runs (all resumed from an earlier invocation)"
    elif ran < len(rows):
        when = f"{len(rows)} runs ({ran} in {wall:.0f} s, {len(rows) - ran} resumed)"
    else:
        when = f"{len(rows)} runs in {wall:.0f} s"
    L = [f"# Study `{study.name}`: {study.title}", "",
         f"{when}: the paper's disturbance "
         f"τd = [A sin(ωt + φ0), A cos(ωt + φ0)] on the right and left wheel, "
         f"ω = {sc['disturbance']['frequency']:g} rad/s, A from {_fmt(min(amps))} to "
         f"{_fmt(max(amps))} N m ({len(amps)} values); trajectory `{sc['trajectory']['name']}` "
         f"({_timing_text(sc['trajectory'])}), {sc['duration']:g} s per run, "
         f"dt = {sc['dt']:g} s" + (f", {repeats} seeds per point" if repeats > 1 else "")
         + (f"; set by --param: {', '.join(fixed)}" if fixed else "") + ".",
         "",
         f"**Fails** means: the run diverged, or {study.metric} > {study.threshold:g} m over the "
         "run" + (" (for any of the seeds)" if repeats > 1 else "") + ".",
         "",
         f"**Friction bound**: the torque one drive wheel can pass to the floor before it slips, "
         f"μ · N · r = {mu:g} × {load:.4g} N × {p.r:g} m = **{bound_txt} N m** "
         "(`model.friction_bound`: μ of MuJoCo's wheel–floor contact; N the static load of one "
         f"drive wheel, half of m g = {p.m:g} kg × {g:g} m/s² times 1 − x_G / x_c, the whole "
         "robot's centre of mass x_G = m_c d / m over the castor's contact point x_c = "
         "castor_x − castor_trail, both ahead of the axle). The analytic plant is the paper's "
         "no-slip model: it has no such bound, and no chassis on which the torque's reaction "
         "acts.", "",
         "## Amplitude at which each controller fails", "",
         f"| combination | {study.metric} at the smallest A (m) | holds up to (N m) | "
         "fails from (N m) | fails / friction bound | diverges from (N m) |",
         "|---|---|---|---|---|---|"]
    for g in groups:
        ok_up, first, again = _limit(g.verdicts(study))
        smallest = _cell(g.by_amp[min(g.by_amp)], study.metric)
        div = [a for a in sorted(g.by_amp)
               if any(r["status"] == "diverged" for r in g.by_amp[a])]
        div_txt = (f"{_fmt(div[0])} ({div[0] / g.bound:.3g} × bound)" if div
                   else f"> {_fmt(max(g.by_amp))} (never in the grid)")
        if first is None:
            fail_txt, ratio = f"> {_fmt(max(g.by_amp))} (never in the grid)", "—"
        else:
            # At the smallest A the disturbance is negligible: the error is the controller's own.
            fail_txt = _fmt(first) + (" (already the smallest A: the controller's own error)"
                                      if first == min(g.by_amp) else "")
            fail_txt += " (holds again at a larger A)" if again else ""
            # A controller that fails on its own says nothing about the friction bound.
            ratio = "—" if first == min(g.by_amp) else f"{first / g.bound:.3g}"
        L.append(f"| {_label(g.values, shown)} | {smallest} | "
                 f"{_fmt(ok_up) if ok_up is not None else '—'} | {fail_txt} | {ratio} | "
                 f"{div_txt} |")
    L += ["", "Each limit lies between the two swept amplitudes either side of it (the grid's "
          "resolution)."]
    if out is not None:
        L += _net_torque(groups, shown, Path(out))
    L += _plant_split(study, axes, groups, shown)
    L += ["", "## Why the plants differ", "",
          "The disturbance enters MuJoCo as a generalized force on each wheel hinge, like a motor "
          "torque, which the wheel's floor contact must pass on. A wheel whose torque exceeds "
          "what friction passes slips and is left with its own inertia Iw: the AFC's IN ≫ 2 Iw "
          "then makes its recursion diverge; far beyond the bound MuJoCo's soft contact raises "
          "the normal force with the friction it passes and throws the chassis off the floor "
          "(docs/paper-mapping.md, \"MuJoCo and the paper's disturbance\"). On the ideal "
          "model nothing slips; the error grows with A through the AFC's ≈ 1 rad/s bandwidth of "
          "the turning mode (the AFC bandwidth section of the same document).", "",
          f"## {study.metric} per run (m; div@t: diverged at t)", ""]
    col_groups = groups
    L.append("| A (N m) | " + " | ".join(_label(g.values, shown) for g in col_groups) + " |")
    L.append("|---|" + "---|" * len(col_groups))
    for a in amps:
        L.append(f"| {_fmt(a)} | " + " | ".join(
            _cell(g.by_amp.get(a, []), study.metric) for g in col_groups) + " |")
    L += ["", "![sweep](sweep.png)", "",
          "All rows: `sweep.csv`; each run's files: its sub-folder (`wmr-mj run --config "
          "FOLDER/scenario.toml` repeats it).", ""]
    return "\n".join(L)
