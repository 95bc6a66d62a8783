"""Atomic file writes: a reader never sees a half-written output.

Everything is written to a temporary name in the destination folder and renamed into place
(os.replace is atomic on POSIX within one file system).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np


def check_out_dir(out: str | os.PathLike[str], field: str = "--out",
                  files: Iterable[str] = ()) -> None:
    """Refuse an output folder that cannot be made, or where one of `files` (names inside it)
    is a folder, before any work starts (InputError)."""
    from wmr_mj.errors import InputError

    out = Path(out)
    probe = out.absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(field, str(out), f"a folder ({probe} is a file in the way)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(field, str(out), f"a writable folder ({probe} is not writable)")
    # Make (and remove) a folder there: some places pass the access check and take no folder
    # (/proc, a read-only mount seen by root).
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".wmr-mj-probe-", dir=probe))
    except OSError as e:
        raise InputError(field, str(out), f"a folder that can be made ({probe}: "
                         f"{e.strerror or e})") from None
    for name in files:
        if (out / name).is_dir():
            raise InputError(field, str(out), f"a folder where {name} can be written "
                             f"({out / name} is a folder)")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` if the block succeeds.

    For libraries that insist on writing to a file name themselves (matplotlib, rerun, ffmpeg).
    The temporary name keeps the suffix so that such libraries pick the right format.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def json_safe(obj: Any) -> Any:
    """Replace NaN and infinities by None (strict JSON has no token for them), recursively."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    text = json.dumps(json_safe(obj), indent=2, allow_nan=False)
    atomic_write_text(path, text + "\n")


def atomic_savez(path: str | os.PathLike[str], **arrays: np.ndarray) -> None:
    """Uncompressed: float64 time series barely compress (69 MB -> 54 MB for a 360 s run) and
    compressing them took half as long as the run itself."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
