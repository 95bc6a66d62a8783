"""The wheel: what it holds, and that it runs installed, away from the repository.

The wheel is built as a user builds it, `pip wheel` with build isolation (the backend
pyproject.toml names, from the package index pip is configured for), from a copy of the checkout:
a build in place leaves build/lib in the tree, whose stale files a later build would ship.

The fresh environment is a `python -m venv` of its own (no system site packages) with the wheel
installed by `pip install --no-deps`. Its dependencies (MuJoCo, numba, SciPy, rerun…) are those
of the environment running the tests, reached through a .pth file that puts that environment's
site-packages after the venv's own: installing them afresh from the index takes more than a
minute, and they are not what is under test. A .pth line only appends a folder to sys.path (the
.pth files inside it, such as an editable install's finder, are not run), so the venv's own
site-packages is searched first; the tests check that wmr_mj, its controllers and its model are
imported from there, and that nothing else was installed there. Every command runs from an empty
folder with PYTHONPATH removed, where the repository is not importable.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import wmr_mj
import wmr_mj.controllers
import wmr_mj.models

ROOT = Path(__file__).resolve().parents[1]
# Repository folder -> where its files go in the wheel (pyproject.toml's package-dir).
INSTALLED_AS = {"wmr_mj": "wmr_mj", "controllers": "wmr_mj/controllers",
                "models": "wmr_mj/models"}
SKIP = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__",
                              "recordings", ".*_cache", ".hypothesis")


def _source_files() -> set[str]:
    """Every file the packages have in the checkout, named as the wheel should hold it."""
    out = set()
    for folder, target in INSTALLED_AS.items():
        for f in (ROOT / folder).rglob("*"):
            if f.is_file() and "__pycache__" not in f.relative_to(ROOT).parts:
                out.add(f"{target}/{f.relative_to(ROOT / folder).as_posix()}")
    return out


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONSAFEPATH")}
    env["PYTHONNOUSERSITE"] = "1"
    env.update(extra)
    return env


def _run(args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess:
    r = subprocess.run(args, cwd=cwd, env=_clean_env(**env), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"{args}: exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r


class Venv:
    """A fresh virtual environment whose dependencies come from the one running the tests."""

    def __init__(self, path: Path) -> None:
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True,
                       timeout=120)
        self.python = path / ("Scripts" if os.name == "nt" else "bin") / "python"
        paths = json.loads(_run([str(self.python), "-c", "import json, sysconfig; "
                                 "print(json.dumps(sysconfig.get_paths()))"], path).stdout)
        self.site = Path(paths["purelib"])
        self.scripts = Path(paths["scripts"])
        shared = list(site.getsitepackages())
        if site.ENABLE_USER_SITE:
            shared.append(site.getusersitepackages())
        (self.site / "_shared_dependencies.pth").write_text("\n".join(shared) + "\n")

    def pip_install(self, *args: str) -> None:
        # pip of the test environment, installing into this one (it has no pip of its own)
        _run([sys.executable, "-m", "pip", "--python", str(self.python), "install", "-q",
              "--no-deps", *args], self.site)

    def probe(self, cwd: Path, **env: str) -> dict[str, str | None]:
        """Where this environment imports wmr_mj, its controllers and its model from."""
        code = ("import json, importlib.util, wmr_mj, wmr_mj.controllers.tracking as t, "
                "wmr_mj.model as m, wmr_mj.kernel_cache as k; "
                "print(json.dumps({'wmr_mj': wmr_mj.__file__, 'tracking': t.__file__, "
                "'model': str(m.MODEL_XML), 'model_is_file': m.MODEL_XML.is_file(), "
                "'kernel_sources': [str(p) for p in k.SOURCES if not p.is_file()], "
                "'top_controllers': importlib.util.find_spec('controllers') is not None}))")
        return json.loads(_run([str(self.python), "-c", code], cwd, **env).stdout)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    shutil.copytree(ROOT, tmp / "src", ignore=SKIP)
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp / "dist"),
          str(tmp / "src")], tmp)
    (built,) = (tmp / "dist").glob("*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Venv:
    venv = Venv(tmp_path_factory.mktemp("venv") / "env")
    venv.pip_install("--no-index", str(wheel))
    return venv


def test_the_wheel_holds_wmr_mj_alone_with_its_controllers_and_model(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        (info,) = {n.split("/")[0] for n in names if n.split("/")[0].endswith(".dist-info")}
        top_level = z.read(f"{info}/top_level.txt").decode().split()
        entry_points = z.read(f"{info}/entry_points.txt").decode()
    assert {n.split("/")[0] for n in names} == {"wmr_mj", info}  # no controllers, tests, bench
    assert top_level == ["wmr_mj"]
    assert "wmr-mj = wmr_mj.cli:main" in entry_points
    assert "smc = wmr_mj.controllers.rivals:smc" in entry_points  # controllers by entry point
    assert {"wmr_mj/models/wmr/wmr.xml", "wmr_mj/models/wmr/README.md",
            "wmr_mj/controllers/tracking.py"} <= names
    # Every file of the three folders, so a sub-package missing from pyproject's list (or a data
    # file no package-data pattern matches) fails here, not on a user's machine.
    missing = _source_files() - {n for n in names if not n.startswith(info)}
    assert not missing, f"not in the wheel: {sorted(missing)}"


def test_the_installed_wheel_imports_from_its_own_site_packages(installed: Venv,
                                                                 tmp_path: Path) -> None:
    where = installed.probe(tmp_path)
    for key in ("wmr_mj", "tracking", "model"):
        assert Path(where[key]).is_relative_to(installed.site), (key, where[key])
    assert Path(where["tracking"]).parent == installed.site / "wmr_mj" / "controllers"
    assert where["model_is_file"] and not where["kernel_sources"]
    assert not where["top_controllers"]
    own = {p.name for p in installed.site.iterdir()}
    assert {n for n in own if not n.endswith(".dist-info")} == {
        "wmr_mj", "_shared_dependencies.pth"}, own


def test_the_installed_wheel_validates_and_runs_both_plants_from_elsewhere(installed: Venv,
                                                                          tmp_path: Path) -> None:
    cli = str(installed.scripts / "wmr-mj")
    assert _run([cli, "validate", "--duration", "2"], tmp_path).stdout.strip().endswith("ok")
    # The Python loop: numba's first compilation of the kernels is most of a cold run's time and
    # owes nothing to how the package is installed (the probe above finds the kernels' sources).
    # The analytic run as typed, into the default folder under the working directory.
    _run([cli, "run", "--plant", "analytic", "--duration", "1"], tmp_path, WMR_MJ_NO_COMPILE="1")
    (analytic,) = tmp_path.glob("recordings/*/metrics.json")
    assert json.loads(analytic.read_text())["status"] == "ok"
    assert (analytic.parent / "run.rrd").is_file()
    _run([cli, "run", "--plant", "mujoco", "--duration", "1", "--disturbance", "feasible",
          "--no-rerun", "--out", "mj"], tmp_path, WMR_MJ_NO_COMPILE="1")
    m = json.loads((tmp_path / "mj" / "metrics.json").read_text())
    assert m["status"] == "ok" and m["metrics"]["rms_pos"] < 0.05
    # A controller the wheel declares as an entry point, by name (controllers/rivals).
    # (Compiled it would be, as a kernel-contract controller: the Python loop, as above.)
    _run([cli, "run", "--plant", "analytic", "--duration", "1", "--controller", "dob",
          "--no-rerun", "--out", "dob"], tmp_path, WMR_MJ_NO_COMPILE="1")
    m = json.loads((tmp_path / "dob" / "metrics.json").read_text())
    assert m["status"] == "ok" and m["scenario"]["controller"]["name"] == "dob"


def test_an_editable_install_maps_the_sub_packages_to_its_checkout(tmp_path: Path) -> None:
    """What the README and CI install; and a checkout on PYTHONPATH beats another checkout's
    editable install (what wmr_mj/_checkout.py is for)."""
    src = tmp_path / "checkout"
    shutil.copytree(ROOT, src, ignore=SKIP)
    venv = Venv(tmp_path / "env")
    venv.pip_install("-e", str(src))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = venv.probe(elsewhere)
    assert Path(where["wmr_mj"]) == src / "wmr_mj" / "__init__.py"
    assert Path(where["tracking"]) == src / "controllers" / "tracking.py"
    assert Path(where["model"]) == src / "models" / "wmr" / "wmr.xml"
    assert where["model_is_file"] and not where["kernel_sources"]
    where = venv.probe(elsewhere, PYTHONPATH=str(ROOT))
    assert Path(where["tracking"]) == ROOT / "controllers" / "tracking.py"
    assert Path(where["model"]) == ROOT / "models" / "wmr" / "wmr.xml"


def test_the_sub_packages_come_from_where_wmr_mj_does() -> None:
    """In this process: installed, beside wmr_mj; from a checkout, its top-level folders."""
    package = Path(wmr_mj.__file__).parent
    for sub in (wmr_mj.controllers, wmr_mj.models):
        folder = Path(sub.__file__).parent
        assert folder in (package / folder.name, package.parent / folder.name), folder
