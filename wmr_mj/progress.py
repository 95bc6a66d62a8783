"""A batch's progress on stderr: runs done / total and an ETA on a terminal, quiet in a pipe.

On a terminal each finished run is one line, `[ 7/36] circle-pd-afc-none-mujoco: ok,
rms_pos=0.0123 m  (42 s, ETA 1 min 10 s)`. In a pipe or a file those lines are left out: only the
notes (`5 already complete`, `redoing NAME (why)`) and the failures (printed by the engine) are.
`WMR_MJ_PROGRESS=1` prints the per-run lines anywhere (a log file), `WMR_MJ_PROGRESS=0` nowhere.
The ETA weighs each run by its expected cost (wmr_mj/engine.py), since the longest runs go first:
a count of runs would promise far too much at the start.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping
from typing import Any, TextIO

from wmr_mj.divergence import reported


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no such method, or a closed stream
        return False


def duration_text(s: float) -> str:
    """`42 s`, `3 min 05 s`, `2 h 07 min`."""
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


def outcome_text(doc: Mapping[str, Any]) -> str:
    """`ok, rms_pos=0.0123 m`, `diverged at 0.004 s`, `error`: no figure of an unfinished run."""
    status = doc["status"]
    if status == "ok":
        # a metrics.json document, or a summary row (its metrics at the top level)
        rms = reported(status, doc.get("metrics") or doc).get("rms_pos")
        return f"ok, rms_pos={rms:.4g} m" if isinstance(rms, float) else "ok, rms_pos=n/a"
    if status == "diverged" and doc.get("diverged_at") is not None:
        return f"diverged at {doc['diverged_at']:.3f} s"
    return str(status)


class Progress:
    """The `report` callback of wmr_mj.engine.execute that prints the progress.

    `costs` (job name -> expected cost) weighs the ETA; without it every run counts alike. The
    engine calls `plan(names)` with the runs it is about to make. `tty` overrides whether the
    stream is a terminal.
    """

    def __init__(self, stream: TextIO | None = None, costs: Mapping[str, float] | None = None,
                 tty: bool | None = None) -> None:
        self.stream = stream or sys.stderr  # looked up now, so that a test can capture it
        forced = os.environ.get("WMR_MJ_PROGRESS", "").strip()
        if tty is None and forced in ("0", "1"):
            tty = forced == "1"
        self.tty = _isatty(self.stream) if tty is None else tty
        self.costs = dict(costs or {})
        self.t0 = time.perf_counter()
        self.start = self.t0
        self.left = 0.0
        self.spent = 0.0

    def _cost(self, name: str) -> float:
        return self.costs.get(name, 1.0)

    def plan(self, names: list[str]) -> None:
        """The runs about to be made (the others were complete): the ETA counts from here."""
        self.start = time.perf_counter()
        self.left = sum(self._cost(n) for n in names)
        self.spent = 0.0

    def eta(self) -> float | None:
        """Seconds left, from the cost done so far since `plan`; None before any."""
        if self.spent <= 0:
            return None
        rate = (time.perf_counter() - self.start) / self.spent
        return rate * max(self.left, 0.0)

    def __call__(self, done: int, total: int, what: str, doc: Mapping[str, Any] | None) -> None:
        width = max(2, len(str(total)))  # `[ 7/36]`, as the lines always read
        if doc is None:
            print(f"[{done:>{width}}/{total}] {what}", file=self.stream, flush=True)
            return
        cost = self._cost(what)
        self.spent += cost
        self.left -= cost
        if not self.tty:
            return
        eta = self.eta()
        tail = duration_text(time.perf_counter() - self.t0) + (
            f", ETA {duration_text(eta)}" if eta is not None and done < total else "")
        print(f"[{done:>{width}}/{total}] {what}: {outcome_text(doc)}  ({tail})",
              file=self.stream, flush=True)
