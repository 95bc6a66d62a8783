"""The local pool's workers (wmr_mj/pool.py): forked from the command where that is safe, else
spawned; a forked worker keeps none of the command's signal handlers or folder locks."""

import os
import signal
import subprocess
import sys
import threading

import pytest

from wmr_mj import interrupt
from wmr_mj.outputs import folder
from wmr_mj.pool import start_method, start_pool

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux only")


@linux
def test_a_fresh_command_forks_its_workers():
    # A fresh process, as the command is when its batch starts: numpy's and the project's own
    # imports done, no thread of Python's besides the main one.
    code = "import wmr_mj.cli, wmr_mj.batch\nfrom wmr_mj.pool import start_method\n" \
           "print(start_method())\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["fork"]


def test_a_process_with_another_thread_spawns_its_workers():
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    try:
        assert start_method() == "spawn"
    finally:
        stop.set()
        t.join()


def _worker_state(_: int) -> tuple[bool, bool, int, int]:
    return (signal.getsignal(signal.SIGTERM) is signal.SIG_DFL,
            signal.getsignal(signal.SIGINT) is signal.default_int_handler,
            len(folder._held), os.getppid())


def _holder(path: str) -> int:
    """Exit status of another process taking the folder: 0 if it could."""
    code = ("import sys\nfrom wmr_mj.outputs.folder import FolderLock\nfrom wmr_mj.errors "
            "import InputError\ntry:\n    FolderLock(sys.argv[1]).acquire()\nexcept InputError:"
            "\n    sys.exit(3)\n")
    return subprocess.run([sys.executable, "-c", code, path]).returncode


@linux
def test_a_forked_worker_drops_the_commands_handlers_and_folder_locks(tmp_path, monkeypatch):
    monkeypatch.setattr("wmr_mj.pool.start_method", lambda: "fork")
    held = tmp_path / "out"
    with interrupt.handling():  # as the command runs its batch: SIGTERM -> KeyboardInterrupt
        folder.hold(held)
        pool = start_pool(1)
        try:
            assert _holder(str(held)) == 3  # the command's hold
            state = pool.submit(_worker_state, 0).result(timeout=60)
            # Python's own handlers, no hold of the command's, and the command as its parent.
            assert state == (True, True, 0, os.getpid())
            folder.release_all()
            # The worker, still alive, does not keep the folder from the next command.
            assert _holder(str(held)) == 0
        finally:
            folder.release_all()
            pool.shutdown()
