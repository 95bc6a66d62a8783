import os

# Offscreen rendering on a machine with no display (the CI machine): EGL through Mesa.
os.environ.setdefault("MUJOCO_GL", "egl")


import contextlib  # noqa: E402
import io  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

import pytest  # noqa: E402


def run_cli_in_process(args, cwd=None) -> subprocess.CompletedProcess:
    """`wmr-mj ARGS` run by wmr_mj.cli.main in this process, its exit status and output captured
    as a subprocess's would be. Starting an interpreter and importing MuJoCo costs more than most
    refusals take; tests about the process itself (signals, a real exit status, a fresh install)
    start one instead."""
    from wmr_mj.cli import main

    out, err = io.StringIO(), io.StringIO()
    sigterm = signal.getsignal(signal.SIGTERM)
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as e:  # argparse's refusals and --help
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        os.chdir(old)
        signal.signal(signal.SIGTERM, sigterm)
    return subprocess.CompletedProcess(["wmr-mj", *map(str, args)], code, out.getvalue(),
                                       err.getvalue())


@pytest.fixture
def cli_in_process():
    return run_cli_in_process


def kill_a_busy_dask_worker(client, killed: list) -> None:
    """SIGKILL one Dask worker with a task in flight, once: its pid goes into `killed` (its
    nanny starts a fresh worker)."""
    import os
    import signal

    if killed:
        return
    busy = [w for w, keys in client.processing().items() if keys]
    if busy:
        pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)


@pytest.fixture(params=["fork", "spawn"])
def start_method(request, monkeypatch):
    """The local pool's workers forked, then spawned (wmr_mj.pool.start_method chooses by
    platform and threads; a test of both paths names the one it runs)."""
    if request.param == "fork" and not sys.platform.startswith("linux"):
        pytest.skip("fork: Linux only")
    monkeypatch.setattr("wmr_mj.pool.start_method", lambda: request.param)
    return request.param
