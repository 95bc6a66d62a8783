"""A stop asked for by a signal, recorded where the KeyboardInterrupt it raises can be lost.

The command line turns SIGTERM (and Ctrl-C) into KeyboardInterrupt, which Python raises at
whatever bytecode its main thread is running. Raised inside a finalizer (a `__del__` or a
weakref.finalize callback: llvmlite runs many while numba loads a compiled kernel), it is
printed as "Exception ignored" and lost, and the run would go on to its end. The handler
therefore records the stop too: the loop looks at the record between chunks and the engine
between runs, and either raises the KeyboardInterrupt again.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_asked = False


def handler(signum: int, frame: Any) -> None:
    """The signal handler: record the stop, then raise KeyboardInterrupt."""
    global _asked
    _asked = True
    raise KeyboardInterrupt


def asked() -> bool:
    """Whether a signal asked for a stop (since `handling` began)."""
    return _asked


@contextmanager
def handling() -> Iterator[None]:
    """`handler` for SIGTERM, and for SIGINT where Python's own handler has it, with a fresh
    record, for the block; then the handlers and the record as before."""
    global _asked
    before = _asked, signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    _asked = False
    signal.signal(signal.SIGTERM, handler)
    if before[2] is signal.default_int_handler:
        signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        _asked = before[0]
        signal.signal(signal.SIGTERM, before[1])
        signal.signal(signal.SIGINT, before[2])
