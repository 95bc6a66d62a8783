"""`sweep --scheduler ADDRESS` where no working Dask scheduler is: every way ends within its timeout
(default 10 s, so well within 30 s of the command's start) with exit 2 and one line on stderr,
and no traceback at exit.

All on 127.0.0.1: a refused port, a bad scheme, an HTTP server, a server that answers at once with
an HTTP error, a listener that accepts and never answers, and a real scheduler with no worker.
The six commands run at once (each spends its time waiting, not computing); the silent listener is
tried with the default timeout, the refused port with a long one (it must not wait for it), the
others with a short one. The bad scheme fails as soon as the command has started (imports, the
grid checked), so its time is the start-up on this machine, which a loaded machine stretches:
each other case must end within its timeout (plus a margin) after that.
"""

import http.server
import socket
import subprocess
import sys
import threading
import time

import pytest

distributed = pytest.importorskip("distributed")

MARGIN_S = 10.0


@pytest.fixture
def base(tmp_path):
    cfg = tmp_path / "base.toml"
    cfg.write_text('plant = "analytic"\nduration = 0.1\n')
    return cfg


def _tcp_server(serve):
    """A TCP server on 127.0.0.1 whose accepted connections go to `serve(conn)`, in a thread;
    its address, and everything stopped and closed after."""
    srv = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conn = srv.accept()[0]
            except TimeoutError:
                continue
            except OSError:
                return
            held.append(conn)
            serve(conn)

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    stop.set()
    th.join(timeout=5)
    for c in held:
        c.close()
    srv.close()


@pytest.fixture
def silent_listener():
    """A TCP socket that accepts connections and never writes a byte."""
    yield from _tcp_server(lambda conn: None)


@pytest.fixture
def http_server():
    """A real HTTP server: it answers the Dask handshake with an HTTP error page."""

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    yield f"tcp://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()
    srv.server_close()


@pytest.fixture
def blunt_server():
    """A TCP server that answers whatever it is sent with an HTTP error at once, and hangs up."""

    def answer(conn: socket.socket) -> None:
        with conn:
            conn.settimeout(2.0)
            try:
                conn.recv(100)
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n")
            except OSError:
                pass

    yield from _tcp_server(answer)


@pytest.fixture
def refused_address():
    # A port that was just free: nothing listens there.
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"tcp://127.0.0.1:{port}"


@pytest.fixture
def idle_scheduler():
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None) as c:
        yield c.scheduler_address


def test_every_unreachable_scheduler_is_one_line_and_exit_2(
        tmp_path, base, silent_listener, http_server, blunt_server, refused_address,
        idle_scheduler):
    from wmr_mj.dask_cluster import DEFAULT_TIMEOUT

    short = ["--scheduler-timeout", "3"]
    cases = {  # name: (address, extra flags, what the line must say, the wait it may take)
        "bad scheme": ("foo://127.0.0.1:1", [], "unknown address scheme 'foo'", 0),
        # Known at once, not after the timeout.
        "refused": (refused_address, ["--scheduler-timeout", "30"], "Connection refused", 0),
        "http": (http_server, short, "nothing answered as Dask within 3 s", 3),
        "not dask": (blunt_server, short, "something answered, but not as Dask", 0),
        "silent": (silent_listener, [], f"nothing answered as Dask within {DEFAULT_TIMEOUT:g} s",
                   DEFAULT_TIMEOUT),
        "no workers": (idle_scheduler, short, "no worker; none joined within 3 s", 3),
    }
    procs = {}
    for name, (address, extra, _, _) in cases.items():
        out = tmp_path / name.replace(" ", "-")
        cmd = [sys.executable, "-m", "wmr_mj.cli", "sweep", "--config", str(base),
               "--param", "seed=1,2", "--out", str(out), "--scheduler", address, *extra]
        procs[name] = (time.monotonic(), out, subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    start_up = None
    for name, (t0, out, p) in procs.items():
        try:
            stdout, stderr = p.communicate(timeout=120)
        finally:
            p.kill()
        elapsed = time.monotonic() - t0
        start_up = elapsed if start_up is None else start_up
        lines = stderr.strip().splitlines()
        assert p.returncode == 2, (name, stderr)
        assert "Traceback" not in stderr and len(lines) == 1, (name, stderr)
        assert "--scheduler" in lines[0] and cases[name][2] in lines[0], (name, lines[0])
        assert stdout == "", (name, stdout)
        assert elapsed - start_up < cases[name][3] + MARGIN_S, (name, elapsed, start_up)
        assert not out.exists(), name  # no run folder, no sweep.csv


def test_a_worker_address_is_not_a_scheduler():
    # A Dask worker's port answers the handshake too: the probe tells it from a scheduler.
    from wmr_mj.dask_cluster import probe
    from wmr_mj.errors import InputError

    with distributed.LocalCluster(n_workers=1, processes=False, protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as c:
        assert probe(c.scheduler_address, 5)["n_workers"] == 1
        worker = next(iter(c.workers.values()))
        with pytest.raises(InputError, match="answered as a Dask Worker, not a scheduler"):
            probe(worker.address, 5)


def test_a_failed_run_is_one_line_whatever_its_message():
    # Dask's message for runs lost with their scheduler spans two lines.
    from wmr_mj.sweep import _error_doc

    doc = _error_doc(RuntimeError("cancelled: scheduler-connection-lost.\nClient lost it."))
    assert doc["reason"] == "RuntimeError: cancelled: scheduler-connection-lost. Client lost it."
