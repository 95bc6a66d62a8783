"""The worker processes of `paper` and `sweep` end within seconds when their parent is killed,
even by SIGKILL, which no handler sees; so does the multiprocessing resource tracker of a
spawned pool."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wmr_mj.pool import POLL_S

PY = [sys.executable, "-m", "wmr_mj.cli"]
GONE_WITHIN_S = 5.0


def _children(pid: int) -> dict[int, str]:
    """Every live descendant of `pid`: its command line by pid (psutil, else /proc)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            procs = psutil.Process(pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return {}
        out = {}
        for p in procs:
            try:
                out[p.pid] = " ".join(p.cmdline())
            except psutil.Error:
                pass
        return out
    parent_of: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parent_of[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, todo = {}, [pid]
    while todo:
        p = todo.pop()
        for c, pp in parent_of.items():
            if pp == p and c not in found:
                try:
                    found[c] = (Path(f"/proc/{c}/cmdline").read_bytes()
                                .replace(b"\0", b" ").decode(errors="replace"))
                except OSError:
                    continue
                todo.append(c)
    return found


def _alive(pid: int) -> bool:
    """Running, and not a zombie that nobody reaped (PID 1 in a container may not reap)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _is_worker(cmdline: str, parent: str) -> bool:
    """A pool worker: spawned (multiprocessing's spawn_main), or forked (the parent's own
    command line)."""
    return "spawn_main" in cmdline or cmdline.strip() == parent


def _wait_for_workers(proc: subprocess.Popen, n: int, timeout: float) -> dict[int, str]:
    deadline = time.monotonic() + timeout
    parent = " ".join(proc.args)
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        kids = _children(proc.pid)
        if sum(_is_worker(c, parent) for c in kids.values()) >= n:
            return kids
        time.sleep(0.2)
    raise AssertionError(f"no {n} workers within {timeout} s: {_children(proc.pid)}")


@pytest.fixture
def base(tmp_path):
    # Runs far longer than the test: MuJoCo, 2000 s of the paper's circle without disturbance.
    cfg = tmp_path / "base.toml"
    cfg.write_text('plant = "mujoco"\nduration = 2000.0\n[trajectory]\nname = "circle"\n'
                   'period = 360.0\n')
    return cfg


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("command", ["paper", "sweep"])
def test_sigkill_of_the_parent_ends_its_workers(tmp_path, base, command):
    out = tmp_path / "out"
    if command == "paper":
        args = ["paper", "--config", str(base), "--duration", "2000", "--trajectories", "circle",
                "--controllers", "pd,afc", "--disturbances", "none", "--plants", "mujoco"]
    else:
        args = ["sweep", "--config", str(base), "--param", "controller.name=pd,afc"]
    proc = subprocess.Popen([*PY, *args, "--jobs", "2", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: dict[int, str] = {}
    try:
        kids = _wait_for_workers(proc, 2, timeout=120)
        if any("spawn_main" in c for c in kids.values()):  # a spawned pool has a tracker
            assert any("resource_tracker" in c for c in kids.values()), kids
        time.sleep(1.0)  # the workers past their start, into their runs
        kids.update(_children(proc.pid))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + GONE_WITHIN_S
        while any(_alive(p) for p in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = {p: c for p, c in kids.items() if _alive(p)}
        assert not left, f"still running {GONE_WITHIN_S} s after SIGKILL of {command}: {left}"
    finally:
        for p in [proc.pid, *kids]:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
        proc.wait(timeout=10)


def test_the_portable_watcher_ends_a_process_whose_parent_dies(tmp_path):
    # Where prctl is missing: a thread in the worker notices the new parent. A middle process
    # starts a grandchild with only the watcher on, and is SIGKILLed; the grandchild must follow.
    pid_file = tmp_path / "pid"
    (tmp_path / "grandchild.py").write_text(
        "import os, time\nfrom wmr_mj.pool import _watch_parent\n_watch_parent(os.getppid())\n"
        f"open({str(pid_file)!r}, 'w').write(str(os.getpid()))\ntime.sleep(120)\n")
    (tmp_path / "middle.py").write_text(
        "import subprocess, sys, time\n"
        f"subprocess.Popen([sys.executable, {str(tmp_path / 'grandchild.py')!r}])\n"
        "time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, str(tmp_path / "middle.py")])
    gpid = 0
    try:
        deadline = time.monotonic() + 60
        while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
            time.sleep(0.1)
        gpid = int(pid_file.read_text())
        assert _alive(gpid)
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + POLL_S + GONE_WITHIN_S
        while _alive(gpid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(gpid)
    finally:
        proc.kill()
        proc.wait(timeout=10)
        if gpid and _alive(gpid):
            os.kill(gpid, signal.SIGKILL)
