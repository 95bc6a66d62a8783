"""One executor for every batch of runs (`paper`, `sweep`): serial, a local process pool or Dask.

`execute(jobs, out, backend)` runs each job into `out/<job.name>/` and returns one result
document per job, in the jobs' order. The rules are the same on every backend:

- Resume: a folder that passes the completeness check for the job's own scenario
  (outputs/completeness.py) is taken as it is; anything else is run again.
- Order: longest first (expected cost), so that no long run starts last and leaves the other
  workers idle at the end.
- Errors: a run that raises becomes a document with status "error" and a one-line `reason`; the
  batch goes on. Only what would fail every other run too (an output that cannot be written,
  bad input) ends the batch.
- Lost workers: when a local pool's worker process dies (SIGKILL, the OOM killer), the runs the
  pool had not finished run again, each in a worker process of its own, so that a further death
  is known to be that run's: a run that kills its worker POOL_RETRIES times so is an "error" row.
  On Dask a run whose worker dies is run again on another, until the scheduler's
  `allowed-failures` (3 by default) deaths make it an "error" row; a run that raises on its
  worker (a full temporary disk there, a controller it cannot import) is resubmitted
  DASK_RETRIES times, then it is an "error" row.
- Where results land: on the serial and pool backends a worker writes its run's folder on this
  machine's file system, metrics.json last. On Dask a worker runs into a private temporary
  folder and returns the files; the client writes them into `out`, metrics.json last. Either
  way a folder whose run did not finish holds no metrics.json that vouches for it, and nothing
  reads such a folder: a lost worker's half-written files are redone, never read.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import os
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr_mj import interrupt
from wmr_mj.errors import InputError, OutputError

# After a local worker process died, a run that kills the worker it runs in alone this many times
# is given up (an "error" row).
POOL_RETRIES = 2
# A run that raised on its Dask worker is resubmitted this many times (the worker's own trouble,
# such as a full temporary disk, may have passed; a worker's death is the scheduler's to
# retry). The runs are deterministic, so a retry that succeeds gives the very same result.
DASK_RETRIES = 2

# CPU per simulated step of each plant, relative: bench/run.py measures MuJoCo at about 18 times
# the analytic plant (the compiled loop). Only the order of the runs depends on it.
_STEP_COST = {"mujoco": 18.0, "analytic": 1.0}


def expected_cost(sc: dict[str, Any]) -> float:
    """A scenario's expected CPU time, in units of an analytic step (for scheduling only)."""
    return float(sc["duration"]) / float(sc["dt"]) * _STEP_COST.get(sc["plant"], 18.0)


@dataclass
class Job:
    """One run of a batch: its folder name under the batch's folder and its resolved scenario."""

    name: str
    scenario: dict[str, Any]

    @property
    def cost(self) -> float:
        return expected_cost(self.scenario)


@dataclass
class Serial:
    """Every run in this process, one after another."""


@dataclass
class Pool:
    """A local pool of `jobs` worker processes, forked where safe, else spawned (wmr_mj/pool.py)."""

    jobs: int


@dataclass
class Dask:
    """The workers of a dask.distributed Client's cluster."""

    client: Any
    address: str = ""


Backend = Serial | Pool | Dask


@dataclass
class Stats:
    """What a batch did: runs taken from earlier invocations, runs made now, and per run made
    now where and when it ran (for bench/run.py's breakdown of the wall time)."""

    resumed: int = 0
    ran: int = 0
    failed: int = 0
    wall_s: float = 0.0
    started_at: float = 0.0  # time.time() when the batch began, the spans' clock
    # (job name, worker id, start, end, CPU s of the worker's process, all its threads):
    # time.time() on the worker, seconds
    spans: list[tuple[str, str, float, float, float]] = field(default_factory=list)


def error_doc(exc: BaseException | str) -> dict[str, Any]:
    """The result of a run that raised: status "error" and a one-line reason."""
    text = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    return {"status": "error", "diverged_at": None, "metrics": {},
            "reason": " ".join(text.split())}  # one line on stderr, whatever the message holds


def _json_doc(result: dict[str, Any]) -> dict[str, Any]:
    """A result as metrics.json holds it (NaN -> null), so fresh and resumed rows are equal."""
    from wmr_mj.outputs.files import json_safe

    return json.loads(json.dumps(json_safe(result)))


