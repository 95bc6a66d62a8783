"""`wmr-mj sweep`: a grid of scenarios over dotted keys, on a local pool or on Dask.

    wmr-mj sweep --param disturbance.amplitude=1e-1:1e4:log:11 --param controller.name=pd,pd-afc

Every `--param KEY=V1,V2,...` is one axis of the grid; the runs are the full product of the axes,
times `--repeats K` (seed = base seed + repeat index). Values are TOML scalars (numbers,
true/false, bare words as strings) or ranges `lo:hi:log:N` / `lo:hi:lin:N`. Precedence is the
scenario's own: defaults < `--config` < the study preset (`--study`) < `--param`.

Every combination is resolved and validated before the first run starts, so a typo costs nothing.
Each run writes its sub-folder exactly as `wmr-mj run` does; a run whose folder already holds the
same scenario, complete (outputs/completeness.py), is not run again: an interrupted sweep is
resumable. The runs are deterministic, so the rows do not depend on where they ran: in process
(`--jobs 1`), on a local spawn pool (`--jobs N`) or on a Dask cluster (`--scheduler ADDRESS`).
Results: `sweep.csv` (one row per run, in grid order), `sweep.png`, and `study.md` for a study.
See docs/sweep.md.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import re
import sys
import tempfile
import time
import tomllib
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr_mj.argtypes import positive_float, positive_int
from wmr_mj.batch import terminate_pool
from wmr_mj.dask_cluster import DEFAULT_TIMEOUT, close, connect
from wmr_mj.divergence import reported
from wmr_mj.errors import (
    MAX_JOBS,
    MAX_RUNS,
    MAX_SCHEDULER_TIMEOUT,
    MAX_SEED,
    InputError,
    OutputError,
)
from wmr_mj.metrics import METRIC_KEYS
from wmr_mj.outputs.files import check_out_dir
from wmr_mj.outputs.folder import hold
from wmr_mj.pool import spawn_pool

DEFAULT_OUT = Path("recordings") / "sweep"
DEFAULT_METRIC = "rms_pos"
# Columns after the swept keys (the swept keys come first, in --param order).
FIXED_COLUMNS = ("repeat", "seed", "status", "diverged_at", *METRIC_KEYS, "run")
# A lost Dask worker (or a task that raised) is resubmitted this many times before its row is
# reported as an error. The runs are deterministic, so a retry gives the very same result.
DASK_RETRIES = 2
# Log axes in sweep.png when the values span at least this ratio (two decades).
_LOG_SPAN = 100.0

Report = Callable[[int, int, str, "dict[str, Any] | None"], None]


# --- the grid --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Axis:
    """One swept key and its values, in the order given."""

    key: str
    values: tuple[Any, ...]


@dataclass
class Task:
    """One run of the grid: the swept values, the repeat index and the resolved scenario."""

    index: int
    values: dict[str, Any]
    repeat: int
    scenario: dict[str, Any]
    name: str = ""

    @property
    def seed(self) -> int:
        return int(self.scenario["seed"])


def parse_scalar(text: str) -> Any:
    """A TOML value (`1e4`, `true`, `[1, 2, 3]`, `"x"`), else the bare word as a string."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    # `1\nx = 2` parses, but it is not one value: keep the text as it is.
    return doc["v"] if list(doc) == ["v"] else text


