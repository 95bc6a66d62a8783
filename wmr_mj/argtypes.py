"""Command-line value parsers shared by the subcommands: each refuses in the one-line form."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def positive_int(name: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = 0
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; allowed: an integer >= 1")
        return v

    return parse


def positive_float(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = 0.0
        if not 0 < v < float("inf"):
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; allowed: a number > 0")
        return v

    return parse
