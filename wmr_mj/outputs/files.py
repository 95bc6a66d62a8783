"""Atomic file writes: a reader never sees a half-written output.

Everything is written to a temporary name in the destination folder and renamed into place
(os.replace is atomic on POSIX within one file system). An OSError on the way (a full disk, a
folder where the file must go, no permission) leaves no temporary file and is raised as an
OutputError naming the destination. The writers return the written file's size and sha256, which
metrics.json records (outputs/completeness.py).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj.errors import OutputError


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
        raise InputError(field, str(out), f"a folder that can be made (making one in {probe} "
                         f"failed: {e.strerror or e})") from None
    for name in files:
        if (out / name).is_dir():
            raise InputError(field, str(out), f"a folder where {name} can be written "
                             f"({out / name} is a folder)")


TMP_MARK = ".tmp-"  # temporary names: .<stem>.tmp-<pid><suffix> (outputs/folder.py clears them)


def temp_name(path: Path) -> Path:
    return path.with_name(f".{path.stem}{TMP_MARK}{os.getpid()}{path.suffix}")


def make_dir(path: str | os.PathLike[str]) -> Path:
    """mkdir -p, raising OutputError (naming the folder) instead of an OSError."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError.from_os(path, e) from None
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` if the block succeeds.

    For libraries that insist on writing to a file name themselves (matplotlib, ffmpeg).
    The temporary name keeps the suffix so that such libraries pick the right format. An OSError
    in the block or in the rename becomes an OutputError naming `path`.
    """
    path = Path(path)
    make_dir(path.parent)
    tmp = temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError.from_os(path, e) from None
    finally:
        # Not only FileNotFoundError: a failed unlink must not hide the error that got us here.
        with contextlib.suppress(OSError):
            tmp.unlink()


@contextlib.contextmanager
def external_writer(path: str | os.PathLike[str]) -> Iterator[None]:
    """Around a writer in another process (ffmpeg through mediapy), inside `atomic_path`: its
    failure to write (a full disk) arrives as a RuntimeError carrying ffmpeg's log; raise it as an
    OutputError naming `path` and the OS error ffmpeg reports."""
    try:
        yield
    except RuntimeError as e:
        text = str(e)
        known = [c for c in sorted(errno.errorcode) if os.strerror(c) in text]
        if not known:
            raise
        c = known[0]
        raise OutputError(path, f"{os.strerror(c)} ({errno.errorcode[c]})") from None


def digest(data: bytes) -> dict[str, Any]:
    """What metrics.json records of a written file: {"sha256": hex, "bytes": size}."""
    return {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}


def file_digest(path: str | os.PathLike[str]) -> dict[str, Any]:
    """`digest` of a file on disk, read in chunks."""
    with open(path, "rb") as f:
        h = hashlib.file_digest(f, "sha256")
        size = f.tell()
    return {"sha256": h.hexdigest(), "bytes": size}


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> dict[str, Any]:
    """Write `data` to `path` atomically; return its `digest`."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return digest(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> dict[str, Any]:
    return atomic_write_bytes(path, text.encode("utf-8"))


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


def json_text(obj: Any) -> str:
    """Strict JSON (NaN and infinities as null), indented, as every JSON file here is written."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n"


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> dict[str, Any]:
    return atomic_write_text(path, json_text(obj))


def atomic_savez(path: str | os.PathLike[str], *, compress: bool = False,
                 **arrays: np.ndarray) -> dict[str, Any]:
    """np.savez, atomically; deflated with `compress` (np.savez_compressed). Uncompressed by
    default: float series barely compress (69 MB -> 54 MB for a 360 s run at full rate) and
    compressing them took half as long as the run itself. Returns the file's `digest`, hashed
    from the written temporary file (zipfile seeks back into what it wrote, so the bytes cannot
    be hashed on their way out)."""
    save = np.savez_compressed if compress else np.savez
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            save(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        d = file_digest(tmp)
    return d
