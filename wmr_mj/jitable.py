"""`jitable`: marks a plain scalar function as callable from compiled kernels.

A component's kernel (docs/api.md, "Fast controllers: the kernel contract") is plain Python that
numba compiles as it is. Functions it calls must be numba-callable too: a function marked here
stays an ordinary Python function (importing this module imports no numba), and wmr_mj/kernels.py
registers every marked function with numba before it compiles a loop body, so that compiled
code calls its compiled form. A kernel may as well call functions decorated with numba.njit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

_MARKED: list[Callable] = []


def jitable(fn: F) -> F:
    """Mark `fn` as callable from compiled code; returns it unchanged."""
    if not any(f is fn for f in _MARKED):
        _MARKED.append(fn)
    return fn


def marked() -> tuple[Callable, ...]:
    """Every function marked so far, in marking order."""
    return tuple(_MARKED)
