"""Reaching a Dask scheduler for `wmr-mj sweep|paper --scheduler ADDRESS`, within a bounded time.

`Client(address, timeout=T)` bounds only the TCP connect: a listener that accepts and never
answers, or a service that is not Dask, can keep the Dask handshake waiting for minutes, and a
Client that failed half-way prints a traceback when it is collected at exit. So before any Client
exists, one bounded exchange (the handshake and the scheduler's `identity`) checks that a Dask
scheduler answers at the address; then the Client is made and a first worker awaited, all within
one bound (`--scheduler-timeout`). Every failure is an InputError naming the address.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections.abc import Iterator
from typing import Any

from wmr_mj.errors import InputError

DEFAULT_TIMEOUT = 10.0
_ALLOWED = "the address of a running Dask scheduler, e.g. tcp://HOST:8786"


def _refuse(address: str, why: str) -> InputError:
    return InputError("--scheduler", address, f"{_ALLOWED} ({why})")


async def _identity(address: str, timeout: float) -> Any:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def _os_reason(e: OSError) -> str:
    """Dask's connect error and the OS's reason at the root of its chain (`Connection refused`)."""
    root: BaseException = e
    for _ in range(20):
        nxt = root.__cause__ or root.__context__
        if nxt is None:
            break
        root = nxt
    why = getattr(root, "strerror", None)
    return f"{e}: {why}" if root is not e and why else str(e)


def _tcp_reachable(address: str, timeout: float) -> None:
    """For an address over TCP (tcp, tls, ws, wss), one plain TCP connect: a refused port or an
    unknown host is known at once, where Dask's connect would retry it until its timeout.
    OSError if not."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port
    from distributed.comm.registry import get_backend

    scheme, location = parse_address(address)
    get_backend(scheme)  # ValueError: unknown address scheme
    if scheme not in ("tcp", "tls", "ws", "wss"):
        return
    host, port = parse_host_port(location)
    if not 0 < int(port) < 65536:
        raise ValueError(f"port {port} out of range 1-65535")
    with socket.create_connection((host, port), timeout=timeout):
        pass


def probe(address: str, timeout: float = DEFAULT_TIMEOUT) -> dict[str, Any]:
    """The scheduler's identity (`type`, `n_workers`, ...), or InputError within `timeout` s."""
    deadline = time.monotonic() + timeout
    try:
        _tcp_reachable(address, timeout)
    except TimeoutError:
        raise _refuse(address, f"nothing answered within {timeout:g} s") from None
    except OSError as e:
        raise _refuse(address, _os_reason(e)) from None
    except Exception as e:  # a bad scheme or address
        raise _refuse(address, f"{type(e).__name__}: {e}") from None
    try:
        # What is left of the timeout, and a little beyond connect's own, so that a refused
        # connection says so.
        left = max(deadline - time.monotonic(), 0.1)
        info = asyncio.run(asyncio.wait_for(_identity(address, left), left + 0.5))
    except TimeoutError:
        raise _refuse(address, f"nothing answered as Dask within {timeout:g} s") from None
    except OSError as e:
        raise _refuse(address, _os_reason(e)) from None
    except Exception as e:
        # The address was good and something listens there: its reply is not Dask's (an HTTP
        # server's error page read as a frame length gives a MemoryError, for one).
        raise _refuse(address, f"something answered, but not as Dask: {type(e).__name__} "
                               "reading its reply") from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        kind = info.get("type") if isinstance(info, dict) else type(info).__name__
        raise _refuse(address, f"it answered as a Dask {kind}, not a scheduler")
    return info


def close(client: Any, timeout: float = 2.0) -> None:
    """Close a Client without waiting long or raising (the cluster may be gone)."""
    # Closing cancels the reconnection to a scheduler that went away, which Dask logs as an
    # error with its traceback; the sweep has already said what failed, row by row.
    logging.disable(logging.ERROR)
    try:
        with contextlib.suppress(Exception):
            client.close(timeout=timeout)
    finally:
        logging.disable(logging.NOTSET)


def _await_worker(address: str, info: dict[str, Any], deadline: float, timeout: float
                  ) -> None:
    """Ask the scheduler again until it has a worker; InputError at the deadline."""
    while int(info.get("n_workers") or 0) == 0:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _refuse(address, f"the scheduler has no worker; none joined within "
                                   f"{timeout:g} s")
        time.sleep(min(0.25, left))
        info = probe(address, max(deadline - time.monotonic(), 0.5))


def connect(address: str, timeout: float = DEFAULT_TIMEOUT) -> Any:
    """A dask.distributed Client on a scheduler that answers and has a worker, or InputError.

    Waits up to `timeout` s in all for the scheduler's answer and a first worker: with no worker
    the runs would wait for ever.
    """
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler", address,
                         "an address, with dask[distributed] installed (pip install -e '.[dask]')"
                         ) from None
    deadline = time.monotonic() + timeout
    _await_worker(address, probe(address, timeout), deadline, timeout)
    # Made in two steps so that a Client whose start fails is still ours to close now. Its
    # timeout is also how long it tries to reconnect to a scheduler that drops out mid-sweep.
    client = Client.__new__(Client)
    try:
        client.__init__(address, timeout=timeout, set_as_default=False)
    except Exception as e:
        close(client)
        raise _refuse(address, f"{type(e).__name__}: {e}") from None
    return client


@contextlib.contextmanager
def local_cluster(workers: int, timeout: float = 60.0) -> Iterator[str]:
    """A Dask scheduler and `workers` single-threaded workers on 127.0.0.1, started with `dask
    scheduler` / `dask worker` as docs/scale.md starts them, each worker up; the scheduler's
    address. Stopped on leaving (the tests' and bench's cluster)."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    exe = str(Path(sys.executable).with_name("dask"))
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    with tempfile.TemporaryDirectory(prefix="wmr-dask-") as tmp:
        sf = Path(tmp) / "scheduler.json"
        procs = [subprocess.Popen([exe, "scheduler", "--host", "127.0.0.1", "--port", "0",
                                   "--no-dashboard", "--scheduler-file", str(sf)], **quiet)]
        try:
            t0 = time.monotonic()
            address = None
            while address is None:  # its file appears, and is written, in more than one step
                try:
                    address = json.loads(sf.read_text())["address"]
                except (OSError, ValueError, KeyError):
                    if time.monotonic() - t0 > timeout or procs[0].poll() is not None:
                        raise RuntimeError("the local Dask scheduler did not start") from None
                    time.sleep(0.1)
            procs.append(subprocess.Popen([exe, "worker", address, "--nworkers", str(workers),
                                           "--nthreads", "1", "--host", "127.0.0.1",
                                           "--no-dashboard"], **quiet))
            from distributed import Client

            with Client(address, timeout=timeout, set_as_default=False) as c:
                c.wait_for_workers(workers, timeout=2 * timeout)
            yield address
        finally:
            for proc in reversed(procs):
                proc.terminate()
            for proc in procs:
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
