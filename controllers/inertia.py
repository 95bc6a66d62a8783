"""The estimated inertia IN of the AFC inner loop, per wheel: (INR, INL) in kg·m².

This module holds:

- `FuzzyInertiaConfig` (from controllers/fuzzy_config.py): the data of the paper's fuzzy
  estimator (Sec. 2.3, Table 1): heading range, output range, membership-function shapes,
  universe and table resolutions.
- `controllers/fuzzy_system.py` (imported only where a table is computed, or by `reference`):
  that estimator as a real scikit-fuzzy Mamdani system (min implication, max aggregation,
  centroid defuzzification) with the five rules of Table 1. A table found in the disk cache
  means a run never imports scikit-fuzzy (and the matplotlib, networkx and scipy it pulls in:
  about 50 MB).
- `FuzzyInertia`: the same system compiled once into a lookup table, answered by linear
  interpolation (`table_lookup`, plain scalar code that the compiled loop compiles as it is;
  it is asked once per control step, 360,000 times a run).
- `ConstantInertia`: a fixed IN with the same interface (the AFC scheme without fuzzy logic).
- `ModelInertia`: IN = the robot's reduced inertia matrix Mbar (2x2, from its nominal
  parameters) times `scale`: a matrix IN, its off-diagonal given as `coupling`.
- `fuzzy_inertia`, `constant_inertia`, `model_inertia`: the factories of the three kinds,
  registered like any other (wmr_mj/registry.py, `wmr_mj.register_inertia`).
- `make_inertia` / `INERTIA_DEFAULTS`: building an estimator from a scenario table, with every bad
  value reported as `InputError` under its dotted field name.

Scenario table, kind "fuzzy" (every key optional, defaults in INERTIA_DEFAULTS)::

    {"kind": "fuzzy", "scale": 1.0, "phi_range": [-pi, pi], "out_range": [0.12, 0.36],
     "mf": {"phi": {"VS": ["trimf", [a, b, c]], ...}, "INR": {...}, "INL": {...}},
     "universe_points": 1001, "table_points": 1025}

`mf` names only the sets it changes; every set left out is the default evenly spaced triangle.
Shapes: ["trimf", [a, b, c]] (a <= b <= c), ["trapmf", [a, b, c, d]] (a <= b <= c <= d),
["gaussmf", [mean, sigma]] (sigma > 0). Kind "constant": {"kind": "constant", "value": 0.24}
or {"kind": "constant", "value": [inr, inl]}, with an optional "scale". Kind "model":
{"kind": "model", "scale": 1.0} (scale < 2 for the sampled AFC loop to converge).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import shutil
import sys
import warnings
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np

from wmr_mj.controllers import fuzzy_config
from wmr_mj.controllers.fuzzy_config import (  # noqa: F401  (part of this module's interface)
    MF_KINDS,
    RULES,
    SET_NAMES,
    VARIABLES,
    FuzzyInertiaConfig,
    Mf,
    MfTable,
    default_mf,
    resolved_mf,
)
from wmr_mj.errors import MAX_TABLE_POINTS, MAX_UNIVERSE_POINTS, InputError
from wmr_mj.jitable import jitable
from wmr_mj.params import ReducedModel, RobotParams

# The compiled table must reproduce scikit-fuzzy's compute() to this (kg·m²).
TABLE_TOLERANCE = 1e-4

TWO_PI = 2.0 * math.pi
FIELD = "controller.inertia"


def _is_number(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def _check_range(value: Any, field: str, positive: bool, max_width: float | None) -> None:
    allowed = "[low, high], two finite numbers with low < high"
    if positive:
        allowed += " and low > 0 (an inertia)"
    if max_width is not None:
        allowed += " and high - low <= 2*pi (the heading is wrapped modulo one turn)"
    ok = (isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2
          and all(_is_number(v) for v in value) and value[0] < value[1]
          and (not positive or value[0] > 0)
          and (max_width is None or value[1] - value[0] <= max_width))
    if not ok:
        raise InputError(field, list(value) if isinstance(value, tuple) else value, allowed)


def _check_mf_table(table: Any, field: str) -> None:
    if not (isinstance(table, tuple)
            and all(isinstance(item, tuple) and len(item) == 2 for item in table)):
        raise InputError(field, table, "a table {set: [kind, params]}")
    for name, value in table:
        if name not in SET_NAMES:
            raise InputError(field, name, "set names " + ", ".join(SET_NAMES))
        sub = f"{field}.{name}"
        if not (isinstance(value, tuple) and len(value) == 2 and isinstance(value[1], tuple)):
            raise InputError(sub, value, "[kind, [params...]], e.g. [\"trimf\", [a, b, c]]")
        kind, params = value
        if not isinstance(kind, str) or kind not in MF_KINDS:  # a list is not hashable
            raise InputError(sub, kind, "membership function kinds " + ", ".join(MF_KINDS))
        n = MF_KINDS[kind]
        shape = {"trimf": "[a, b, c] with a <= b <= c", "trapmf": "[a, b, c, d] with a <= b <= c "
                 "<= d", "gaussmf": "[mean, sigma] with sigma > 0"}[kind]
        ok = len(params) == n and all(_is_number(p) for p in params)
        if ok and kind == "gaussmf":
            ok = params[1] > 0
        elif ok:
            ok = all(a <= b for a, b in zip(params, params[1:], strict=False))
        if not ok:
            raise InputError(sub, list(params), f"{n} finite numbers for {kind}: {shape}")


def check_config(cfg: FuzzyInertiaConfig, field: str = FIELD) -> None:
    """Raise InputError, named under `field`, for any value the fuzzy estimator cannot use."""
    _check_range(cfg.phi_range, f"{field}.phi_range", positive=False, max_width=TWO_PI + 1e-9)
    _check_range(cfg.out_range, f"{field}.out_range", positive=True, max_width=None)
    for var, table in (("phi", cfg.phi_mf), ("INR", cfg.inr_mf), ("INL", cfg.inl_mf)):
        _check_mf_table(table, f"{field}.mf.{var}")
    # Upper bounds: computing the table costs about table_points x universe_points.
    for name, low, high in (("universe_points", 11, MAX_UNIVERSE_POINTS),
                            ("table_points", 5, MAX_TABLE_POINTS)):
        value = getattr(cfg, name)
        if not (isinstance(value, int) and not isinstance(value, bool) and low <= value <= high):
            raise InputError(f"{field}.{name}", value, f"an integer >= {low} and <= {high}")


def wrap_heading(phi: float, lo: float, hi: float) -> float:
    """The heading phi as an angle in [lo, hi] (hi - lo <= 2*pi).

    A value already inside is kept, so both ends stay reachable (at the default ends -pi and pi,
    the same heading, the paper's table itself jumps from VS to VL). A value outside is reduced
    modulo 2*pi into [lo, lo + 2*pi); if that falls in the gap of a range narrower than one turn,
    it goes to the nearer end (in angle).
    """
    if lo <= phi <= hi:
        return phi
    phi = lo + (phi - lo) % TWO_PI
    if phi > hi:
        phi = lo if phi > 0.5 * (hi + lo + TWO_PI) else hi
    return phi


# Compiled tables per config: (phi, inr, inl, error estimate); building one takes ~1.5 s, so
# they are also kept on disk (_disk_cache_path) for the next process.
_TABLES: dict[FuzzyInertiaConfig, tuple[np.ndarray, np.ndarray, np.ndarray, float]] = {}


def _disk_cache_path(cfg: FuzzyInertiaConfig) -> Path | None:
    """Where the table of `cfg` is kept between processes, or None (WMR_MJ_NO_CACHE set).

    Every process that builds an estimator (each `wmr-mj run`, each batch worker, each test
    process) would otherwise spend ~1.6 s in scikit-fuzzy. The key covers the config, this
    file's source and the library versions, so a stale table is never read.
    """
    if os.environ.get("WMR_MJ_NO_CACHE"):
        return None
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "wmr-mj"
    key = hashlib.sha256(repr((cfg, metadata.version("scikit-fuzzy"), np.__version__)).encode()
                         + Path(__file__).read_bytes()
                         + Path(fuzzy_config.__file__).read_bytes()).hexdigest()[:24]
    return base / f"inertia-table-{key}.npz"


def _load_table(path: Path | None, cfg: FuzzyInertiaConfig
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """The stored table of `cfg`, or None: not stored yet, or damaged (then said, and removed)."""
    if path is None:
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            nodes, inr, inl, err = z["nodes"], z["inr"], z["inl"], float(z["err"])
    except FileNotFoundError:
        return None  # not built yet
    except Exception as e:  # truncated, empty, garbage, unreadable: anything but a table
        first = str(e).split(". ")[0][:120]  # not numpy's advice on loading pickles
        _discard_damaged(path, f"{type(e).__name__}: {first}")
        return None
    arrays = (nodes, inr, inl)
    if not (all(a.shape == (cfg.table_points,) and a.dtype == np.float64 for a in arrays)
            and all(np.isfinite(a).all() for a in arrays) and math.isfinite(err) and err >= 0
            and (np.diff(nodes) > 0).all()):
        _discard_damaged(path, "it does not hold a finite table of the configured size")
        return None
    return nodes, inr, inl, err


def _discard_damaged(path: Path, why: str) -> None:
    """Remove a damaged table (it is then rebuilt) and say so in one line on stderr.

    Moved aside first: of processes that find the same damaged file at once (the workers of a
    batch), only the one whose rename succeeds removes it and says so; all rebuild the table.
    """
    aside = path.with_name(f".{path.name}.{os.getpid()}.damaged")
    try:
        os.rename(path, aside)
    except OSError:
        return  # another process moved it first, or the cache is read-only
    if aside.is_dir():
        shutil.rmtree(aside, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            aside.unlink()
    print(f"wmr-mj: the cached inertia table {path} was damaged ({why}); rebuilding it",
          file=sys.stderr, flush=True)


def _save_table(path: Path | None, nodes: np.ndarray, inr: np.ndarray, inl: np.ndarray,
                err: float) -> None:
    if path is None:
        return
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            np.savez(f, nodes=nodes, inr=inr, inl=inl, err=np.float64(err))
            f.flush()
            os.fsync(f.fileno())  # on disk before the rename: a crash leaves no empty table
        os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the new one
    except OSError:
        pass  # a read-only home only costs the next process the computation
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def _compile(cfg: FuzzyInertiaConfig, field: str) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                             float]:
    cached = _TABLES.get(cfg)
    if cached is not None:
        return cached
    path = _disk_cache_path(cfg)
    stored = _load_table(path, cfg)
    if stored is not None:
        nodes, inr, inl, err = stored
    else:
        nodes, inr, inl, err = _compute_table(cfg, field)
        _save_table(path, nodes, inr, inl, err)
    if err > TABLE_TOLERANCE:
        warnings.warn(f"{field}: inertia table error estimate {err:.2g} kg·m² exceeds "
                      f"{TABLE_TOLERANCE:g}; raise table_points", RuntimeWarning, stacklevel=3)
    for a in (nodes, inr, inl):
        a.setflags(write=False)  # shared by every estimator built from this config
    _TABLES[cfg] = (nodes, inr, inl, err)
    return _TABLES[cfg]


def _compute_table(cfg: FuzzyInertiaConfig, field: str
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The table from scikit-fuzzy's compute() at every node, and its error estimate."""
    from wmr_mj.controllers.fuzzy_system import build_fuzzy_system, compute_in

    sim = build_fuzzy_system(cfg)
    nodes = np.linspace(*cfg.phi_range, cfg.table_points)
    out = np.empty((len(nodes), 2))
    with warnings.catch_warnings():
        # scikit-fuzzy 0.5 calls numpy APIs that numpy 2.4 deprecates, on every compute().
        warnings.simplefilter("ignore", DeprecationWarning)
        # Scalars one by one: array input fails when a consequent term is left unused.
        for k, x in enumerate(nodes.tolist()):
            out[k] = compute_in(sim, x, field)
    inr, inl = out[:, 0].copy(), out[:, 1].copy()
    # A posteriori error, free: the table at half resolution predicts the odd nodes, which are
    # exact. Linear interpolation error scales as step² on smooth pieces (1/4) and as step at a
    # kink between nodes (1/2): report the conservative 1/2 of the half-resolution error.
    m = (len(nodes) - 1) // 2
    err = 0.0
    for y in (inr, inl):
        even, odd = y[0:2 * m + 1:2], y[1:2 * m:2]
        err = max(err, float(np.max(np.abs(0.5 * (even[:-1] + even[1:]) - odd))))
    err *= 0.5
    return nodes, inr, inl, err


@runtime_checkable
class InertiaEstimator(Protocol):
    """What the AFC loop asks: IN per wheel for the current heading."""

    scale: float

    def estimate(self, phi: float) -> tuple[float, float]:
        """(INR, INL) in kg·m² at heading phi (rad, any value: it is an angle)."""
        ...


def _check_scale(scale: Any, field: str) -> float:
    if not (_is_number(scale) and scale > 0):
        raise InputError(f"{field}.scale", scale, "a finite number > 0 (it multiplies an inertia)")
    return float(scale)


@jitable
def table_lookup(phi: float, lo: float, hi: float, gap_mid: float, inv_step: float,
                 i_max: int, segments) -> tuple[float, float]:
    """(INR, INL) at heading phi by linear interpolation in a table of segments (INR at the
    segment's start, its rise, INL at the start, its rise) evenly spaced over [lo, hi].

    Headings outside wrap by 2 pi (wrap_heading, inlined); in a gap between hi and lo + 2 pi
    they take the nearer end. Plain scalar code, compiled by the compiled loop as it is: the
    finiteness check matters there, where int(NaN) would index anywhere instead of raising.
    """
    if not math.isfinite(phi):
        raise ValueError("non-finite heading")
    if not lo <= phi <= hi:
        phi = lo + (phi - lo) % TWO_PI
        if phi > hi:
            phi = lo if phi > gap_mid else hi
    s = (phi - lo) * inv_step
    i = int(s)
    if i > i_max:
        i = i_max
    f = s - i
    seg = segments[i]
    # float(): Python floats from a numpy table too, where the kernel runs as Python (the same
    # values; compiled, a no-op).
    return (float(seg[0]) + float(seg[1]) * f, float(seg[2]) + float(seg[3]) * f)


class FuzzyInertia:
    """The fuzzy estimator compiled to a table over phi_range, times `scale`."""

    def __init__(self, cfg: FuzzyInertiaConfig | None = None, scale: float = 1.0, *,
                 field: str = FIELD) -> None:
        cfg = FuzzyInertiaConfig() if cfg is None else cfg
        check_config(cfg, field)
        self._scale = _check_scale(scale, field)
        self.config = cfg
        self._field = field
        self._sim: Any = None  # the scikit-fuzzy system, built by reference() on demand
        nodes, inr, inl, err = _compile(cfg, field)
        self.table_phi: np.ndarray = nodes
        self.table_inr: np.ndarray = inr  # unscaled: the fuzzy system's own outputs
        self.table_inl: np.ndarray = inl
        self.table_error_estimate: float = err
        # The hot path reads only Python floats and lists: a numpy scalar op costs ~100 ns.
        lo, hi = (float(v) for v in cfg.phi_range)
        self._lo, self._hi = lo, hi
        self._gap_mid = 0.5 * (hi + lo + TWO_PI)
        self._inv_step = (len(nodes) - 1) / (hi - lo)
        self._i_max = len(nodes) - 2
        r = [v * self._scale for v in inr.tolist()]
        lft = [v * self._scale for v in inl.tolist()]
        # One tuple per table segment: (INR at its start, INR rise, INL at its start, INL rise).
        # The rises are the same subtractions the interpolation made per call, done once.
        self._segments = [(r[i], r[i + 1] - r[i], lft[i], lft[i + 1] - lft[i])
                          for i in range(len(r) - 1)]

    @property
    def scale(self) -> float:
        return self._scale

    def estimate(self, phi: float) -> tuple[float, float]:
        """(INR, INL) in kg·m² at heading phi, by linear interpolation in the table.

        NaN or infinite phi raises ValueError.
        """
        return table_lookup(phi, self._lo, self._hi, self._gap_mid, self._inv_step,
                            self._i_max, self._segments)

    @property
    def table(self) -> tuple:
        """table_lookup's arguments after phi, with the segments as a (n, 4) array: what the
        compiled loop passes to the same function."""
        return (self._lo, self._hi, self._gap_mid, self._inv_step, self._i_max,
                np.array(self._segments, dtype=float))

    def reference(self, phi: float) -> tuple[float, float]:
        """(INR, INL) straight from scikit-fuzzy's compute(), wrapped and scaled like estimate.

        Milliseconds a call: for tests and checks, not for the loop.
        """
        from wmr_mj.controllers.fuzzy_system import build_fuzzy_system, compute_in

        if self._sim is None:
            self._sim = build_fuzzy_system(self.config)
        x = wrap_heading(float(phi), *(float(v) for v in self.config.phi_range))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # see _compile
            inr, inl = compute_in(self._sim, x, self._field)
        return inr * self._scale, inl * self._scale

    def spec(self) -> dict[str, Any]:
        """The scenario table that rebuilds this estimator, with every mf written out."""
        cfg = self.config
        return {
            "kind": "fuzzy",
            "scale": self._scale,
            "phi_range": [float(v) for v in cfg.phi_range],
            "out_range": [float(v) for v in cfg.out_range],
            "mf": {var: {name: [kind, list(params)] for name, (kind, params) in sets.items()}
                   for var, sets in resolved_mf(cfg).items()},
            "universe_points": cfg.universe_points,
            "table_points": cfg.table_points,
        }


class ConstantInertia:
    """A fixed IN per wheel, times `scale`."""

    def __init__(self, inr: float, inl: float, scale: float = 1.0, *, field: str = FIELD) -> None:
        for v in (inr, inl):
            if not (_is_number(v) and v > 0):
                raise InputError(f"{field}.value", v, "a finite inertia > 0 kg·m², or a pair")
        self._scale = _check_scale(scale, field)
        self.inr, self.inl = float(inr), float(inl)
        self._value = (self.inr * self._scale, self.inl * self._scale)

    @property
    def scale(self) -> float:
        return self._scale

    def estimate(self, phi: float) -> tuple[float, float]:
        """(INR, INL) in kg·m², whatever the heading."""
        return self._value

    @property
    def table(self) -> tuple:
        """A one-segment table with no rise: table_lookup returns the value at every heading."""
        r, lft = self._value
        return (-math.pi, math.pi, math.pi, 1.0 / TWO_PI, 0, np.array([[r, 0.0, lft, 0.0]]))

    def spec(self) -> dict[str, Any]:
        """The scenario table that rebuilds this estimator."""
        return {"kind": "constant", "scale": self._scale, "value": [self.inr, self.inl]}


class ModelInertia(ConstantInertia):
    """IN = scale x Mbar, the robot's reduced inertia matrix from its nominal parameters
    (wmr_mj.params.ReducedModel): the diagonal per wheel as `estimate` gives it, the
    off-diagonal as `coupling`. With scale = 1 the sampled AFC recursion sees IN Mbar^-1 = 1 in
    both modes (straight and turning) instead of a diagonal IN's ~1.3 and ~0.001; `scale` is a
    deliberate mismatch, and IN Mbar^-1 = scale, stable for 0 < scale < 2."""

    def __init__(self, params: RobotParams, scale: float = 1.0, *, field: str = FIELD) -> None:
        (a, c), _ = ReducedModel(params).M
        super().__init__(a, a, scale, field=field)
        self.coupling = float(c) * self.scale

    @property
    def matrix(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """IN as the 2x2 matrix, kg m^2."""
        (r, lft), x = self._value, self.coupling
        return ((r, x), (x, lft))

    def spec(self) -> dict[str, Any]:
        """The scenario table that rebuilds this estimator (for the same robot)."""
        return {"kind": "model", "scale": self._scale}


# The default scenario table. "mf": {} means every set is the default evenly spaced triangle, laid
# out on whatever ranges the scenario gives (FuzzyInertia.spec() writes the shapes out).
INERTIA_DEFAULTS: dict[str, Any] = {
    "kind": "fuzzy",
    "scale": 1.0,
    "phi_range": [-math.pi, math.pi],
    "out_range": [0.12, 0.36],
    "mf": {},
    "universe_points": FuzzyInertiaConfig.universe_points,
    "table_points": FuzzyInertiaConfig.table_points,
}
# The same, read-only: the default of a factory's `inertia` option (the cascade's).
INERTIA_TABLE: Mapping[str, Any] = MappingProxyType(INERTIA_DEFAULTS)
_NO_MF: Mapping[str, Any] = MappingProxyType({})
_PHI_RANGE = tuple(INERTIA_DEFAULTS["phi_range"])
_OUT_RANGE = tuple(INERTIA_DEFAULTS["out_range"])


def fuzzy_inertia(*, params: RobotParams | None = None, field: str = FIELD, scale: float = 1.0,
                  phi_range: Sequence[float] = _PHI_RANGE,
                  out_range: Sequence[float] = _OUT_RANGE, mf: Mapping[str, Any] = _NO_MF,
                  universe_points: int = FuzzyInertiaConfig.universe_points,
                  table_points: int = FuzzyInertiaConfig.table_points) -> FuzzyInertia:
    """Kind "fuzzy": the paper's fuzzy estimator (see the module docstring for the table)."""
    if not isinstance(mf, Mapping):
        raise InputError(f"{field}.mf", mf, "a table with keys " + ", ".join(VARIABLES))
    for var, table in mf.items():
        if var not in VARIABLES:
            raise InputError(f"{field}.mf.{var}", table, "variables " + ", ".join(VARIABLES))
        if not isinstance(table, Mapping):
            raise InputError(f"{field}.mf.{var}", table, "a table {set: [kind, params]}")
    cfg = FuzzyInertiaConfig(phi_range=phi_range, out_range=out_range, phi_mf=mf.get("phi", {}),
                             inr_mf=mf.get("INR", {}), inl_mf=mf.get("INL", {}),
                             universe_points=universe_points, table_points=table_points)
    return FuzzyInertia(cfg, scale, field=field)


def constant_inertia(*, value: float | Sequence[float], params: RobotParams | None = None,
                     field: str = FIELD, scale: float = 1.0) -> ConstantInertia:
    """Kind "constant": `value` kg m^2 on both wheels, or a pair [INR, INL], times `scale`."""
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != 2:
            raise InputError(f"{field}.value", value, "one inertia or a pair [inr, inl]")
        return ConstantInertia(value[0], value[1], scale, field=field)
    return ConstantInertia(value, value, scale, field=field)


def model_inertia(*, params: RobotParams | None = None, field: str = FIELD,
                  scale: float = 1.0) -> ModelInertia:
    """Kind "model": scale x the reduced inertia matrix of the robot `params` (the paper
    preset if None)."""
    return ModelInertia(RobotParams() if params is None else params, scale, field=field)


def _entry(kind: Any, field: str):
    from wmr_mj.registry import INERTIAS

    if not isinstance(kind, str) or kind not in INERTIAS:  # a list or table is not hashable
        raise InputError(f"{field}.kind", kind, ", ".join(INERTIAS.names()))
    return INERTIAS.get(kind, f"{field}.kind")


def switch_kind(table: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """The scenario's inertia table when its kind changes to `kind`: the keys the new kind
    takes are kept, the others dropped, and the new kind's defaults fill in (the fuzzy
    defaults would be refused by a constant estimator). An unknown kind is left to
    make_inertia to refuse."""
    try:
        entry = _entry(kind, FIELD)
    except InputError:
        return dict(table)
    kept = {k: v for k, v in table.items() if k in entry.options or entry.open}
    kept.pop("kind", None)
    return {"kind": kind, **entry.defaults(), **kept}


def make_inertia(spec: Mapping[str, Any], field: str = FIELD, params: RobotParams | None = None
                 ) -> Any:
    """An estimator from a scenario table (see the module docstring); keys left out take the
    kind's defaults (INERTIA_DEFAULTS for "fuzzy"). Bad input raises InputError named
    `field`.<key>. The kind's factory receives the robot `params` (the paper preset if None)."""
    if not isinstance(spec, Mapping):
        raise InputError(field, spec, "a table with a 'kind' key")
    kind = spec.get("kind", INERTIA_DEFAULTS["kind"])
    entry = _entry(kind, field)
    options = {k: v for k, v in spec.items() if k != "kind"}
    if not entry.open:
        for key, value in options.items():
            if key not in entry.options:
                raise InputError(f"{field}.{key}", value, f"keys for kind {kind!r}: "
                                 + ", ".join(sorted({"kind", *entry.options})))
    for key in entry.required:
        if key not in options:
            raise InputError(f"{field}.{key}", None, f"a value (required by kind {kind!r})")
    kw: dict[str, Any] = {"params": RobotParams() if params is None else params}
    if entry.accepts("field"):
        kw["field"] = field
    return entry.factory(**kw, **options)
