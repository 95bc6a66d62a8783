"""Checks of scenario values shared by the modules that own a table (wmr_mj/scenario.py, the
controllers, the disturbances): each refuses in the one-line form of InputError."""

from __future__ import annotations

from typing import Any

from wmr_mj.errors import MAX_MAGNITUDE, InputError, within


def fmt(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def number(sc: dict[str, Any], key: str, lo: float | None = None, lo_open: bool = True,
           integer: bool = False, note: str = "", hi: float = MAX_MAGNITUDE) -> None:
    """The value at dotted `key` of `sc`: a finite number within ±hi, above lo if given."""
    node: Any = sc
    for part in key.split("."):
        node = node[part]
    ok = within(node, hi)
    if ok and integer:
        ok = isinstance(node, int) or float(node).is_integer()
    if ok and lo is not None:
        ok = node > lo if lo_open else node >= lo
    if not ok:
        kind = "an integer" if integer else "a finite number"
        if lo is None:
            bound = f" within ±{fmt(hi)}"
        else:
            bound = f" {'>' if lo_open else '>='} {fmt(lo)} and <= {fmt(hi)}"
        raise InputError(key, node, f"{kind}{bound}{note}")


def choice(value: Any, key: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InputError(key, value, f"one of {list(allowed)}")


def zero_or_at_least(value: Any, key: str, lo: float, unit: str) -> None:
    """A small positive value that divides (a time, a rate) is refused: 0 or at least lo."""
    if 0 < value < lo:
        raise InputError(key, value, f"0, or a number >= {lo:g} and <= {MAX_MAGNITUDE:g}{unit}")