def _run_here(sc: dict[str, Any], run_dir: str, rerun: bool) -> tuple[dict[str, Any], list]:
    """Pool worker (or this process): run into run_dir on this machine's file system."""
    from wmr_mj.pool import UNLOADED
    from wmr_mj.registry import unloaded_names
    from wmr_mj.runner import run_scenario

    missing = unloaded_names(sc, UNLOADED) if UNLOADED else None
    if missing is not None:
        raise RuntimeError(missing)  # this run's row; not an InputError, which ends the batch

    t0, c0 = time.time(), time.process_time()
    doc = _json_doc(run_scenario(sc, run_dir, rerun=rerun, progress=False))
    return doc, [f"pid {os.getpid()}", t0, time.time(), time.process_time() - c0]


def _run_remote(sc: dict[str, Any], rerun: bool, registrations: list
                ) -> tuple[dict[str, bytes], list]:
    """Dask task: run into a private temporary folder and return its files.

    The worker may be on another machine with no view of the client's folder, so the files
    travel back with the result and the client writes them (metrics.json last). The names
    registered in the client's process are registered here first.
    """
    from wmr_mj.build import keep_references
    from wmr_mj.registry import replay, unloaded_names
    from wmr_mj.runner import run_scenario

    missing = unloaded_names(sc, replay(registrations))
    if missing is not None:
        raise RuntimeError(missing)
    keep_references()  # a worker runs each path many times
    t0, c0 = time.time(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="wmr-run-", dir=_worker_scratch()) as tmp:
        run_scenario(sc, tmp, rerun=rerun, progress=False)
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}
    return files, [f"{os.uname().nodename} pid {os.getpid()}", t0, time.time(),
                   time.process_time() - c0]


def _worker_scratch() -> str | None:
    """The Dask worker's own local directory (None: the system's temporary one). A worker that
    is killed mid-run cannot remove its run's folder; Dask removes a dead worker's directory
    when the next worker starts there."""
    try:
        from distributed import get_worker

        return get_worker().local_directory
    except Exception:  # not in a worker (the task run in a plain process)
        return None


def store_files(run_dir: Path, files: dict[str, bytes]) -> dict[str, Any]:
    """Write a run's files, returned by a remote worker, into run_dir; metrics.json last."""
    from wmr_mj.outputs.files import atomic_write_bytes
    from wmr_mj.outputs.folder import FolderLock, clear_run_files

    if "metrics.json" not in files:
        raise RuntimeError("the worker returned no metrics.json")
    with FolderLock(run_dir):
        clear_run_files(run_dir)
        for name, data in files.items():
            if name != "metrics.json":
                atomic_write_bytes(run_dir / name, data)
        # Last: it vouches for the files it lists (outputs/completeness.py).
        atomic_write_bytes(run_dir / "metrics.json", files["metrics.json"])
    return json.loads(files["metrics.json"])


Result = tuple[int, dict[str, Any], list | None]  # job index, document, (worker, start, end)


def _serial(jobs: Sequence[Job], todo: Sequence[int], out: Path, rerun: bool
            ) -> Iterator[Result]:
    from wmr_mj.build import references_kept

    with references_kept():  # a batch runs each path many times
        for i in todo:
            try:
                doc, span = _run_here(jobs[i].scenario, str(out / jobs[i].name), rerun)
            except (OutputError, InputError):
                raise  # a full disk or a folder held by another run: the others would fail too
            except Exception as e:  # one broken run must not lose the other rows
                doc, span = error_doc(e), None
            yield i, doc, span


