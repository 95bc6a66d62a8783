"""An output folder held by one live process at a time, and a run folder cleared before reuse.

Lock: `DIR/.wmr-mj.lock`, holding the pid of the process writing DIR, under an exclusive
`flock`. The kernel drops a flock when its process dies (even by SIGKILL), so a lock file left
by a dead process is simply taken over; a live holder makes a second writer stop with an
InputError (exit 2, one line naming the pid). Where the file system has no flock, the pid in the
file decides: a live pid holds the folder, a dead one is taken over. A process may hold a folder
more than once (the `paper` command and the batch it runs): nested holds are counted.

Reuse: a run into a folder that held another run first removes every output of that run (the
files its metrics.json lists if that passes its checksum, the names a run writes, and temporary
files left by a process that died mid-write), metrics.json first; files that are not a run's are
left alone. A run that then stops early (a signal, a full disk) leaves no file of the earlier run
beside its own. Removing rather than refusing a folder of another scenario: running again into
the same folder with a changed flag is the usual way to work, and `paper` and `sweep` redo
incomplete folders in place.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
from pathlib import Path
from types import TracebackType

from wmr_mj.errors import InputError, OutputError
from wmr_mj.outputs.completeness import (
    COMPARE_FILES,
    FIGURE_FILES,
    METRICS,
    RECORDING,
    SCENARIO,
    TIMESERIES,
    VIDEO,
    Incomplete,
    read_metrics,
)
from wmr_mj.outputs.files import TMP_MARK, make_dir

LOCK_NAME = ".wmr-mj.lock"
# Every file a run may write (the runner's outputs, and those of a comparison of the two plants).
# A run that died before writing its metrics.json leaves no list of its files, so these names are
# removed in any case.
# compare.json second: like metrics.json, it vouches for files removed after it.
RUN_FILES = (METRICS, *COMPARE_FILES, SCENARIO, TIMESERIES, RECORDING, VIDEO, *FIGURE_FILES)
_TEMP = re.compile(r"\..+" + re.escape(TMP_MARK) + r"\d+(\.[A-Za-z0-9]+)?")

# Folders this process holds: resolved path -> [fd, count].
_held: dict[Path, list[int]] = {}


def _forget_held() -> None:
    """In a forked child: the parent's holds are the parent's. The child closes its copies of
    their descriptors, which leaves the flocks with the parent (a flock lasts while any copy is
    open), so that the parent's release is not held up by a child still running, and a child
    never removes the parent's lock file."""
    for fd, _count in _held.values():
        with contextlib.suppress(OSError):
            os.close(fd)
    _held.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_held)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's live process
    return True


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        return int(text.split()[0]) if text else None
    except (OSError, ValueError, IndexError):
        return None


class FolderLock:
    """`with FolderLock(dir):` holds `dir` (made if missing) for this process; see the module."""

    def __init__(self, path: str | os.PathLike[str], field: str = "--out") -> None:
        self.path = Path(path)
        self.field = field
        self._key: Path | None = None

    def acquire(self) -> FolderLock:
        make_dir(self.path)
        key = self.path.resolve()
        if key in _held:
            _held[key][1] += 1
        else:
            _held[key] = [self._lock(key / LOCK_NAME), 1]
            # Ours now: any temporary file here is left by a writer that died.
            remove_stale_temp_files(key)
        self._key = key
        return self

    def _refuse(self, pid: int | None, lock: Path) -> InputError:
        who = f"process {pid}" if pid is not None else "another process"
        return InputError(self.field, str(self.path),
                          f"a folder no other live run is writing ({who} holds {lock}; wait for "
                          "it to end or choose another folder)")

    def _lock(self, lock: Path) -> int:
        for _ in range(20):
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise OutputError.from_os(lock, e) from None
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise self._refuse(_read_pid(fd), lock) from None
                except OSError as e:
                    if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                        raise
                    pid = _read_pid(fd)  # no flock here: the pid decides
                    if pid is not None and pid != os.getpid() and _pid_alive(pid):
                        raise self._refuse(pid, lock) from None
                # The holder before us may have removed the file between our open and our
                # flock: then we hold a lock on a name nobody else sees. Start again.
                try:
                    same = os.fstat(fd).st_ino == os.stat(lock).st_ino
                except FileNotFoundError:
                    same = False
                if not same:
                    os.close(fd)
                    continue
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                return fd
            except OSError as e:
                os.close(fd)
                raise OutputError.from_os(lock, e) from None
            except BaseException:
                os.close(fd)
                raise
        raise self._refuse(None, lock)

    def release(self) -> None:
        key, self._key = self._key, None
        if key is not None:
            _release(key)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def hold(path: str | os.PathLike[str], field: str = "--out") -> FolderLock:
    """Hold `path` until `release_all()` (the CLI calls it when a command returns)."""
    return FolderLock(path, field).acquire()


def release_all() -> None:
    """Release every folder this process holds."""
    for key in list(_held):
        _release(key, everything=True)


def _release(key: Path, everything: bool = False) -> None:
    entry = _held.get(key)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] > 0 and not everything:
        return
    del _held[key]
    # Remove the name while still holding the lock (a waiter then starts again, see _lock).
    with contextlib.suppress(OSError):
        (key / LOCK_NAME).unlink()
    with contextlib.suppress(OSError):
        os.close(entry[0])


def remove_stale_temp_files(path: str | os.PathLike[str]) -> None:
    """Temporary files of writers that died mid-write (call while holding the folder)."""
    path = Path(path)
    try:
        names = [p for p in path.iterdir() if _TEMP.fullmatch(p.name)]
    except OSError:
        return
    for p in names:
        with contextlib.suppress(OSError):
            if p.is_file() and not p.is_symlink():
                p.unlink()


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError as e:
        raise OutputError.from_os(path, e, action="remove") from None


def clear_run_files(path: str | os.PathLike[str]) -> None:
    """Remove every output of an earlier run in `path` (call while holding the folder)."""
    path = Path(path)
    listed: list[str] = []
    try:
        # Only a list that passes its checksum: an edited one must not name the user's files.
        files = read_metrics(path).get("files")
    except Incomplete:
        files = None
    if isinstance(files, dict):
        # Plain names only: nothing outside the folder, not the lock.
        listed = [n for n in files if isinstance(n, str) and n and "/" not in n
                  and "\\" not in n and n not in (".", "..", LOCK_NAME)]
    # metrics.json first: if removing the rest fails, nothing vouches for what is left.
    for name in dict.fromkeys([METRICS, *listed, *RUN_FILES]):
        _unlink(path / name)
    remove_stale_temp_files(path)
