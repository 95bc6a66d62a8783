"""Where numba keeps the compiled loop's kernels between processes.

numba keys a cached function on its own source file only. A compiled loop body holds functions
from several modules (the body, the cascade, the IN table, the plants' and the sensor model's
kernels), so an edit to one of those modules alone would leave numba loading a body built from
the old code. The cache folder is therefore named after a hash of every source they come from,
of the numba and MuJoCo versions and of the combination of components: a changed source gives a
fresh folder and a fresh compilation.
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
# Every module whose functions a compiled loop body of the built-in components holds (the body,
# the layouts, the plants', the sensor model's and the controllers' kernels and what they call),
# the laser's scan kernels, and the module that compiles them. A body with a kernel from any
# other file is not cached (wmr_mj/kernels.py).
SOURCES = (
    _PACKAGE / "kernels.py",
    _PACKAGE / "body.py",
    _PACKAGE / "schema.py",
    _PACKAGE / "sensors.py",
    _PACKAGE / "laser_kernel.py",
    _PACKAGE / "stepper.py",
    _PACKAGE / "plants" / "analytic.py",
    _PACKAGE / "plants" / "ode3.py",
    _PACKAGE / "plants" / "mujoco_plant.py",
    _CONTROLLERS / "tracking.py",
    _CONTROLLERS / "inertia.py",
    _CONTROLLERS / "kinematics.py",
    _CONTROLLERS / "rivals" / "smc.py",
    _CONTROLLERS / "rivals" / "dob.py",
    _CONTROLLERS / "rivals" / "wheelspace.py",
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