def _split_values(text: str) -> list[str]:
    """Split at commas that are not inside brackets, braces or quotes (`kp=[1,1,1],[2,2,2]`)."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _round(v: float) -> float:
    # 12 significant digits: folder names and CSV cells read 0.316227766017, not ...683794, and
    # a range gives the same values on every machine.
    return float(f"{v:.12g}")


def _range_spec(key: str, text: str) -> tuple[str, float, float, int] | None:
    """`lo:hi:log:N` or `lo:hi:lin:N` as (kind, lo, hi, N), checked; None if `text` is no range."""
    parts = text.split(":")
    if len(parts) != 4 or parts[2].strip() not in ("log", "lin"):
        return None
    kind = parts[2].strip()
    allowed = ("lo:hi:log:N with 0 < lo, 0 < hi and an integer N >= 1" if kind == "log"
               else "lo:hi:lin:N with finite lo, hi and an integer N >= 1")
    lo, hi, n = (parse_scalar(p.strip()) for p in (parts[0], parts[1], parts[3]))
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                  for v in (lo, hi))
    if not (numbers and isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise InputError(f"--param {key}", text, allowed)
    if kind == "log" and not (lo > 0 and hi > 0):
        raise InputError(f"--param {key}", text, allowed)
    return kind, lo, hi, n


def _expand_range(kind: str, lo: float, hi: float, n: int) -> list[float]:
    if n == 1:
        return [float(lo)]
    if kind == "lin":
        vals = [lo + (hi - lo) * i / (n - 1) for i in range(n)]
    else:
        a, b = math.log10(lo), math.log10(hi)
        vals = [10 ** (a + (b - a) * i / (n - 1)) for i in range(n)]
    vals[0], vals[-1] = float(lo), float(hi)
    return [_round(v) for v in vals]


def parse_range(key: str, text: str) -> list[float] | None:
    """`lo:hi:log:N` or `lo:hi:lin:N` as N floats, ends included; None if `text` is no range."""
    spec = _range_spec(key, text)
    return None if spec is None else _expand_range(*spec)


def _canonical(v: Any) -> Any:
    """A value as a run sees it: 1 and 1.0 are one number (the scenario holds either alike)."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, list):
        return [_canonical(x) for x in v]
    if isinstance(v, dict):
        return {k: _canonical(x) for k, x in v.items()}
    return v


def parse_param(item: str, max_values: int | None = None) -> Axis:
    """`KEY=V1,V2,...` (each value a TOML scalar or a range) as an Axis.

    With max_values, an axis of more values is refused from its text, before any range is
    expanded (a sweep of more runs than that is refused anyway).
    """
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or not re.fullmatch(r"[A-Za-z0-9_\-]+(\.[A-Za-z0-9_\-]+)*", key):
        raise InputError("--param", item, "KEY=V1,V2,... with a dotted scenario key")
    specs: list[tuple[Any, ...]] = []  # (kind, lo, hi, n) for a range, (value,) otherwise
    count = 0
    for part in _split_values(text):
        if not part:
            raise InputError(f"--param {key}", text, "a comma-separated list of values")
        rng = _range_spec(key, part)
        specs.append(rng if rng is not None else (parse_scalar(part),))
        count += rng[3] if rng is not None else 1
    if max_values is not None and count > max_values:
        raise InputError(f"--param {key}", f"{text} ({count} values)",
                         f"at most {max_values} runs in all (--max-runs N allows more)")
    values: list[Any] = []
    for spec in specs:
        values.extend(_expand_range(*spec) if len(spec) == 4 else spec)
    canon = [json.dumps(_canonical(v), sort_keys=True) for v in values]
    if len(set(canon)) != len(canon):
        # Two equal values would be two identical runs writing one folder.
        raise InputError(f"--param {key}", text, "distinct values (1 and 1.0 are one value)")
    return Axis(key, tuple(values))


def count_runs(axes: Sequence[Axis], repeats: int) -> int:
    """The number of runs of the grid, without making it."""
    return math.prod(len(a.values) for a in axes) * repeats


def check_run_count(axes: Sequence[Axis], repeats: int, max_runs: int = MAX_RUNS) -> int:
    """The grid's run count, or InputError beyond max_runs (before any scenario is resolved)."""
    n = count_runs(axes, repeats)
    if n > max_runs:
        sizes = " x ".join(str(len(a.values)) for a in axes)
        raise InputError("sweep", f"{n} runs ({sizes} values, {repeats} repeat(s))",
                         f"at most {max_runs} runs (--max-runs N allows more)")
    return n


def merge_axes(study_axes: Sequence[Axis], params: Sequence[Axis]) -> list[Axis]:
    """The study's axes with `--param` ones replacing those of the same key, then the rest."""
    seen: set[str] = set()
    for a in params:
        if a.key in seen:
            raise InputError("--param", a.key, "each key once (list its values after one '=')")
        seen.add(a.key)
    by_key = {a.key: a for a in params}
    axes = [by_key.pop(a.key, a) for a in study_axes]
    axes += [a for a in params if a.key in by_key]
    if not axes:
        raise InputError("--param", None, "at least one KEY=V1,V2,... (or --study NAME)")
    return axes


