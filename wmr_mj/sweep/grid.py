"""The grid syntax of `wmr-mj sweep`: `--param KEY=V1,V2,...` axes, their values and ranges, the
run count (before anything is expanded) and each run's folder name.

Values are TOML scalars (numbers, true/false, bare words as strings) or ranges `lo:hi:log:N` /
`lo:hi:lin:N`. The same value syntax is that of `run --set KEY=VALUE` (`parse_assignment`).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from wmr_mj.errors import MAX_RUNS, InputError

_KEY = re.compile(r"[A-Za-z0-9_\-]+(\.[A-Za-z0-9_\-]+)*")


def parse_assignment(item: str, flag: str, allowed: str) -> tuple[str, str]:
    """`KEY=TEXT` with a dotted scenario key, as (key, text); InputError naming `flag`."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or not _KEY.fullmatch(key):
        raise InputError(flag, item, allowed)
    return key, text


def parse_overrides(items: Sequence[str], flag: str = "--set") -> dict[str, Any]:
    """`--set KEY=VALUE` items as scenario overrides (each value a TOML scalar or array, a bare
    word a string)."""
    out: dict[str, Any] = {}
    for item in items:
        key, text = parse_assignment(item, flag, "KEY=VALUE with a dotted scenario key")
        out[key] = parse_scalar(text)
    return out


@dataclass(frozen=True)
class Axis:
    """One swept key and its values, in the order given."""

    key: str
    values: tuple[Any, ...]


def parse_scalar(text: str) -> Any:
    """A TOML value (`1e4`, `true`, `[1, 2, 3]`, `"x"`), else the bare word as a string."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    # `1\nx = 2` parses, but it is not one value: keep the text as it is.
    return doc["v"] if list(doc) == ["v"] else text


def _split_values(text: str) -> list[str]:
    """Split at commas that are not inside brackets, braces or quotes (`kp=[1,1,1],[2,2,2]`)."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _round(v: float) -> float:
    # 12 significant digits: folder names and CSV cells read 0.316227766017, not ...683794, and
    # a range gives the same values on every machine.
    return float(f"{v:.12g}")


