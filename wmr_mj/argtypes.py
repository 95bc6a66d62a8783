"""Command-line value parsers shared by the subcommands: each refuses in the one-line form."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def positive_int(name: str, most: int | None = None) -> Callable[[str], int]:
    """An integer >= 1 (and <= `most`, where given)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = 0
        if v < 1 or (most is not None and v > most):
            allowed = f"an integer 1 ... {most}" if most is not None else "an integer >= 1"
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; allowed: {allowed}")
        return v

    return parse


def positive_float(name: str, most: float | None = None) -> Callable[[str], float]:
    """A finite number > 0 (and <= `most`, where given)."""
    return _float_in(name, most, zero=False)


def non_negative_float(name: str, most: float | None = None) -> Callable[[str], float]:
    """A finite number >= 0 (and <= `most`, where given)."""
    return _float_in(name, most, zero=True)


def _float_in(name: str, most: float | None, zero: bool) -> Callable[[str], float]:
    low = ">= 0" if zero else "> 0"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = -1.0
        top = float("inf") if most is None else most
        if not ((0 <= v if zero else 0 < v) and v < float("inf") and v <= top):
            allowed = (f"a number {low} and <= {most:g}" if most is not None
                       else f"a finite number {low}")
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; allowed: {allowed}")
        return v

    return parse


# What `--full-rate` sets: timeseries.npz keeps every control step, float64 (wmr_mj/runner.py).
FULL_RATE = {"output.timeseries_hz": 0.0}


def add_full_rate(p: argparse.ArgumentParser) -> None:
    """The `--full-rate` flag of run, paper and sweep."""
    p.add_argument("--full-rate", action="store_true",
                   help="timeseries.npz keeps every control step in float64 "
                        "(output.timeseries_hz = 0; default: 25 Hz rows, mostly float32)")