def _format_value(v: Any) -> str:
    """A value as a CSV cell and in folder names: TOML spelling for booleans, repr for floats."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def run_name(values: dict[str, Any], repeat: int) -> str:
    """The run's folder name, readable and unique: `disturbance.amplitude=0.1_plant=mujoco_r0`.

    Names come from the values only (not the grid position), so adding a value to an axis does not
    rename, and so re-run, the runs already done. A hash is added where the readable form could
    collide (characters replaced, or too long).
    """
    parts, exact = [], True
    for k, v in values.items():
        text = _format_value(v)
        safe = re.sub(r"[^A-Za-z0-9.+\-]", "~", text)
        exact = exact and safe == text
        parts.append(f"{k}={safe}")
    name = "_".join([*parts, f"r{repeat}"])
    if not exact or len(name) > 150:
        digest = hashlib.sha1(json.dumps([values, repeat], sort_keys=True).encode()).hexdigest()
        name = f"{name[:120]}_{digest[:10]}"
    return name


def plan_grid(axes: Sequence[Axis], config: str | Path | None = None,
              base: dict[str, Any] | None = None, repeats: int = 1) -> list[Task]:
    """Resolve and validate every run of the grid (axes in order, repeats innermost).

    Raises InputError for the first combination that is not a valid scenario, before anything
    runs: unknown keys, wrong types, and what only the trajectory and environment builders check
    (a CSV path, a trajectory option) are all caught here.
    """
    from wmr_mj.scenario import resolve

    if repeats < 1:
        raise InputError("--repeats", repeats, "an integer >= 1")
    base = dict(base or {})
    keys = [a.key for a in axes]
    for k in keys:
        base.pop(k, None)
    tasks: list[Task] = []
    for combo in itertools.product(*(a.values for a in axes)):
        values = dict(zip(keys, combo, strict=True))
        sc0 = resolve(config, {**base, **values})
        seed = int(sc0["seed"])
        if seed + repeats - 1 > MAX_SEED:
            raise InputError("--repeats", repeats, f"at most {MAX_SEED - seed + 1} from base seed "
                             f"{seed} (the seeds base + 0 ... K-1 stay <= {MAX_SEED})")
        for r in range(repeats):
            sc = json.loads(json.dumps(sc0))  # a private copy, as plain JSON data
            sc["seed"] = int(sc0["seed"]) + r
            tasks.append(Task(len(tasks), values, r, sc))
    _check_builders(tasks)
    names = [run_name(t.values, t.repeat) for t in tasks]
    if len(set(names)) != len(names):  # e.g. 1 and 1.0 on one axis
        raise InputError("--param", ", ".join(keys), "values that differ once written out")
    for t, n in zip(tasks, names, strict=True):
        t.name = n
    return tasks


def _check_builders(tasks: Sequence[Task]) -> None:
    """Build each distinct reference and environment once: their options are checked there."""
    from wmr_mj.environment.registry import make_environment
    from wmr_mj.trajectories.registry import make_reference

    seen: set[str] = set()
    for t in tasks:
        sc = t.scenario
        key = json.dumps([sc["trajectory"], sc["duration"], sc["environment"]], sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        make_reference(sc["trajectory"], sc["environment"])
        make_environment(sc)


# --- running ----------------------------------------------------------------------------------

def _json_doc(result: dict[str, Any]) -> dict[str, Any]:
    """A result as metrics.json holds it (NaN -> null), so fresh and resumed rows are equal."""
    from wmr_mj.outputs.files import json_safe

    return json.loads(json.dumps(json_safe(result)))


def _run_local(sc: dict[str, Any], run_dir: str, rerun: bool) -> dict[str, Any]:
    """Pool worker: run into run_dir on this machine's file system."""
    from wmr_mj.runner import run_scenario

    return _json_doc(run_scenario(sc, run_dir, rerun=rerun, progress=False))


def _run_remote(sc: dict[str, Any], rerun: bool) -> dict[str, bytes]:
    """Dask task: run into a private temporary folder and return its files.

    The worker may be on another machine with no view of the client's DIR, so the files travel
    back with the result and the client writes them (metrics.json last).
    """
    from wmr_mj.runner import run_scenario

    with tempfile.TemporaryDirectory(prefix="wmr-sweep-") as tmp:
        run_scenario(sc, tmp, rerun=rerun, progress=False)
        return {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}


