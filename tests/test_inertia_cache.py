"""The fuzzy inertia table's disk cache: a damaged file (truncated, empty, garbage, a table that
is not finite or not of the configured size) is detected, rebuilt and mentioned in one line on
stderr; it never breaks a command. Written atomically: no temporary file is left."""

import io
import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from wmr_mj.controllers import inertia

# Quick to build (its error estimate warns, which is not the point here)
COARSE = inertia.FuzzyInertiaConfig(table_points=65, universe_points=101)
pytestmark = pytest.mark.filterwarnings("ignore:.*raise table_points:RuntimeWarning")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("WMR_MJ_NO_CACHE", raising=False)
    monkeypatch.delitem(inertia._TABLES, COARSE, raising=False)
    return tmp_path / "wmr-mj"


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _damages(good: bytes):
    with np.load(io.BytesIO(good)) as z:
        table = {k: z[k] for k in z.files}
    nan = dict(table, inr=np.where(np.arange(table["inr"].size) == 7, np.nan, table["inr"]))
    short = {k: (v[:-1] if v.ndim else v) for k, v in table.items()}
    # A zip whose member is cut short: the archive reads, the array does not.
    cut = io.BytesIO()
    with zipfile.ZipFile(cut, "w") as zf:
        zf.writestr("nodes.npy", _npz(nodes=table["nodes"])[:200])
    return {"truncated": good[: len(good) // 2], "zero bytes": b"", "garbage": b"not a table\n",
            "NaN in the table": _npz(**nan), "another size": _npz(**short),
            "a member cut short": cut.getvalue()}


def _build(capsys):
    inertia._TABLES.pop(COARSE, None)
    tables = inertia._compile(COARSE, "controller.inertia")
    return tables, capsys.readouterr().err


def test_a_damaged_table_is_rebuilt_and_said_once(cache, capsys):
    fresh, err = _build(capsys)
    assert err == ""
    (path,) = cache.glob("inertia-table-*.npz")
    good = path.read_bytes()
    for name, data in _damages(good).items():
        path.write_bytes(data)
        tables, err = _build(capsys)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "was damaged" in lines[0] and str(path) in lines[0], (name, err)
        for a, b in zip(tables[:3], fresh[:3], strict=True):
            np.testing.assert_array_equal(a, b)
        assert path.read_bytes() == good, name  # rebuilt on disk, the same bytes
        assert _build(capsys)[1] == "", name  # read back silently next time
        assert sorted(p.name for p in cache.iterdir()) == [path.name], name  # nothing left over


def test_a_directory_in_the_way_is_set_aside(cache, capsys):
    _build(capsys)
    (path,) = cache.glob("inertia-table-*.npz")
    path.unlink()
    (path / "x").mkdir(parents=True)
    _, err = _build(capsys)
    assert err.count("\n") == 1 and "was damaged" in err
    assert path.is_file() and sorted(p.name for p in cache.iterdir()) == [path.name]


def test_a_truncated_cache_does_not_break_the_command_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "WMR_MJ_NO_CACHE"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    out = tmp_path / "run"
    # A smaller table than the default, quick to build, whose error estimate is within bounds.
    cmd = [sys.executable, "-m", "wmr_mj.cli", "run", "--plant", "analytic", "--duration", "0.1",
           "--set", "controller.inertia.table_points=257",
           "--set", "controller.inertia.universe_points=101", "--no-rerun", "--out", str(out)]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert first.returncode == 0 and first.stderr == "", first.stderr
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    (path,) = (tmp_path / "cache" / "wmr-mj").glob("inertia-table-*.npz")
    path.write_bytes(path.read_bytes()[:1000])
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"wmr-mj: the cached inertia table {path} was damaged "
        f"(BadZipFile: File is not a zip file); rebuilding it"]
    assert json.loads((out / "metrics.json").read_text())["metrics"] == metrics
