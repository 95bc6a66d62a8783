"""Where numba keeps the compiled loop's kernels between processes.

numba keys a cached function on its own source file only. The kernels compile functions from
several modules (the cascade, the IN table, both plants' step functions) into each kernel, so an
edit to one of those modules alone would leave numba loading a kernel built from the old code.
The cache folder is therefore named after a hash of every source the kernels compile, and of the
numba and MuJoCo versions: a changed source gives a fresh folder and a fresh compilation.
"""

from __future__ import annotations

import hashlib
import os
from importlib.util import find_spec
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
# wmr_mj.controllers is not beside this file in a source checkout (the repository's top-level
# controllers/ folder): asked of the import system, which knows where it is either way.
_CONTROLLERS = Path(find_spec("wmr_mj.controllers").submodule_search_locations[0])
# Every module whose functions wmr_mj/kernels.py compiles, itself included.
SOURCES = (
    _PACKAGE / "kernels.py",
    _PACKAGE / "compiled_loop.py",
    _PACKAGE / "loop.py",
    _PACKAGE / "plants" / "analytic.py",
    _PACKAGE / "plants" / "mujoco_plant.py",
    _CONTROLLERS / "tracking.py",
    _CONTROLLERS / "inertia.py",
)


def source_key(*versions: str) -> str:
    """A short hash of the kernels' sources and the given library versions."""
    h = hashlib.sha256()
    for path in SOURCES:
        h.update(path.read_bytes() if path.exists() else path.name.encode())
    for v in versions:
        h.update(v.encode())
    return h.hexdigest()[:16]


def kernel_cache_dir(*versions: str) -> str:
    """numba's cache folder for the kernels: beside the sources where that is writable (as
    numba's own default), else under the user's cache folder."""
    name = f"kernels-{source_key(*versions)}"
    beside = _PACKAGE / "__pycache__"
    if os.access(_PACKAGE, os.W_OK) and (not beside.exists() or os.access(beside, os.W_OK)):
        return str(beside / name)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "wmr-mj"
    return str(base / name)