def _pool(jobs: Sequence[Job], todo: Sequence[int], out: Path, rerun: bool, workers: int
          ) -> Iterator[Result]:
    from wmr_mj.pool import held_while_forking, start_method, start_pool

    left = list(todo)
    method = start_method()  # one for every pool of the batch (pool.start_method)
    pool = start_pool(min(workers, len(left)), method)  # never more workers than runs to do
    broken = False
    try:
        futures: dict[cf.Future, int] = {}
        try:
            with held_while_forking(method):  # the workers start at the first submit
                for i in left:
                    futures[pool.submit(_run_here, jobs[i].scenario, str(out / jobs[i].name),
                                        rerun)] = i
        except BrokenProcessPool:
            broken = True  # a worker died as the runs were handed out
        for fut in cf.as_completed(futures):
            i = futures[fut]
            try:
                doc, span = fut.result()
            except BrokenProcessPool:
                broken = True  # a worker process died: every unfinished run is lost with it
                continue
            except (OutputError, InputError):
                raise
            except Exception as e:
                doc, span = error_doc(e), None
            left.remove(i)
            yield i, doc, span
    except BaseException:
        # Ctrl-C, SIGTERM, a fatal error: stop now, not after the running runs. Their folders
        # hold no metrics.json (or an "interrupted" one): a re-run redoes them.
        terminate_pool(pool)
        raise
    if not broken:
        _finish(pool, method)
        return
    terminate_pool(pool)
    print(f"wmr-mj: a worker process died; running the {len(left)} unfinished run(s) again, "
          f"each in a worker of its own", file=sys.stderr, flush=True)
    yield from _isolated(jobs, left, out, rerun, workers, method)


def _finish(pool: cf.ProcessPoolExecutor, method: str) -> None:
    """Shut a pool down whose runs are done."""
    # A spawned worker's exit (interpreter teardown, seconds on a loaded machine) is not waited
    # for: it overlaps what the command does next (the report), and the pool's own thread joins
    # it. A forked one ends at once (os._exit), and its pool's thread, left running, would make
    # this process's next batch spawn (pool.start_method).
    pool.shutdown(wait=method == "fork")


def _isolated(jobs: Sequence[Job], left: Sequence[int], out: Path, rerun: bool, workers: int,
              method: str) -> Iterator[Result]:
    """After a worker died: each run in a one-worker pool, `workers` at a time, so that a death
    is known to be that run's. A run whose worker dies POOL_RETRIES times is an error row."""
    from collections import deque

    from wmr_mj.pool import held_while_forking, start_pool

    pending = deque(left)
    losses = dict.fromkeys(left, 0)
    running: dict[cf.Future, tuple[int, cf.ProcessPoolExecutor]] = {}
    idle: list[cf.ProcessPoolExecutor] = []
    try:
        while pending or running:
            while pending and len(running) < workers:
                i = pending.popleft()
                pool = idle.pop() if idle else start_pool(1, method)
                try:
                    with held_while_forking(method):
                        fut = pool.submit(_run_here, jobs[i].scenario, str(out / jobs[i].name),
                                          rerun)
                except BrokenProcessPool:  # an idle worker died: not this run's loss
                    terminate_pool(pool)
                    pending.appendleft(i)
                    continue
                except BaseException:  # a stop held back while it forked: in no list yet
                    terminate_pool(pool)
                    raise
                running[fut] = (i, pool)
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                i, pool = running.pop(fut)
                try:
                    doc, span = fut.result()
                    idle.append(pool)
                except BrokenProcessPool:
                    terminate_pool(pool)
                    losses[i] += 1
                    if losses[i] < POOL_RETRIES:
                        pending.append(i)
                        continue
                    doc, span = error_doc(f"lost: its worker process died each of the "
                                          f"{losses[i]} times it ran alone"), None
                except (OutputError, InputError):
                    raise
                except Exception as e:
                    idle.append(pool)
                    doc, span = error_doc(e), None
                yield i, doc, span
    except BaseException:
        terminate_pool(*(pool for _, pool in running.values()), *idle)
        raise
    for pool in idle:
        _finish(pool, method)


# How long stopped workers get to end before they are killed, s.
TERMINATE_GRACE_S = 2.0


def terminate_pool(*pools: cf.ProcessPoolExecutor) -> None:
    """Stop the pools' workers now (Ctrl-C, SIGTERM), not after their runs: every worker is
    signalled before any is waited for."""
    procs = []
    for pool in pools:
        # no public handle on the workers
        procs += list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    # A SIGTERM that reaches a forked worker before Python has set its signals up in the child
    # is dropped there: whoever has not ended within the grace gets SIGKILL.
    deadline = time.monotonic() + TERMINATE_GRACE_S
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(timeout=max(0.0, deadline - time.monotonic()))
    for proc in procs:
        with contextlib.suppress(Exception):
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=1)


