"""When a run folder counts as finished: the one check behind resume, summary.csv, the report,
paper.rrd and a sweep's rows.

A run folder is complete when
- `metrics.json` is strict JSON whose `checksum` matches the rest of the document (a hand edit or
  a damaged file fails), its status is "ok" or "diverged" and its scenario is the one asked for;
- its `files` lists every file the run should hold (`scenario.toml` and `timeseries.npz` always,
  `run.rrd` when recorded, `video.mp4` when asked for), each as {"sha256", "bytes"};
- every listed file exists, has that size and sha256, and parses (TOML; an npz holding every
  series; an rrd with rerun's header and footer; an mp4's ftyp box).

`checksum` is the sha256 (hex) of the document without that key, written as JSON with sorted
keys and no whitespace (`json.dumps(doc, sort_keys=True, separators=(",", ":"))`). It guards
against edits and damage, not forgery.

Cost: one read of each file to hash it (the README gives the measured figure); the parse checks
read only the zip directory or a few bytes.
"""

from __future__ import annotations

import hashlib
import io
import json
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from wmr_mj.outputs.files import file_digest

METRICS = "metrics.json"
SCENARIO = "scenario.toml"
TIMESERIES = "timeseries.npz"
RECORDING = "run.rrd"
VIDEO = "video.mp4"
# The figure of a run (`wmr-mj run`; .svg and .pdf beside it with --figure-format).
FIGURE = "figure.png"
FIGURE_FILES = ("figure.png", "figure.svg", "figure.pdf")
# What `run --plant both` writes beside its two run folders (wmr_mj/both_plants.py), run.rrd too.
COMPARE_FILES = ("compare.json", "compare.png", "compare.svg", "compare.pdf")
# The series every timeseries.npz holds (runner.timeseries, plus the row spacing).
TIMESERIES_KEYS = ("t", "ref", "p", "pose", "wheel_speed", "torque", "disturbance", "estimate",
                   "inertia", "dt", "stride")
FINISHED = ("ok", "diverged")


class Verdict(NamedTuple):
    """The stored result of a complete folder (`doc`), or None and what is wrong (`problem`)."""

    doc: dict[str, Any] | None
    problem: str | None


class Incomplete(Exception):
    """A run folder that failed the check; the message says which file and why."""