def _store_files(run_dir: Path, files: dict[str, bytes]) -> dict[str, Any]:
    from wmr_mj.outputs.files import atomic_write_bytes
    from wmr_mj.outputs.folder import FolderLock, clear_run_files

    with FolderLock(run_dir):
        clear_run_files(run_dir)
        for name, data in files.items():
            if name != "metrics.json":
                atomic_write_bytes(run_dir / name, data)
        # Last: it vouches for the files it lists (outputs/completeness.py).
        atomic_write_bytes(run_dir / "metrics.json", files["metrics.json"])
    return json.loads(files["metrics.json"])


def _error_doc(exc: BaseException) -> dict[str, Any]:
    text = " ".join(str(exc).split())  # one line on stderr, whatever the message holds
    return {"status": "error", "diverged_at": None, "metrics": {},
            "reason": f"{type(exc).__name__}: {text}"}


def row_of(task: Task, doc: dict[str, Any]) -> dict[str, Any]:
    """The sweep.csv row of one run."""
    row: dict[str, Any] = dict(task.values)
    row.update({"repeat": task.repeat, "seed": task.seed, "status": doc["status"],
                "diverged_at": doc.get("diverged_at")})
    # Through `reported`: no figure of a run that did not finish, even from an older file.
    m = reported(doc["status"], doc.get("metrics") or {})
    row.update({k: m.get(k) for k in METRIC_KEYS})
    row["run"] = task.name
    return row


def _execute_local(todo: Sequence[Task], out: Path, jobs: int, rerun: bool
                   ) -> Iterator[tuple[Task, dict[str, Any]]]:
    if jobs <= 1 or len(todo) <= 1:
        for t in todo:
            try:
                doc = _run_local(t.scenario, str(out / t.name), rerun)
            except (OutputError, InputError):
                raise  # a full disk or a folder held by another run: the others would fail too
            except Exception as e:  # one broken run must not lose the other rows
                doc = _error_doc(e)
            yield t, doc
        return
    pool = spawn_pool(min(jobs, len(todo)))
    try:
        futures = {pool.submit(_run_local, t.scenario, str(out / t.name), rerun): t
                   for t in todo}
        for fut in cf.as_completed(futures):
            try:
                doc = fut.result()
            except (OutputError, InputError):
                raise
            except Exception as e:
                doc = _error_doc(e)
            yield futures[fut], doc
    except BaseException:
        terminate_pool(pool)
        raise
    pool.shutdown()


def _worker_info() -> tuple[str, str | None]:
    """On a Dask worker: the wmr_mj version and git commit it would run."""
    from wmr_mj.runner import provenance

    prov = provenance(0)
    return prov["wmr_mj"], prov["git_commit"]


def check_workers(client: Any, address: str) -> list[str]:
    """Warnings about the cluster's workers; InputError if one cannot import the project."""
    try:
        info = client.run(_worker_info)
    except Exception as e:  # whatever a worker without the project raises while unpickling
        raise InputError("--scheduler", address,
                         f"workers that can import wmr_mj: install the project on every worker "
                         f"machine ({type(e).__name__}: {e})") from None
    if not info:
        return ["no workers are connected yet; the runs wait for them"]
    mine = _worker_info()
    other = sorted(w for w, v in info.items() if tuple(v) != mine)
    if other:
        # Not fatal (a clean checkout of the same commit gives the same rows), but the rows say
        # which code made them only through each run's metrics.json provenance.
        return [f"{len(other)} worker(s) run another wmr_mj version or commit than this machine "
                f"({mine[0]} {mine[1]}): {', '.join(other[:3])}"]
    return []


def _execute_dask(todo: Sequence[Task], out: Path, client: Any, rerun: bool
                  ) -> Iterator[tuple[Task, dict[str, Any]]]:
    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]
    # One task per run, no fusing or batching: results stream back as each run finishes, and a
    # worker lost mid-run costs only its own runs, which the scheduler reschedules (and
    # `retries` resubmits if they end as KilledWorker).
    futures = {client.submit(_run_remote, t.scenario, rerun, key=f"wmr-run-{tag}-{t.index}",
                             retries=DASK_RETRIES, pure=False): t for t in todo}
    try:
        # loop=: the client is not the process-wide default (set_as_default=False)
        for fut in as_completed(futures, loop=client.loop):
            t = futures[fut]
            try:
                doc = _store_files(out / t.name, fut.result())
            except (OutputError, InputError):
                raise  # this machine's DIR cannot take the files
            except Exception as e:
                doc = _error_doc(e)
            if doc["status"] == "interrupted":
                # A worker shut down mid-run, not a Ctrl-C here: go on; a re-run redoes it.
                doc = _error_doc(RuntimeError("interrupted on its worker"))
            fut.release()  # the files can be large; do not keep them on the cluster
            yield t, doc
    except BaseException:
        client.cancel(list(futures))
        raise


