"""`wmr_mj/Tracking-v0` in Gymnasium's registry, from `import wmr_mj`, without importing it.

Gymnasium (1.0 and later) has no plugin mechanism: an environment is known to `gymnasium.make`
once `gymnasium.register` has been called in the process. Importing gymnasium to call it would
import numpy with `import wmr_mj`, which imports neither. So:

- if gymnasium is already imported, the id is registered at once;
- otherwise a meta-path finder waits for gymnasium's own import and registers the id right after
  it (then leaves `sys.meta_path`). If gymnasium is not installed, it never fires.

The registration names the environment by its "module:attr" string (ENTRY_POINT): the
environment's module, and MuJoCo, are imported by the first `gymnasium.make`, not before. Without
`import wmr_mj`, `gymnasium.make("wmr_mj:wmr_mj/Tracking-v0")` imports it first (Gymnasium's
"module:id" form).
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import Any

ENV_ID = "wmr_mj/Tracking-v0"
ENTRY_POINT = "wmr_mj.gym_env:TrackingEnv"


def register(gymnasium: Any) -> None:
    """Register ENV_ID with this (imported) gymnasium, unless it is there already.

    Without the two wrappers `make` adds by default, each a Python call per step: the
    environment refuses a step outside an episode itself (OrderEnforcing's job), and passes
    Gymnasium's full checker (tests/test_gym_env.py), of which PassiveEnvChecker repeats the
    first step's part. `make(..., disable_env_checker=False)` adds the latter back.
    """
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, order_enforce=False,
                           disable_env_checker=True)


class _Loader:
    """gymnasium's own loader, registering ENV_ID once the package has executed."""

    def __init__(self, loader: Any) -> None:
        self._loader = loader

    def __getattr__(self, name: str) -> Any:  # whatever else the import system asks the loader
        return getattr(self._loader, name)

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        # The module keeps its own loader: nothing of this wrapper outlives the import.
        module.__loader__ = self._loader
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        try:
            register(module)
        except Exception as e:  # noqa: BLE001  (a gymnasium we cannot register with still imports)
            warnings.warn(f"wmr_mj: {ENV_ID} is not registered with gymnasium "
                          f"({type(e).__name__}: {e})", stacklevel=2)


class RegisterOnImport:
    """A meta-path finder that answers only `gymnasium`, once: the spec the rest of
    `sys.meta_path` finds, with its loader wrapped so that ENV_ID is registered after it."""

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        _remove()
        from importlib.util import find_spec

        spec = find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _Loader(spec.loader)
        return spec


def _remove() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, RegisterOnImport)]


def install() -> None:
    """Register now if gymnasium is imported, else when it is (see the module's docstring)."""
    gym = sys.modules.get("gymnasium")
    if gym is not None:
        if hasattr(gym, "register"):  # not a gymnasium half-way through its own import
            register(gym)
        return
    if not any(isinstance(f, RegisterOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, RegisterOnImport())