def _range_spec(key: str, text: str) -> tuple[str, float, float, int] | None:
    """`lo:hi:log:N` or `lo:hi:lin:N` as (kind, lo, hi, N), checked; None if `text` is no range."""
    parts = text.split(":")
    if len(parts) != 4 or parts[2].strip() not in ("log", "lin"):
        return None
    kind = parts[2].strip()
    allowed = ("lo:hi:log:N with 0 < lo, 0 < hi and an integer N >= 1" if kind == "log"
               else "lo:hi:lin:N with finite lo, hi and an integer N >= 1")
    lo, hi, n = (parse_scalar(p.strip()) for p in (parts[0], parts[1], parts[3]))
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                  for v in (lo, hi))
    if not (numbers and isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise InputError(f"--param {key}", text, allowed)
    if kind == "log" and not (lo > 0 and hi > 0):
        raise InputError(f"--param {key}", text, allowed)
    return kind, lo, hi, n


def _expand_range(kind: str, lo: float, hi: float, n: int) -> list[float]:
    if n == 1:
        return [float(lo)]
    if kind == "lin":
        vals = [lo + (hi - lo) * i / (n - 1) for i in range(n)]
    else:
        a, b = math.log10(lo), math.log10(hi)
        vals = [10 ** (a + (b - a) * i / (n - 1)) for i in range(n)]
    vals[0], vals[-1] = float(lo), float(hi)
    return [_round(v) for v in vals]


def parse_range(key: str, text: str) -> list[float] | None:
    """`lo:hi:log:N` or `lo:hi:lin:N` as N floats, ends included; None if `text` is no range."""
    spec = _range_spec(key, text)
    return None if spec is None else _expand_range(*spec)


def _canonical(v: Any) -> Any:
    """A value as a run sees it: 1 and 1.0 are one number (the scenario holds either alike)."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, list):
        return [_canonical(x) for x in v]
    if isinstance(v, dict):
        return {k: _canonical(x) for k, x in v.items()}
    return v


def parse_param(item: str, max_values: int | None = None) -> Axis:
    """`KEY=V1,V2,...` (each value a TOML scalar or a range) as an Axis.

    With max_values, an axis of more values is refused from its text, before any range is
    expanded (a sweep of more runs than that is refused anyway).
    """
    key, text = parse_assignment(item, "--param", "KEY=V1,V2,... with a dotted scenario key")
    specs: list[tuple[Any, ...]] = []  # (kind, lo, hi, n) for a range, (value,) otherwise
    count = 0
    for part in _split_values(text):
        if not part:
            raise InputError(f"--param {key}", text, "a comma-separated list of values")
        rng = _range_spec(key, part)
        specs.append(rng if rng is not None else (parse_scalar(part),))
        count += rng[3] if rng is not None else 1
    if max_values is not None and count > max_values:
        raise InputError(f"--param {key}", f"{text} ({count} values)",
                         f"at most {max_values} runs in all (--max-runs N allows more)")
    values: list[Any] = []
    for spec in specs:
        values.extend(_expand_range(*spec) if len(spec) == 4 else spec)
    canon = [json.dumps(_canonical(v), sort_keys=True) for v in values]
    if len(set(canon)) != len(canon):
        # Two equal values would be two identical runs writing one folder.
        raise InputError(f"--param {key}", text, "distinct values (1 and 1.0 are one value)")
    return Axis(key, tuple(values))


def count_runs(axes: Sequence[Axis], repeats: int) -> int:
    """The number of runs of the grid, without making it."""
    return math.prod(len(a.values) for a in axes) * repeats


def check_run_count(axes: Sequence[Axis], repeats: int, max_runs: int = MAX_RUNS) -> int:
    """The grid's run count, or InputError beyond max_runs (before any scenario is resolved)."""
    n = count_runs(axes, repeats)
    if n > max_runs:
        sizes = " x ".join(str(len(a.values)) for a in axes)
        raise InputError("sweep", f"{n} runs ({sizes} values, {repeats} repeat(s))",
                         f"at most {max_runs} runs (--max-runs N allows more)")
    return n


def merge_axes(study_axes: Sequence[Axis], params: Sequence[Axis]) -> list[Axis]:
    """The study's axes with `--param` ones replacing those of the same key, then the rest."""
    seen: set[str] = set()
    for a in params:
        if a.key in seen:
            raise InputError("--param", a.key, "each key once (list its values after one '=')")
        seen.add(a.key)
    by_key = {a.key: a for a in params}
    axes = [by_key.pop(a.key, a) for a in study_axes]
    axes += [a for a in params if a.key in by_key]
    if not axes:
        raise InputError("--param", None, "at least one KEY=V1,V2,... (or --study NAME)")
    return axes


def format_value(v: Any) -> str:
    """A value as a CSV cell and in folder names: TOML spelling for booleans, repr for floats."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def run_name(values: dict[str, Any], repeat: int) -> str:
    """The run's folder name, readable and unique: `disturbance.amplitude=0.1_plant=mujoco_r0`.

    Names come from the values only (not the grid position), so adding a value to an axis does not
    rename, and so re-run, the runs already done. A hash is added where the readable form could
    collide (characters replaced, or too long).
    """
    parts, exact = [], True
    for k, v in values.items():
        text = format_value(v)
        safe = re.sub(r"[^A-Za-z0-9.+\-]", "~", text)
        exact = exact and safe == text
        parts.append(f"{k}={safe}")
    name = "_".join([*parts, f"r{repeat}"])
    if not exact or len(name) > 150:
        digest = hashlib.sha1(json.dumps([values, repeat], sort_keys=True).encode()).hexdigest()
        name = f"{name[:120]}_{digest[:10]}"
    return name