def run_sweep(tasks: Sequence[Task], out: str | Path, *, jobs: int = 1, client: Any = None,
              rerun: bool = False, report: Report | None = None,
              stats: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Run every task into out/<name>/ (skipping complete ones); return the rows in grid order.

    `client` (a dask.distributed Client) sends the runs to its cluster; otherwise they run on a
    local process pool of `jobs` workers (in this process for jobs <= 1). A diverged run is a row
    like any other; a run that raised gets status "error" and the reason on stderr. `stats`, if
    given, receives the counts "resumed" and "ran".
    """
    from wmr_mj.outputs.folder import FolderLock

    with FolderLock(out):
        return _run_sweep(tasks, Path(out), jobs, client, rerun, report, stats)


def _run_sweep(tasks: Sequence[Task], out: Path, jobs: int, client: Any, rerun: bool,
               report: Report | None, stats: dict[str, int] | None) -> list[dict[str, Any]]:
    from wmr_mj.outputs.completeness import check_run

    rows: list[dict[str, Any] | None] = [None] * len(tasks)
    slot = {id(t): i for i, t in enumerate(tasks)}
    todo: list[Task] = []
    redo: list[str] = []
    for t in tasks:
        # The one completeness check (outputs/completeness.py), for the files this sweep writes.
        doc, problem = check_run(out / t.name, t.scenario, rerun=rerun)
        if doc is not None:
            rows[slot[id(t)]] = row_of(t, doc)
        else:
            todo.append(t)
            if (out / t.name / "metrics.json").exists():
                redo.append(f"{t.name} ({problem})")
    done = len(tasks) - len(todo)
    if stats is not None:
        stats.update(resumed=done, ran=0)
    if report:
        report(done, len(tasks), f"{done} already complete", None)
        for what in redo:
            report(done, len(tasks), f"redoing {what}", None)
    results = (_execute_dask(todo, out, client, rerun) if client is not None
               else _execute_local(todo, out, jobs, rerun))
    try:
        for t, doc in results:
            rows[slot[id(t)]] = row_of(t, doc)
            done += 1
            if stats is not None:
                stats["ran"] += 1
            if doc["status"] == "error":
                print(f"wmr-mj sweep: {t.name}: {doc['reason']}", file=sys.stderr, flush=True)
            if report:
                report(done, len(tasks), t.name, rows[slot[id(t)]])
            if doc["status"] == "interrupted":
                # The loop turned Ctrl-C into this status (a run in this process): stop the sweep.
                raise KeyboardInterrupt
    finally:
        with contextlib.suppress(Exception):
            results.close()
    return [r for r in rows if r is not None]


# --- outputs ----------------------------------------------------------------------------------

def columns(axes: Sequence[Axis]) -> list[str]:
    return [*(a.key for a in axes), *FIXED_COLUMNS]


def write_csv(path: str | Path, axes: Sequence[Axis], rows: Sequence[dict[str, Any]]) -> None:
    """sweep.csv, atomically: the swept keys, repeat, seed, status, diverged_at, the metrics."""
    from wmr_mj.outputs.files import atomic_write_text

    cols = columns(axes)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: "" if row.get(k) is None else
                    (_format_value(row[k]) if k in row and k not in FIXED_COLUMNS else row[k])
                    for k in cols})
    atomic_write_text(path, buf.getvalue())


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _spans_decades(values: Sequence[float]) -> bool:
    pos = [v for v in values if _is_number(v)]
    return bool(pos) and min(pos) > 0 and max(pos) / min(pos) >= _LOG_SPAN


def plot_axes(axes: Sequence[Axis]) -> tuple[Axis, list[Axis]]:
    """(x axis, line axes): x is the first key with more than one value, lines the other such."""
    varying = [a for a in axes if len(a.values) > 1]
    x = varying[0] if varying else axes[0]
    return x, [a for a in varying if a is not x]


@dataclass
class _Line:
    label: str
    x: list[Any] = field(default_factory=list)
    mean: list[float] = field(default_factory=list)
    lo: list[float] = field(default_factory=list)
    hi: list[float] = field(default_factory=list)
    diverged: list[Any] = field(default_factory=list)


def _lines(axes: Sequence[Axis], rows: Sequence[dict[str, Any]], metric: str) -> list[_Line]:
    """One line per combination of the other varying keys; mean and range over repeats."""
    xa, others = plot_axes(axes)
    lines = []
    for combo in itertools.product(*(a.values for a in others)):
        fixed = dict(zip((a.key for a in others), combo, strict=True))
        mine = [r for r in rows if all(r.get(k) == v for k, v in fixed.items())]
        label = ", ".join(f"{k}={_format_value(v)}" for k, v in fixed.items()) or metric
        line = _Line(label)
        for xv in xa.values:
            at = [r for r in mine if r.get(xa.key) == xv]
            ys = [float(r[metric]) for r in at if r["status"] == "ok" and _is_number(r.get(metric))]
            if any(r["status"] == "diverged" for r in at):
                line.diverged.append(xv)
            if ys:
                line.x.append(xv)
                line.mean.append(sum(ys) / len(ys))
                line.lo.append(min(ys))
                line.hi.append(max(ys))
        lines.append(line)
    return lines


def plot_sweep(path: str | Path, axes: Sequence[Axis], rows: Sequence[dict[str, Any]],
               metric: str = DEFAULT_METRIC) -> None:
    """sweep.png: `metric` against the first swept key, one line per combination of the others.

    Diverged runs are drawn as crosses along the top edge, one row per line: the metric of a run
    cut short by its divergence covers only its first steps and would read as a small error.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from wmr_mj.outputs.files import atomic_path

    xa, _ = plot_axes(axes)
    numeric_x = all(_is_number(v) for v in xa.values)
    pos = {v: (float(v) if numeric_x else float(i)) for i, v in enumerate(xa.values)}
    fig = Figure(figsize=(9, 5.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    lines = _lines(axes, rows, metric)
    all_y: list[float] = []
    for i, ln in enumerate(lines):
        color = f"C{i % 10}"
        xs = [pos[v] for v in ln.x]
        ax.plot(xs, ln.mean, marker="o", ms=4, color=color, label=ln.label)
        if any(lo != hi for lo, hi in zip(ln.lo, ln.hi, strict=True)):
            ax.fill_between(xs, ln.lo, ln.hi, color=color, alpha=0.2, lw=0)
        if ln.diverged:
            # x in data units, y in axes units: the crosses sit on the top edge whatever the scale
            # (staggered per line, so that crosses at one x stay visible)
            y = 0.97 - 0.025 * (i % 12)
            ax.plot([pos[v] for v in ln.diverged], [y] * len(ln.diverged), ls="none",
                    marker="x", ms=8, mew=2, color=color, transform=ax.get_xaxis_transform())
        all_y += ln.lo + ln.hi
    if numeric_x and _spans_decades(list(pos.values())):
        ax.set_xscale("log")
    if not numeric_x:
        ax.set_xticks(list(pos.values()), [_format_value(v) for v in xa.values])
        ax.set_xlim(-0.5, len(xa.values) - 0.5)
    if all_y and _spans_decades(all_y) and min(all_y) > 0:
        ax.set_yscale("log")
    ax.set_xlabel(xa.key)
    ax.set_ylabel(metric)
    constants = [f"{a.key}={_format_value(a.values[0])}" for a in axes if len(a.values) == 1]
    title = f"{metric} vs {xa.key}"
    if constants:
        import textwrap

        title += "\n" + "\n".join(textwrap.wrap(", ".join(constants), 120))
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if any(ln.diverged for ln in lines):
        ax.plot([], [], ls="none", marker="x", color="0.3",
                label="diverged (crosses along the top)")
    if len(lines) > 1 or any(ln.diverged for ln in lines):
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)


# --- the command ------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `sweep` subcommand's flags (wired by wmr_mj.cli)."""
    from wmr_mj.studies import STUDIES

    p.add_argument("--config", help="scenario TOML applied to every run (flags override it)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a swept dotted scenario key; values are TOML scalars or ranges "
                        "lo:hi:log:N, lo:hi:lin:N (repeatable: the grid is the full product)")
    p.add_argument("--out", help=f"output folder (default {DEFAULT_OUT}, or "
                                 f"{DEFAULT_OUT}-<study> with --study)")
    p.add_argument("--jobs", type=positive_int("--jobs", MAX_JOBS),
                   help="local worker processes (default: all cores; ignored with --scheduler)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.1:8786")
    p.add_argument("--scheduler-timeout",
                   type=positive_float("--scheduler-timeout", MAX_SCHEDULER_TIMEOUT),
                   default=DEFAULT_TIMEOUT, metavar="SECONDS",
                   help=f"how long to wait for the scheduler to answer, and then for a first "
                        f"worker, before giving up (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--repeats", type=positive_int("--repeats"), default=1,
                   help="runs per combination, seeds = base seed + 0..K-1 (default 1)")
    p.add_argument("--study", choices=sorted(STUDIES),
                   help="a built-in study (its axes; --param replaces or adds axes)")
    p.add_argument("--metric", default=None,
                   help=f"the metric of sweep.png (default {DEFAULT_METRIC}; one of "
                        f"{', '.join(METRIC_KEYS)})")
    p.add_argument("--rerun", action=argparse.BooleanOptionalAction, default=False,
                   help="write each run's run.rrd (default off: sweeps stay light)")
    p.add_argument("--max-runs", type=positive_int("--max-runs"), default=MAX_RUNS,
                   metavar="N", help=f"refuse a grid of more runs than N, counted before "
                                     f"anything is resolved (default {MAX_RUNS})")


def run(args: argparse.Namespace) -> int:
    """`wmr-mj sweep`: validate the whole grid, run it, write sweep.csv, sweep.png (study.md)."""
    from wmr_mj.batch import BatchProgress, default_jobs
    from wmr_mj.studies import STUDIES

    study = STUDIES[args.study] if args.study else None
    metric = args.metric or (study.metric if study else DEFAULT_METRIC)
    if metric not in METRIC_KEYS:
        raise InputError("--metric", metric, f"one of {', '.join(METRIC_KEYS)}")
    max_runs = args.max_runs
    params = [parse_param(item, max_runs) for item in args.param]
    study_axes = [parse_param(a, max_runs) for a in study.axes] if study else []
    axes = merge_axes(study_axes, params)
    check_run_count(axes, args.repeats, max_runs)
    out = Path(args.out) if args.out else (
        DEFAULT_OUT.with_name(f"{DEFAULT_OUT.name}-{study.name}") if study else DEFAULT_OUT)
    check_out_dir(out, files=("sweep.csv", "sweep.png", "study.md"))
    tasks = plan_grid(axes, args.config, study.base if study else None, args.repeats)
    n_comb = len(tasks) // args.repeats
    client = connect(args.scheduler, args.scheduler_timeout) if args.scheduler else None
    try:
        if client is not None:
            for w in check_workers(client, args.scheduler):
                print(f"wmr-mj sweep: warning: {w}", file=sys.stderr)
        # Once everything is known to work, so that a refusal leaves no folder behind. One sweep
        # per folder at a time; the CLI releases it when the command returns.
        hold(out)
    except BaseException:
        if client is not None:
            close(client)
        raise
    jobs = args.jobs or default_jobs()
    where = f"Dask scheduler {args.scheduler}" if client else f"{jobs} local worker(s)"
    print(f"wmr-mj sweep: {len(tasks)} runs ({n_comb} combinations x {args.repeats} repeat(s)) "
          f"on {where} -> {out}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    stats: dict[str, int] = {}
    try:
        rows = run_sweep(tasks, out, jobs=jobs, client=client, rerun=args.rerun,
                         report=BatchProgress(sys.stderr), stats=stats)
    finally:
        if client is not None:
            close(client)
    wall = time.perf_counter() - t0
    write_csv(out / "sweep.csv", axes, rows)
    plot_sweep(out / "sweep.png", axes, rows, metric)
    extra = ""
    if study is not None:
        path = study.write_report(out, axes, tasks, rows, wall, stats)
        extra = f", {path}"
    n_div = sum(r["status"] == "diverged" for r in rows)
    n_err = sum(r["status"] == "error" for r in rows)
    print(f"{len(rows)} runs ({n_div} diverged, {n_err} failed) in {wall:.0f} s: "
          f"{out / 'sweep.csv'}, {out / 'sweep.png'}{extra}")
    return 1 if n_err else 0