def _dask(jobs: Sequence[Job], todo: Sequence[int], out: Path, rerun: bool, client: Any
          ) -> Iterator[Result]:
    from distributed import as_completed

    from wmr_mj.registry import in_process_registrations

    tag = uuid.uuid4().hex[:8]
    regs = in_process_registrations()
    # One task per run, no fusing or batching: results stream back as each run finishes, and a
    # worker lost mid-run costs only its own runs, which the scheduler reschedules (and
    # `retries` resubmits if they end as KilledWorker). Submitted longest first, with a
    # priority that keeps that order on the scheduler.
    futures = {client.submit(_run_remote, jobs[i].scenario, rerun, regs,
                             key=f"wmr-run-{tag}-{i}", retries=DASK_RETRIES, pure=False,
                             priority=len(todo) - k): i
               for k, i in enumerate(todo)}
    try:
        # loop=: the client is not the process-wide default (set_as_default=False)
        for fut in as_completed(futures, loop=client.loop):
            i = futures[fut]
            span = None
            try:
                files, span = fut.result()
            except Exception as e:
                # The run's own failure on its worker, bad input there included (a controller
                # the worker cannot import), or the scheduler's: its row, not the batch's end.
                doc = error_doc(_remote_reason(e, fut.status))
            else:
                try:
                    doc = store_files(out / jobs[i].name, files)
                except (OutputError, InputError):
                    raise  # this machine's folder cannot take the files: nor the next run's
                except Exception as e:  # what the worker sent is not a whole run
                    doc = error_doc(e)
            if doc["status"] == "interrupted":
                # A worker shut down mid-run, not a Ctrl-C here: go on; a re-run redoes it.
                doc = error_doc("RuntimeError: interrupted on its worker")
            fut.release()  # the files can be large; do not keep them on the cluster
            yield i, doc, span
    except BaseException:
        client.cancel(list(futures))
        raise


def _remote_reason(e: BaseException, status: str) -> str:
    """A failed Dask task's one-line reason, by the future's `status`: "error" is the task's own
    failure on its worker (or the scheduler's KilledWorker, said as a loss), "cancelled" the
    scheduler's or the connection's, anything else this process's."""
    n = getattr(e, "allowed_failures", None)
    if type(e).__name__ == "KilledWorker" and n is not None:
        return (f"lost: its Dask worker died each of the {int(n) + 1} times it ran "
                "(distributed.scheduler.allowed-failures)")
    if status == "cancelled":
        return f"cancelled on the cluster ({type(e).__name__}: {e})"
    where = " on its Dask worker" if status == "error" else ""
    return f"{type(e).__name__}{where}: {e}"


Report = Callable[[int, int, str, "dict[str, Any] | None"], None]


def execute(jobs: Sequence[Job], out: str | Path, backend: Backend, *, rerun: bool = True,
            report: Report | None = None, stats: Stats | None = None, who: str = "wmr-mj"
            ) -> list[dict[str, Any]]:
    """Run every job into out/<name>/, skipping complete ones; return one document per job, in
    the order of `jobs` (metrics.json's document, or an "error" one).

    `report(done, total, what, doc)` hears each step: a note (doc None: "N already complete",
    "redoing NAME (why)") and each finished run; a failed run's reason goes to stderr as
    `WHO: NAME: REASON`. `out` is held for the whole batch
    (outputs/folder.py). A run that ends "interrupted" in this machine's processes (Ctrl-C or
    SIGTERM reached its loop) stops the batch with KeyboardInterrupt.
    """
    from wmr_mj.outputs.folder import FolderLock

    with FolderLock(out):
        return _execute(jobs, Path(out), backend, rerun, report, stats or Stats(), who)


