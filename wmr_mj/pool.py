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
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading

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

    fork only on Linux (elsewhere it is unsafe or missing) and only while the main thread is
    this process's one Python thread: another thread may hold a lock at the fork, which would
    stay held in the child for ever (a notebook's kernel, a Dask client, a pool already
    running: those spawn). The native threads of numpy's BLAS and of rerun are restarted in
    the child by their own fork handlers; the workers never render, so they never touch a GL
    context this process may hold.
    """
    if (sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()
            and threading.active_count() == 1):
        return "fork"
    return "spawn"


def _init_worker(parent_pid: int, registrations: list, forked: bool) -> None:
    """Pool initializer: end with the parent, and know the names registered in it."""
    if forked:
        # A spawned worker starts with Python's own handlers; the command's turn SIGTERM into
        # a KeyboardInterrupt, and the worker must simply end (die_with_parent).
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    die_with_parent(parent_pid)
    from wmr_mj.build import keep_references
    from wmr_mj.registry import replay

    UNLOADED.update(replay(registrations))  # a forked worker has the parent's: none to replay
    keep_references()  # a worker runs each path many times


def start_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of `workers` processes that end with this process (start_method: forked where
    safe, else spawned). The names registered in this process (wmr_mj.register_controller,
    ...) are known in each worker too: inherited by a forked one, registered again in a
    spawned one where their factories can be pickled (a module-level function or class); the
    workers find the entry-point names themselves."""
    from wmr_mj.registry import in_process_registrations

    method = start_method()
    forked = method == "fork"
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method),
                                  initializer=_init_worker,
                                  initargs=(os.getpid(),
                                            [] if forked else in_process_registrations(),
                                            forked))
