"""Open a rerun recording: in the native viewer, or in rerun's web viewer served on loopback.

The rerun executable is started directly (not through the `rerun` Python wrapper, which leaves
its native child running when the wrapper is stopped), in a process group of its own, and that
whole group is ended when the command ends: Ctrl-C, SIGTERM or the viewer closing leave nothing
behind. The web viewer and its gRPC proxy listen on 127.0.0.1 only.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote

from wmr_mj.errors import InputError

HOST = "127.0.0.1"
DEFAULT_PORT = 9090  # rerun's own default port for its web viewer
# The line in which rerun names the web viewer's address and the gRPC proxy it reads from.
_HOSTING = re.compile(r"Hosting a web-viewer at (http://[^\s?]+).*?url=([^\s&]+)")
_START_TIMEOUT = 30.0  # seconds for rerun to load the file and answer
_STOP_GRACE = 3.0  # seconds between SIGTERM and SIGKILL for the viewer's process group


class ViewerError(RuntimeError):
    """The viewer could not be started; the message is one line."""


def rerun_executable() -> str:
    """The native rerun binary shipped by rerun-sdk (what the `rerun` wrapper would start)."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    try:
        import rerun_cli
    except ImportError:  # an install without the bundled binary: whatever `rerun` is on PATH
        return "rerun"
    folder = Path(rerun_cli.__file__).parent
    bundle = folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun"
    exe = bundle if bundle.exists() else folder / ("rerun.exe" if os.name == "nt" else "rerun")
    return str(exe) if exe.exists() else "rerun"


def has_display() -> bool:
    """False only where a native window certainly cannot open: Linux with no X or Wayland."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class NoDisplayError(InputError):
    """The native viewer was asked for where no window can open (exit 2, one line)."""

    def __init__(self, file: str) -> None:
        self.field, self.value, self.allowed = "replay", file, "--web"
        Exception.__init__(self, "replay: no display here (DISPLAY and WAYLAND_DISPLAY are "
                           f"unset); `wmr-mj replay --web {file}` serves it to a browser instead")


def require_display(file: str) -> None:
    if not has_display():
        raise NoDisplayError(file)


def _own_group() -> None:
    """In the child before exec: a process group of its own, and ended if we die abruptly."""
    os.setpgrp()
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


def _start(args: list[str], env: dict[str, str] | None = None,
           stderr: int | None = None) -> subprocess.Popen:
    kwargs: dict = {"stdin": subprocess.DEVNULL, "env": env, "stderr": stderr}
    if os.name == "posix":
        kwargs["preexec_fn"] = _own_group
    try:
        return subprocess.Popen([rerun_executable(), *args], **kwargs)
    except OSError as e:
        raise ViewerError(f"cannot start the rerun viewer ({e.strerror})") from None


def stop(proc: subprocess.Popen) -> None:
    """End the viewer and everything it started (its whole process group)."""
    def signal_group(sig: int) -> None:
        try:
            if os.name == "posix":
                os.killpg(proc.pid, sig)
            else:
                proc.send_signal(sig)
        except (ProcessLookupError, PermissionError):
            pass

    signal_group(signal.SIGTERM)
    try:
        proc.wait(timeout=_STOP_GRACE)
    except subprocess.TimeoutExpired:
        pass
    # The leader may be gone while a child it started (a browser it opened) still runs.
    if os.name == "posix":
        signal_group(signal.SIGKILL)
    proc.wait()


def open_native(path: Path) -> int:
    """The native viewer on `path`; returns its exit status when its window closes."""
    proc = _start([str(path)])
    try:
        return proc.wait()
    finally:
        stop(proc)


def web_url(viewer: str, proxy: str) -> str:
    """The viewer's page with the proxy's address, both spelled 127.0.0.1 (rerun writes
    `localhost`, which may resolve to ::1, where nothing listens)."""
    proxy = proxy.replace("localhost", HOST)
    return f"{viewer.rstrip('/').replace('localhost', HOST)}/?url={quote(proxy, safe='')}"


def serve_web(path: Path, port: int, on_url: Callable[[str], None]) -> int:
    """Serve `path` in rerun's web viewer on 127.0.0.1:`port` (0: any free port) until
    interrupted; `on_url` receives the page's address once it answers. Returns 0 when stopped
    by Ctrl-C or SIGTERM."""
    env = dict(os.environ)
    # rerun would open a browser itself: the page's address is printed instead, and no browser
    # becomes a child of the viewer (on a machine without a display it could only fail).
    env["BROWSER"] = "true"
    proc = _start(["--web-viewer", "--bind", HOST, "--web-viewer-port", str(port), "--port",
                   "0", "--hide-welcome-screen", str(path)], env=env, stderr=subprocess.PIPE)
    found: dict[str, str] = {}
    ready = threading.Event()
    tail: list[str] = []

    def read_stderr() -> None:  # drained to the end, so rerun never blocks on a full pipe
        assert proc.stderr is not None
        for raw in proc.stderr:
            line = re.sub(r"\x1b\[[0-9;]*m", "", raw.decode(errors="replace")).strip()
            if not ready.is_set():
                m = _HOSTING.search(line)
                if m:
                    from urllib.parse import unquote

                    found["url"] = web_url(m.group(1), unquote(m.group(2)))
                    ready.set()
                elif line:
                    tail[:] = [line]
        ready.set()  # the viewer ended before it answered

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + _START_TIMEOUT
        while not ready.wait(0.1):
            if time.monotonic() > deadline:
                raise ViewerError(f"the rerun web viewer did not answer within "
                                  f"{_START_TIMEOUT:g} s")
        if "url" not in found:
            proc.wait()
            last = tail[0] if tail else f"exit status {proc.returncode}"
            raise ViewerError(f"the rerun web viewer stopped: {last[-300:]}")
        on_url(found["url"])
        try:
            status = proc.wait()
        except KeyboardInterrupt:
            print("wmr-mj replay: stopped", file=sys.stderr)
            return 0
        raise ViewerError(f"the rerun web viewer stopped by itself (exit status {status})")
    finally:
        stop(proc)
