"""The local process pool of `paper` and `sweep`, whose workers end when their parent does.

A pool worker blocks on its task queue, which nothing closes when the parent is killed (SIGKILL,
the OOM killer, a closed terminal): without help it would wait, and hold the multiprocessing
resource tracker's pipe open (a spawned pool's), for ever. Each worker therefore watches its
parent from the start: on Linux the kernel signals it (prctl PR_SET_PDEATHSIG; strictly, when
the parent's thread that started it ends: the pools are started from the thread that waits for
them), elsewhere a daemon thread notices that its parent process changed. The resource tracker
ends by itself once no process holds its pipe.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

_PR_SET_PDEATHSIG = 1
# How often the portable watcher looks at its parent, s: a dead parent is noticed within this.
POLL_S = 0.5


def _pdeathsig(sig: int) -> bool:
    """Ask Linux to send `sig` to this process when its parent ends; False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)  # the C library is already in the process
        return libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    def watch() -> None:
        while os.getppid() == parent_pid:
            threading.Event().wait(POLL_S)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="wmr-mj-parent-watch", daemon=True).start()


def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this worker (SIGTERM) as soon as `parent_pid` is no longer its parent.

    The kernel's parent-death signal where it exists, else a thread polling os.getppid().
    """
    if not _pdeathsig(signal.SIGTERM):
        _watch_parent(parent_pid)
    # The parent may have died before the line above ran: then nothing would signal any more.
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)


# In a pool worker: the parent's registrations that did not load here, {(kind, name): why}
# (registry.replay), for the runs that use them to say so (engine._run_here).
UNLOADED: dict[tuple[str, str], str] = {}


def start_method() -> str:
    """How the pool's workers start: "fork" where this process can be copied safely, else
    "spawn" (a fresh interpreter).

    A forked worker begins with what this process has already imported and built (the
    modules, the registries, the reference tables), which a spawned one imports again before
    its first run: with as many workers as cores, that start is on every core at once, and is
    the pool's largest cost beyond its runs (bench/results.json, parallel.breakdown).

    fork only on Linux (elsewhere it is unsafe or missing), only from the main thread while it
    is this process's one Python thread (another may hold a lock at the fork, which would stay
    held in the child for ever: a notebook's kernel, a Dask client), and only before this
    process has made a rerun recording (rerun then prints an error line in each forked child
    that records; its own fork handler resets the rest). The native threads of numpy's BLAS
    are reset by theirs; the workers never render, so they never touch a GL context this
    process may hold.
    The engine keeps one method for every pool of a batch (the pools it starts again after a
    worker died run beside the others' threads, which never hold what a child uses).
    """
    recording = sys.modules.get("wmr_mj.outputs.recording")
    if (sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()
            and threading.active_count() == 1
            # a thread that threading does not count (started by C code): signals and forks
            # belong to the main one
            and threading.current_thread() is threading.main_thread()
            and not getattr(recording, "RECORDED", False)):
        return "fork"
    return "spawn"


_STOPS = (signal.SIGINT, signal.SIGTERM)
# (pid, signal) of the stops that came while a pool forked (held_while_forking): a child
# inherits the parent's entries, and acts on its own only.
_caught: list[tuple[int, int]] = []


def _catch(signum: int, frame: Any) -> None:
    _caught.append((os.getpid(), signum))


@contextlib.contextmanager
def held_while_forking(method: str) -> Iterator[None]:
    """SIGINT and SIGTERM held back while a pool forks its workers (at its first submit), then
    raised again here. Raised at once, a stop could be lost in Python's fork hooks (printed as
    "Exception ignored"), and a child could meet it before it has dropped this process's
    handlers (_init_worker). A handler, not a signal mask: a mask is the calling thread's, and
    the process has native threads (numpy's BLAS) that would take the signal instead."""
    if method != "fork" or threading.current_thread() is not threading.main_thread():
        yield  # nothing forks, or signals are not this thread's to handle
        return
    before = {s: signal.getsignal(s) for s in _STOPS}
    caught = [s for s, h in before.items() if h is not None and h is not signal.SIG_IGN]
    for s in caught:
        signal.signal(s, _catch)
    try:
        yield
    finally:
        for s in caught:
            signal.signal(s, before[s])
        came = [sig for pid, sig in _caught if pid == os.getpid()]
        _caught.clear()
        for sig in dict.fromkeys(came):
            signal.raise_signal(sig)  # as it would have acted: KeyboardInterrupt, or the end


def _init_worker(parent_pid: int, registrations: list, forked: bool) -> None:
    """Pool initializer: end with the parent, and know the names registered in it."""
    # Until the worker is ready, a stop is only noted (a forked worker has _catch already,
    # from held_while_forking): Ctrl-C reaches every process of the command, and would print a
    # traceback of whatever the worker was importing.
    if not forked:
        for s in _STOPS:
            if signal.getsignal(s) not in (None, signal.SIG_IGN):
                signal.signal(s, _catch)
    die_with_parent(parent_pid)
    from wmr_mj.build import keep_references
    from wmr_mj.registry import replay

    # Spawned: every registration of the parent's; forked: those no process can have (the rest
    # is inherited), so that their runs say why in either.
    UNLOADED.update(replay(registrations))
    keep_references()  # a worker runs each path many times
    # SIGTERM as Python leaves it (the end; ignored where it was), not the command's
    # (wmr_mj/interrupt.py). SIGINT ignored: Ctrl-C reaches every process of the command, and
    # the command, which stops its workers itself, is the one to answer it; a worker waiting
    # for its next run would print a traceback.
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A stop that came meanwhile ends the worker now, without a traceback: the command is
    # stopping too, or this worker was stopped before it began.
    for pid, sig in _caught:
        if pid == os.getpid():
            os._exit(128 + sig)


def start_pool(workers: int, method: str | None = None) -> cf.ProcessPoolExecutor:
    """A pool of `workers` processes that end with this process, started by `method` (default
    start_method(): forked where safe, else spawned); submit its first task inside
    held_while_forking(method). The names registered in this process
    (wmr_mj.register_controller, ...) are known in each worker too: inherited by a forked one,
    registered again in a spawned one; either way, a name whose factory no other process can
    have makes its runs fail with the reason (registry.in_process_registrations).
    The workers find the entry-point names themselves."""
    from wmr_mj.registry import in_process_registrations, unportable

    method = method or start_method()
    forked = method == "fork"
    regs = in_process_registrations()
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method),
                                  initializer=_init_worker,
                                  initargs=(os.getpid(), unportable(regs) if forked else regs,
                                            forked))
