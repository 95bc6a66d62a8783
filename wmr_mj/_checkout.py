"""`wmr_mj.controllers` and `wmr_mj.models` imported from a source checkout.

The repository keeps controllers/ and models/ as top-level folders; pyproject.toml maps them into
the package (`package-dir`), so a wheel holds wmr_mj/controllers/ and wmr_mj/models/ and needs
nothing here. A checkout has no such sub-folders: imported from one whose root is merely on
sys.path (PYTHONPATH, or pytest run from the root), `wmr_mj.controllers` would not exist.

Why a finder and not `__path__`: extending `wmr_mj.__path__` with the repository root would map
the two folders, but also make every other folder there (tests, bench, docs) a `wmr_mj.`
sub-package. The finder answers exactly the mapped names, through the standard path machinery,
and only for the checkout this `wmr_mj` was imported from. It goes first on `sys.meta_path`
because an editable install of another checkout (its setuptools finder maps the same names to its
own folders) must not supply this checkout's controllers; in this checkout's own editable
install both agree.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec, PathFinder
from pathlib import Path
from types import ModuleType

# Sub-packages of wmr_mj kept at the repository's top level (pyproject.toml's package-dir).
MAPPED = ("controllers", "models")


class CheckoutFinder:
    """A meta-path finder for `wmr_mj.<name>` → `<root>/<name>`, for the names in MAPPED."""

    def __init__(self, root: Path) -> None:
        self.root = str(root)
        self.names = {f"wmr_mj.{name}" for name in MAPPED}

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname not in self.names:
            return None
        return PathFinder.find_spec(fullname, [self.root])


def checkout_root(package_dir: Path) -> Path | None:
    """The repository root if `package_dir` (wmr_mj's folder) is in a source checkout."""
    root = package_dir.parent
    if (package_dir / MAPPED[0]).exists() or not (root / "pyproject.toml").is_file():
        return None  # an installed wheel, or not this repository's layout
    if all((root / name / "__init__.py").is_file() for name in MAPPED):
        return root
    return None


def install() -> None:
    """Map the sub-packages to the checkout this wmr_mj is in, if it is in one."""
    root = checkout_root(Path(__file__).resolve().parent)
    if root is None or any(isinstance(f, CheckoutFinder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, CheckoutFinder(root))