def _execute(jobs: Sequence[Job], out: Path, backend: Backend, rerun: bool,
             report: Report | None, stats: Stats, who: str) -> list[dict[str, Any]]:
    from wmr_mj.outputs.completeness import check_run

    t0 = time.perf_counter()
    stats.started_at = time.time()
    docs: list[dict[str, Any] | None] = [None] * len(jobs)
    todo: list[int] = []
    redo: list[str] = []
    for i, job in enumerate(jobs):
        # The one resume rule: the completeness check, for the files this batch writes.
        doc, problem = check_run(out / job.name, job.scenario, rerun=rerun)
        if doc is not None:
            docs[i] = doc
        else:
            todo.append(i)
            if (out / job.name / "metrics.json").exists():
                redo.append(f"{job.name} ({problem})")
    done = len(jobs) - len(todo)
    stats.resumed = done
    if report:
        report(done, len(jobs), f"{done} already complete", None)
        for what in redo:
            report(done, len(jobs), f"redoing {what}", None)
    # Longest first (LPT): a long run submitted last would leave the other workers idle at the
    # end, which costs more with every core. Stable: equal costs keep the batch's order.
    todo.sort(key=lambda i: -jobs[i].cost)
    if report is not None and hasattr(report, "plan"):
        report.plan([jobs[i].name for i in todo])
    if isinstance(backend, Dask):
        results = _dask(jobs, todo, out, rerun, backend.client)
    elif isinstance(backend, Pool) and backend.jobs > 1 and len(todo) > 1:
        results = _pool(jobs, todo, out, rerun, backend.jobs)
    else:
        results = _serial(jobs, todo, out, rerun)
    try:
        for i, doc, span in results:
            docs[i] = doc
            done += 1
            stats.ran += 1
            stats.failed += doc["status"] == "error"
            if span is not None:
                stats.spans.append((jobs[i].name, *span))
            if doc["status"] == "error":
                print(f"{who}: {jobs[i].name}: {doc['reason']}", file=sys.stderr, flush=True)
            if report:
                report(done, len(jobs), jobs[i].name, doc)
            if doc["status"] == "interrupted" or interrupt.asked():
                # The loop turned Ctrl-C or SIGTERM into this status, or the signal came while
                # no loop ran and its KeyboardInterrupt was lost: stop the batch.
                raise KeyboardInterrupt
    finally:
        with contextlib.suppress(Exception):
            results.close()
        stats.wall_s = time.perf_counter() - t0
    return [d for d in docs if d is not None]


def default_jobs() -> int:
    """Local worker processes by default: the cores this process may use."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))


def worker_info() -> tuple[str, str | None]:
    """On a worker: the wmr_mj version and git commit it would run."""
    from wmr_mj.runner import provenance

    prov = provenance(0)
    return prov["wmr_mj"], prov["git_commit"]


def check_workers(client: Any, address: str) -> list[str]:
    """Warnings about the cluster's workers; InputError if one cannot import the project."""
    try:
        info = client.run(worker_info)
    except Exception as e:  # whatever a worker without the project raises while unpickling
        raise InputError("--scheduler", address,
                         f"workers that can import wmr_mj: install the project on every worker "
                         f"machine ({type(e).__name__}: {e})") from None
    if not info:
        return ["no workers are connected yet; the runs wait for them"]
    mine = worker_info()
    other = sorted(w for w, v in info.items() if tuple(v) != mine)
    if other:
        # Not fatal (a clean checkout of the same commit gives the same rows), but the rows say
        # which code made them only through each run's metrics.json provenance.
        return [f"{len(other)} worker(s) run another wmr_mj version or commit than this machine "
                f"({mine[0]} {mine[1]}): {', '.join(other[:3])}"]
    return []


def open_backend(scheduler: str | None, timeout: float, jobs: int) -> tuple[Backend, str]:
    """The backend a command asked for, and how to name it: a Dask scheduler's workers (checked
    to answer and to import the project, within `timeout` s; InputError otherwise), else a
    local pool of `jobs` workers. Close it with `close_backend`."""
    if scheduler is None:  # not "": an unset $ADDRESS must not quietly run here
        return (Pool(jobs) if jobs > 1 else Serial()), f"{jobs} local worker(s)"
    from wmr_mj.dask_cluster import close, connect

    client = connect(scheduler, timeout)
    try:
        for w in check_workers(client, scheduler):
            print(f"wmr-mj: warning: {w}", file=sys.stderr)
    except BaseException:
        close(client)
        raise
    return Dask(client, scheduler), f"Dask scheduler {scheduler}"


def close_backend(backend: Backend) -> None:
    """Let a Dask client go (the cluster stays); nothing for the local backends."""
    if isinstance(backend, Dask):
        from wmr_mj.dask_cluster import close

        close(backend.client)
