"""The data of the paper's fuzzy IN estimator (Sec. 2.3, Table 1): its sets, rules and
membership functions, as a hashable config.

Apart from controllers/inertia.py (the estimators) and controllers/fuzzy_system.py (the
scikit-fuzzy system), which both read it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

SET_NAMES: tuple[str, ...] = ("VS", "S", "M", "L", "VL")
MF_KINDS: dict[str, int] = {"trimf": 3, "trapmf": 4, "gaussmf": 2}  # kind -> number of params
VARIABLES: tuple[str, ...] = ("phi", "INR", "INL")

# Table 1 of the paper: heading set -> (INR set, INL set).
RULES: tuple[tuple[str, str, str], ...] = (
    ("M", "M", "M"),
    ("VS", "VS", "VL"),
    ("S", "S", "L"),
    ("L", "L", "S"),
    ("VL", "VL", "VS"),
)

# One membership function as data: (kind, params), e.g. ("trimf", (a, b, c)).
Mf = tuple[str, tuple[float, ...]]
# The sets of one variable, frozen so the config can key the table cache.
MfTable = tuple[tuple[str, Mf], ...]


def _freeze_mf(table: Any) -> Any:
    """A mapping {set: [kind, params]} as a hashable tuple in VS..VL order.

    Anything that is not shaped like that is passed through unchanged for `check_config` to report
    with its field name (raising here would lose the name).
    """
    if table is None:
        return ()
    if not isinstance(table, Mapping):
        return table
    items = []
    for name, value in table.items():
        if (isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2
                and isinstance(value[1], Sequence) and not isinstance(value[1], str)):
            value = (value[0], tuple(value[1]))
        items.append((name, value))
    order = {n: k for k, n in enumerate(SET_NAMES)}
    items.sort(key=lambda kv: (order.get(kv[0], len(order)), str(kv[0])))
    return tuple(items)


@dataclass(frozen=True)
class FuzzyInertiaConfig:
    """The fuzzy estimator of IN as data (the paper gives the rules, not the shapes or ranges).

    phi_range: universe of the heading input, rad. The heading is wrapped modulo 2*pi into it
        before lookup: it is an angle, and the integrated heading of a run grows without bound
        (a circle run turns many times), so without wrapping every turn after the first would
        saturate at VL. The width must not exceed one turn.
    out_range: universe of INR and INL, kg·m². 0.12 .. 0.36 is the paper's text after its garbled
        Eq. 10. With centroid defuzzification the outputs stay strictly inside it.
    phi_mf, inr_mf, inl_mf: membership functions overriding the defaults, {set: (kind, params)}
        (a Mapping is accepted and frozen). Every set not named is the default: five evenly spaced
        triangles, the end ones half triangles (shoulders) peaking at the range's ends.
    universe_points: samples of each universe (scikit-fuzzy works on sampled mfs). 1001 puts the
        default peaks and crossings on samples, so the sampled triangles are exact.
    table_points: nodes of the compiled lookup table over phi_range. 1025 keeps the default
        peaks (the kinks of the output curve) on nodes and the table within 1.4e-6 of
        scikit-fuzzy; keep (table_points - 1) a multiple of 4 for the same reason.
    """

    phi_range: tuple[float, float] = (-math.pi, math.pi)
    out_range: tuple[float, float] = (0.12, 0.36)
    phi_mf: MfTable = ()
    inr_mf: MfTable = ()
    inl_mf: MfTable = ()
    universe_points: int = 1001
    table_points: int = 1025

    def __post_init__(self) -> None:
        # Freeze the data so a config is hashable (it keys the table cache) whatever form the
        # caller gave it in; validation is check_config's job.
        for name in ("phi_range", "out_range"):
            value = getattr(self, name)
            if isinstance(value, Sequence) and not isinstance(value, str):
                object.__setattr__(self, name, tuple(value))
        for name in ("phi_mf", "inr_mf", "inl_mf"):
            object.__setattr__(self, name, _freeze_mf(getattr(self, name)))


def default_mf(lo: float, hi: float) -> dict[str, Mf]:
    """Five evenly spaced triangles on [lo, hi]; VS and VL are shoulders at the ends.

    A shoulder is trimf [lo, lo, lo + step]: inside the universe it is the same as a full triangle
    centred on the end, which is how MATLAB's Fuzzy Logic Toolbox lays out its default sets.
    """
    step = (hi - lo) / 4.0
    peaks = [lo + k * step for k in range(4)] + [hi]  # hi exactly, not lo + 4 * step
    mf: dict[str, Mf] = {}
    for k, name in enumerate(SET_NAMES):
        left = peaks[k - 1] if k > 0 else lo
        right = peaks[k + 1] if k < 4 else hi
        mf[name] = ("trimf", (left, peaks[k], right))
    return mf


def resolved_mf(cfg: FuzzyInertiaConfig) -> dict[str, dict[str, Mf]]:
    """The membership functions the system uses, {variable: {set: (kind, params)}}."""
    out: dict[str, dict[str, Mf]] = {}
    for var, rng, table in (("phi", cfg.phi_range, cfg.phi_mf), ("INR", cfg.out_range, cfg.inr_mf),
                            ("INL", cfg.out_range, cfg.inl_mf)):
        sets = default_mf(float(rng[0]), float(rng[1]))
        for name, (kind, params) in table:
            sets[name] = (kind, tuple(float(p) for p in params))
        out[var] = sets
    return out
