"""The local process pool of `paper` and `sweep`, whose workers end when their parent does.

A pool worker blocks on its task queue, which nothing closes when the parent is killed (SIGKILL,
the OOM killer, a closed terminal): without help it would wait, and hold the multiprocessing
resource tracker's pipe open, for ever. Each worker therefore watches its parent from the start:
on Linux the kernel signals it (prctl PR_SET_PDEATHSIG; strictly, when the parent's thread that
started it ends: the pools are started from the thread that waits for them), elsewhere a daemon
thread notices that its parent process changed. The resource tracker ends by itself once no
process holds its pipe.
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


def _init_worker(parent_pid: int, registrations: list) -> None:
    """Pool initializer: end with the parent, and know the names registered in it."""
    die_with_parent(parent_pid)
    from wmr_mj.build import keep_references
    from wmr_mj.registry import replay

    UNLOADED.update(replay(registrations))
    keep_references()  # a worker runs each path many times


def spawn_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of `workers` fresh interpreters (spawn) that end with this process. The names
    registered in this process (wmr_mj.register_controller, ...) are registered in each worker
    too, where their factories can be pickled (a module-level function or class); the workers
    find the entry-point names themselves."""
    from wmr_mj.registry import in_process_registrations

    # spawn: a clean interpreter per worker (MuJoCo and rerun hold threads and GL state)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                  initializer=_init_worker,
                                  initargs=(os.getpid(), in_process_registrations()))
