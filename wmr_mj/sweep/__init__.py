"""`wmr-mj sweep`: a grid of scenarios over dotted keys, run by the engine (wmr_mj/engine.py).

    wmr-mj sweep --param disturbance.amplitude=1e-1:1e4:log:11 --param controller.name=pd,pd-afc

Every `--param KEY=V1,V2,...` is one axis of the grid; the runs are the full product of the axes,
times `--repeats K` (seed = base seed + repeat index). Values are TOML scalars (numbers,
true/false, bare words as strings) or ranges `lo:hi:log:N` / `lo:hi:lin:N`. Precedence is the
scenario's own: defaults < `--config` < the study preset (`--study`) < `--param`.

By concept: the grid syntax and run count (`grid`), planning every run before the first starts
(`plan`), running them (`run_sweep` here, on wmr_mj.engine: resume, errors, the backends) and
the files (`outputs`: sweep.csv, sweep.png). The command's flags are wired in wmr_mj/cli.py.
See docs/sweep.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wmr_mj.engine import DASK_RETRIES, Dask, Job, Pool, Report, Serial, Stats, execute
from wmr_mj.engine import error_doc as _error_doc
from wmr_mj.sweep.grid import (
    Axis,
    check_run_count,
    count_runs,
    format_value,
    merge_axes,
    parse_overrides,
    parse_param,
    parse_range,
    parse_scalar,
    run_name,
)
from wmr_mj.sweep.outputs import (
    DEFAULT_METRIC,
    FIXED_COLUMNS,
    columns,
    plot_axes,
    plot_sweep,
    row_of,
    write_csv,
)
from wmr_mj.sweep.plan import Task, plan_grid

DEFAULT_OUT = Path("recordings") / "sweep"

__all__ = ["DASK_RETRIES", "DEFAULT_METRIC", "DEFAULT_OUT", "FIXED_COLUMNS", "Axis", "Task",
           "_error_doc", "check_run_count", "columns", "count_runs", "format_value",
           "merge_axes", "parse_overrides", "parse_param", "parse_range", "parse_scalar",
           "plan_grid", "plot_axes", "plot_sweep", "row_of", "run_name", "run_sweep",
           "write_csv"]


def run_sweep(tasks: Sequence[Task], out: str | Path, *, jobs: int = 1, client: Any = None,
              rerun: bool = False, report: Report | None = None,
              stats: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Run every task into out/<name>/ (skipping complete ones); return the rows in grid order.

    `client` (a dask.distributed Client) sends the runs to its cluster; otherwise they run on a
    local process pool of `jobs` workers (in this process for jobs <= 1). A diverged run is a row
    like any other; a run that raised gets status "error" and the reason on stderr. `stats`, if
    given, receives the counts "resumed" and "ran". `report` hears (done, total, what, row).
    """
    backend = Dask(client) if client is not None else (Pool(jobs) if jobs > 1 else Serial())
    st = Stats()
    try:
        docs = execute([Job(t.name, t.scenario) for t in tasks], out, backend, rerun=rerun,
                       report=_Rows(report, tasks) if report is not None else None, stats=st,
                       who="wmr-mj sweep")
    finally:
        if stats is not None:
            stats.update(resumed=st.resumed, ran=st.ran)
    return [row_of(t, d) for t, d in zip(tasks, docs, strict=True)]


class _Rows:
    """An engine report that hands `report` the sweep.csv row of each finished run."""

    def __init__(self, report: Report, tasks: Sequence[Task]) -> None:
        self.report = report
        self.by_name = {t.name: t for t in tasks}
        if hasattr(report, "plan"):
            self.plan = report.plan

    def __call__(self, done: int, total: int, what: str, doc: dict[str, Any] | None) -> None:
        self.report(done, total, what, None if doc is None else row_of(self.by_name[what], doc))