def checksum(doc: Mapping[str, Any]) -> str:
    """The `checksum` of a metrics.json document (any `checksum` key in it is left out)."""
    body = {k: v for k, v in doc.items() if k != "checksum"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def seal(doc: dict[str, Any]) -> dict[str, Any]:
    """`doc` (already JSON-safe: no NaN, plain containers) with its `checksum` set."""
    doc = dict(doc)
    doc["checksum"] = checksum(doc)
    return doc


def expected_files(*, rerun: bool, video: bool) -> tuple[str, ...]:
    """The files, besides metrics.json, that a finished run made with these flags holds."""
    return (SCENARIO, TIMESERIES) + ((RECORDING,) if rerun else ()) + ((VIDEO,) if video else ())


def _refuse_constant(token: str) -> Any:
    raise ValueError(f"non-standard JSON token {token}")


def read_metrics(run_dir: Path) -> dict[str, Any]:
    """metrics.json, parsed and checked against its checksum (Incomplete otherwise)."""
    path = Path(run_dir) / METRICS
    try:
        doc = json.loads(path.read_bytes(), parse_constant=_refuse_constant)
    except FileNotFoundError:
        raise Incomplete(f"{METRICS}: missing") from None
    except (OSError, ValueError) as e:
        raise Incomplete(f"{METRICS}: unreadable ({e})") from None
    if not isinstance(doc, dict):
        raise Incomplete(f"{METRICS}: not a JSON object")
    if "checksum" not in doc:
        raise Incomplete(f"{METRICS}: no checksum (written by an older version, or by hand)")
    if doc["checksum"] != checksum(doc):
        raise Incomplete(f"{METRICS}: its checksum does not match its content (edited or "
                         "damaged)")
    return doc


def _listed(doc: Mapping[str, Any], name: str) -> dict[str, Any]:
    files = doc.get("files")
    entry = files.get(name) if isinstance(files, dict) else None
    if not (isinstance(entry, dict) and isinstance(entry.get("sha256"), str)
            and isinstance(entry.get("bytes"), int)):
        raise Incomplete(f"{name}: not recorded in {METRICS}")
    return entry


def _check_parses(path: Path) -> None:
    """Cheap structural checks of a file whose sha256 already matched."""
    name = path.name
    try:
        if name.endswith(".toml"):
            tomllib.loads(path.read_text(encoding="utf-8"))
        elif name.endswith(".npz"):
            with np.load(path) as z:  # reads the zip directory only
                missing = [k for k in TIMESERIES_KEYS if k not in z.files]
            if missing:
                raise Incomplete(f"{name}: no series {', '.join(missing)}")
        elif name.endswith(".rrd"):
            with open(path, "rb") as f:
                head = f.read(4)
                f.seek(max(0, path.stat().st_size - 64))
                tail = f.read()
            if head != b"RRF2" or b"RRF2FOOT" not in tail:
                raise Incomplete(f"{name}: not a complete rerun recording (header or footer "
                                 "missing)")
        elif name.endswith((".png", ".pdf", ".svg")):
            with open(path, "rb") as f:
                head = f.read(256)
            magic = {".png": b"\x89PNG", ".pdf": b"%PDF"}.get(path.suffix)
            if (head[:4] != magic) if magic else (b"<svg" not in head and b"<?xml" not in head):
                raise Incomplete(f"{name}: not a {path.suffix[1:].upper()} file")
        elif name.endswith(".mp4"):
            with open(path, "rb") as f:
                if f.read(8)[4:] != b"ftyp":
                    raise Incomplete(f"{name}: not an MP4 file")
    except Incomplete:
        raise
    except (OSError, ValueError, tomllib.TOMLDecodeError) as e:
        raise Incomplete(f"{name}: does not parse ({e})") from None


def check_file(run_dir: Path, doc: Mapping[str, Any], name: str) -> None:
    """One listed file: exists, has the recorded size and sha256, parses (Incomplete if not)."""
    entry = _listed(doc, name)
    path = Path(run_dir) / name
    try:
        if not path.is_file():
            raise Incomplete(f"{name}: missing" if not path.exists() else f"{name}: not a file")
        if path.stat().st_size != entry["bytes"]:
            raise Incomplete(f"{name}: {path.stat().st_size} bytes, {entry['bytes']} recorded "
                             "(truncated or replaced)")
        if file_digest(path)["sha256"] != entry["sha256"]:
            raise Incomplete(f"{name}: its sha256 does not match the one recorded")
    except OSError as e:
        raise Incomplete(f"{name}: unreadable ({e})") from None
    _check_parses(path)


def _same_scenario(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def check_run(run_dir: str | Path, scenario: Mapping[str, Any] | None = None, *,
              rerun: bool = True, video: bool = False) -> Verdict:
    """Whether `run_dir` holds a finished run of `scenario` (None: of any scenario) with every
    file `rerun` and `video` ask for. Returns (its metrics.json document, None) or (None, what is
    wrong)."""
    run_dir = Path(run_dir)
    try:
        doc = read_metrics(run_dir)
        if doc.get("status") not in FINISHED:
            raise Incomplete(f"{METRICS}: status {doc.get('status')!r}, not a finished run")
        if scenario is not None:
            asked = json.loads(json.dumps(scenario))  # tuples -> lists, as the file has them
            if not _same_scenario(doc.get("scenario"), asked):
                raise Incomplete(f"{METRICS}: a run of another scenario")
        files = doc.get("files")
        if not isinstance(files, dict):
            raise Incomplete(f"{METRICS}: no files recorded")
        for name in dict.fromkeys([*expected_files(rerun=rerun, video=video), *files]):
            if "/" in name or name.startswith(".") or name == METRICS:
                raise Incomplete(f"{METRICS}: lists {name!r}, not a file of a run")
            check_file(run_dir, doc, name)
    except Incomplete as e:
        return Verdict(None, str(e))
    return Verdict(doc, None)


def read_verified(run_dir: str | Path, name: str) -> bytes:
    """The bytes of one file of a run folder, after checking them against the sha256 its
    metrics.json records (Incomplete if they differ or the document fails its checksum). One
    read: what is returned is what was checked."""
    run_dir = Path(run_dir)
    doc = read_metrics(run_dir)
    entry = _listed(doc, name)
    try:
        data = (run_dir / name).read_bytes()
    except OSError as e:
        raise Incomplete(f"{name}: unreadable ({e})") from None
    if len(data) != entry["bytes"] or hashlib.sha256(data).hexdigest() != entry["sha256"]:
        raise Incomplete(f"{name}: does not match the sha256 recorded in {METRICS}")
    return data


def load_timeseries(run_dir: str | Path) -> Any:
    """A run's timeseries.npz, verified (`read_verified`), as an open NpzFile (use `with`)."""
    data = read_verified(run_dir, TIMESERIES)
    try:
        return np.load(io.BytesIO(data))
    except (OSError, ValueError) as e:
        raise Incomplete(f"{TIMESERIES}: does not parse ({e})") from None
