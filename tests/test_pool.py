"""The local pool's workers (wmr_mj/pool.py): forked from the command where that is safe, else
spawned; a forked worker keeps none of the command's signal handlers or folder locks."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

import wmr_mj
from wmr_mj import interrupt
from wmr_mj.batch import run_batch
from wmr_mj.outputs import folder
from wmr_mj.pool import _init_worker, held_while_forking, start_method, start_pool
from wmr_mj.registry import CONTROLLERS
from wmr_mj.scenario import resolve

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


def test_a_process_that_made_a_recording_spawns_its_workers(monkeypatch):
    # rerun prints an error line in a forked child that records once its parent has.
    monkeypatch.setattr("wmr_mj.outputs.recording.RECORDED", True)
    assert start_method() == "spawn"


def test_a_factory_that_does_not_pickle_is_an_error_row_forked_or_spawned(tmp_path,
                                                                          start_method):
    # A forked worker could run it (it inherits the closure), a spawned one cannot: both say
    # so in its row, and the other run goes on, whichever the pool is.
    from wmr_mj.controllers.tracking import PD

    def make(*, params, dt):
        return PD(params=params, dt=dt)

    wmr_mj.register_controller("closure-pd", make)
    try:
        runs = [resolve(overrides={"plant": "analytic", "duration": 0.2, "controller.name": n,
                                   "disturbance.name": "none"}) for n in ("closure-pd", "pd")]
        here = run_batch(runs, tmp_path / "here", jobs=1)
        rows = run_batch(runs, tmp_path / "out", jobs=2)
    finally:
        CONTROLLERS.unregister("closure-pd")
    assert [r["status"] for r in here] == ["ok", "ok"]  # it runs, in this process
    assert [r["status"] for r in rows] == ["error", "ok"]
    assert "controller.name 'closure-pd'" in rows[0]["reason"]
    assert "does not pickle" in rows[0]["reason"] and "jobs = 1" in rows[0]["reason"]


@linux
def test_a_stop_while_forking_comes_after_it_and_ends_a_child_quietly():
    # Ctrl-C reaches the command and its new worker alike: the command raises it once the
    # fork is over (not inside Python's fork hooks, where it would be lost); the worker, hit
    # before it was ready, ends with the signal's status and no traceback.
    pid, held = 0, False
    with interrupt.handling(), pytest.raises(KeyboardInterrupt):
        with held_while_forking("fork"):
            pid = os.fork()
            if pid == 0:  # the worker
                code = 99
                try:
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.05)  # where the handler runs
                    _init_worker(os.getppid(), [], True)
                    code = 0
                finally:
                    os._exit(code)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # where the handler runs: held, no KeyboardInterrupt yet
            held = True
    assert held
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 128 + signal.SIGINT


def _worker_state(_: int) -> tuple[bool, bool, int, int]:
    return (signal.getsignal(signal.SIGTERM) is signal.SIG_DFL,
            signal.getsignal(signal.SIGINT) is signal.SIG_IGN,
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
            # SIGTERM's own action, Ctrl-C left to the command, no hold of the command's, and
            # the command as its parent.
            assert state == (True, True, 0, os.getpid())
            folder.release_all()
            # The worker, still alive, does not keep the folder from the next command.
            assert _holder(str(held)) == 0
        finally:
            folder.release_all()
            pool.shutdown()
