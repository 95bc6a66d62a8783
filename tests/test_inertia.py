"""Tests of wmr_mj.controllers.inertia: the paper's Table 1, the compiled table against
scikit-fuzzy, wrapping, bounds, the constant estimator, scale, and bad scenario input."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest
import skfuzzy as fuzz
from skfuzzy import control as ctrl

from wmr_mj.controllers.fuzzy_system import build_fuzzy_system
from wmr_mj.controllers.inertia import (
    INERTIA_DEFAULTS,
    SET_NAMES,
    TABLE_TOLERANCE,
    ConstantInertia,
    FuzzyInertia,
    FuzzyInertiaConfig,
    InertiaEstimator,
    make_inertia,
    wrap_heading,
)
from wmr_mj.errors import InputError

LO, HI = -math.pi, math.pi
OUT_LO, OUT_HI = 0.12, 0.36

# Table 1 again, written out independently of the module: heading set -> (INR set, INL set).
TABLE1 = {"VS": ("VS", "VL"), "S": ("S", "L"), "M": ("M", "M"), "L": ("L", "S"),
          "VL": ("VL", "VS")}


@pytest.fixture(scope="module")
def fuzzy() -> FuzzyInertia:
    return FuzzyInertia()  # the default config; its table is cached for the whole process


# A small non-default system (trapmf, gaussmf, coarse universes) that builds in a fraction of a
# second.
SMALL_SPEC = {
    "kind": "fuzzy",
    "phi_range": [-3.0, 3.0],
    "out_range": [0.1, 0.3],
    "mf": {
        "phi": {"VS": ["trapmf", [-3.0, -3.0, -2.0, -1.0]], "M": ["gaussmf", [0.0, 0.8]]},
        "INL": {"VL": ["trapmf", [0.22, 0.27, 0.3, 0.3]]},
    },
    "universe_points": 201,
    "table_points": 129,
}


@pytest.fixture(scope="module")
def small() -> FuzzyInertia:
    est = make_inertia(SMALL_SPEC)
    assert isinstance(est, FuzzyInertia)
    return est


def _expected_centroid(out_set: str) -> float:
    """Centroid of a default output set at full activation, on a fine universe of its own."""
    x = np.linspace(OUT_LO, OUT_HI, 24001)
    step = (OUT_HI - OUT_LO) / 4
    k = SET_NAMES.index(out_set)
    peak = OUT_LO + k * step
    mf = fuzz.trimf(x, [max(OUT_LO, peak - step), peak, min(OUT_HI, peak + step)])
    return float(fuzz.defuzz(x, np.fmin(1.0, mf), "centroid"))  # clipped at activation 1


# --- Table 1 ---

@pytest.mark.parametrize("k, phi_set", list(enumerate(SET_NAMES)))
def test_table1_at_each_input_peak(fuzzy: FuzzyInertia, k: int, phi_set: str) -> None:
    # At the peak of one input set every other set is zero, so only that rule fires.
    peak = LO + k * (HI - LO) / 4
    inr_set, inl_set = TABLE1[phi_set]
    inr, inl = fuzzy.estimate(peak)
    assert inr == pytest.approx(_expected_centroid(inr_set), abs=1e-9)
    assert inl == pytest.approx(_expected_centroid(inl_set), abs=1e-9)
    assert fuzzy.reference(peak) == pytest.approx((inr, inl), abs=1e-12)


def test_table1_ordering(fuzzy: FuzzyInertia) -> None:
    peaks = [LO + k * (HI - LO) / 4 for k in range(5)]
    inr, inl = zip(*(fuzzy.estimate(p) for p in peaks), strict=True)
    assert all(a < b for a, b in zip(inr, inr[1:], strict=False))  # INR grows with phi
    assert all(a > b for a, b in zip(inl, inl[1:], strict=False))  # INL falls
    assert inr[2] == pytest.approx(inl[2], abs=1e-12)
    assert inr[2] == pytest.approx(0.5 * (OUT_LO + OUT_HI), abs=1e-9)
    # The shoulders' centroids: a third of a set's half-width inside the range.
    assert inr[0] == pytest.approx(OUT_LO + (OUT_HI - OUT_LO) / 12, abs=1e-9)
    assert inl[0] == pytest.approx(OUT_HI - (OUT_HI - OUT_LO) / 12, abs=1e-9)


def test_system_is_mamdani_with_five_rules() -> None:
    cfg = FuzzyInertiaConfig(universe_points=201)
    sim = build_fuzzy_system(cfg)
    assert isinstance(sim, ctrl.ControlSystemSimulation)
    rules = list(sim.ctrl.rules)
    assert len(rules) == 5
    assert {a.label for a in sim.ctrl.antecedents} == {"phi"}
    assert {c.label for c in sim.ctrl.consequents} == {"INR", "INL"}
    assert all(c.defuzzify_method == "centroid" for c in sim.ctrl.consequents)
    # The rule-order shortcut changes no result: same rules in a stock ControlSystem.
    plain = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        for phi in (-3.0, -1.0, 0.3, 2.0, 3.1):
            for s in (sim, plain):
                s.input["phi"] = phi
                s.compute()
            assert sim.output["INR"] == plain.output["INR"]
            assert sim.output["INL"] == plain.output["INL"]


# --- the compiled table ---

def test_table_matches_scikit_fuzzy(fuzzy: FuzzyInertia) -> None:
    rng = np.random.default_rng(20240611)
    pts = np.concatenate([[LO, HI, LO + 1e-9, HI - 1e-9, 0.0], rng.uniform(LO, HI, 300)])
    err = max(abs(a - b) for p in pts.tolist()
              for a, b in zip(fuzzy.estimate(p), fuzzy.reference(p), strict=True))
    assert err < TABLE_TOLERANCE
    assert fuzzy.table_error_estimate < TABLE_TOLERANCE


def test_table_arrays(fuzzy: FuzzyInertia) -> None:
    cfg = fuzzy.config
    assert fuzzy.table_phi.shape == fuzzy.table_inr.shape == fuzzy.table_inl.shape
    assert len(fuzzy.table_phi) == cfg.table_points
    assert fuzzy.table_phi[0] == LO and fuzzy.table_phi[-1] == HI
    # At the nodes the interpolant is the table itself.
    for k in (0, 1, 300, 512, len(fuzzy.table_phi) - 1):
        phi = float(fuzzy.table_phi[k])
        assert fuzzy.estimate(phi) == pytest.approx(
            (fuzzy.table_inr[k], fuzzy.table_inl[k]), abs=1e-15)


def test_wrapping(fuzzy: FuzzyInertia) -> None:
    rng = np.random.default_rng(7)
    for phi in rng.uniform(LO, HI, 100).tolist():
        base = fuzzy.estimate(phi)
        for turns in (-3, -1, 1, 2, 60):  # 60 turns: a long circle run's integrated heading
            assert fuzzy.estimate(phi + turns * 2 * math.pi) == pytest.approx(base, abs=1e-12)
    # The wrapped value feeds the table: the reference wraps the same way.
    assert fuzzy.reference(4.0) == pytest.approx(fuzzy.estimate(4.0), abs=TABLE_TOLERANCE)


def test_wrap_heading() -> None:
    assert wrap_heading(1.0, LO, HI) == 1.0
    assert wrap_heading(HI, LO, HI) == HI and wrap_heading(LO, LO, HI) == LO  # ends kept
    assert wrap_heading(1.0 + 2 * math.pi, LO, HI) == pytest.approx(1.0, abs=1e-15)
    assert wrap_heading(-1.0 - 4 * math.pi, LO, HI) == pytest.approx(-1.0, abs=1e-14)
    # A range narrower than one turn: the gap goes to the nearer end, in angle.
    assert wrap_heading(3.1413, -3.14, 3.14) == 3.14
    assert wrap_heading(-3.1413, -3.14, 3.14) == -3.14


def test_outputs_within_out_range(fuzzy: FuzzyInertia, small: FuzzyInertia) -> None:
    for est, (lo, hi) in ((fuzzy, (OUT_LO, OUT_HI)), (small, (0.1, 0.3))):
        for table in (est.table_inr, est.table_inl):
            assert lo < table.min() and table.max() < hi
        for phi in np.linspace(-4 * math.pi, 4 * math.pi, 20001).tolist():
            inr, inl = est.estimate(phi)
            assert lo < inr < hi and lo < inl < hi


def test_non_default_shapes(small: FuzzyInertia) -> None:
    # At the nodes the table is scikit-fuzzy's own answer.
    for k in (0, 17, 64, 100, 128):
        phi = float(small.table_phi[k])
        assert small.reference(phi) == pytest.approx(
            (small.table_inr[k], small.table_inl[k]), abs=1e-12)
    # The written-out spec rebuilds the same table (explicit shapes instead of defaults).
    again = make_inertia(small.spec())
    assert isinstance(again, FuzzyInertia)
    np.testing.assert_array_equal(again.table_inr, small.table_inr)
    np.testing.assert_array_equal(again.table_inl, small.table_inl)
    assert small.spec()["mf"]["phi"]["M"] == ["gaussmf", [0.0, 0.8]]


def test_table_cached_per_config(fuzzy: FuzzyInertia) -> None:
    again = make_inertia(dict(INERTIA_DEFAULTS))
    assert isinstance(again, FuzzyInertia)
    assert again.table_inr is fuzzy.table_inr  # same config, no second build
    assert not again.table_inr.flags.writeable


# --- constant estimator and scale ---

def test_constant() -> None:
    one = make_inertia({"kind": "constant", "value": 0.24})
    assert isinstance(one, ConstantInertia)
    assert one.estimate(0.0) == (0.24, 0.24) == one.estimate(123.0)
    pair = make_inertia({"kind": "constant", "value": [0.2, 0.3], "scale": 2.0})
    assert pair.estimate(1.0) == pytest.approx((0.4, 0.6))
    assert pair.scale == 2.0
    assert ConstantInertia(0.1, 0.2).estimate(5.0) == (0.1, 0.2)
    assert make_inertia(pair.spec()).estimate(0.0) == pair.estimate(0.0)
    assert isinstance(one, InertiaEstimator)


def test_scale(fuzzy: FuzzyInertia) -> None:
    scaled = make_inertia({"scale": 1.5})
    assert isinstance(scaled, FuzzyInertia) and scaled.scale == 1.5
    assert isinstance(scaled, InertiaEstimator)
    for phi in (-3.0, -0.7, 0.0, 1.9, 10.0):
        a, b = fuzzy.estimate(phi)
        assert scaled.estimate(phi) == pytest.approx((1.5 * a, 1.5 * b), rel=1e-14)
    assert scaled.reference(1.9) == pytest.approx(
        tuple(1.5 * v for v in fuzzy.reference(1.9)), rel=1e-14)
    np.testing.assert_array_equal(scaled.table_inr, fuzzy.table_inr)  # tables stay unscaled


# --- bad input ---

TRI = ["trimf", [-1.0, 0.0, 1.0]]

BAD = [
    # unknown kind
    ({"kind": "neural"}, "controller.inertia.kind"),
    # unknown key
    ({"kind": "fuzzy", "gain": 1.0}, "controller.inertia.gain"),
    ({"kind": "constant", "value": 0.2, "out_range": [0.1, 0.2]}, "controller.inertia.out_range"),
    ({"mf": {"out": {}}}, "controller.inertia.mf.out"),
    # non-positive inertia
    ({"out_range": [0.0, 0.36]}, "controller.inertia.out_range"),
    ({"out_range": [-0.1, 0.36]}, "controller.inertia.out_range"),
    ({"kind": "constant", "value": 0.0}, "controller.inertia.value"),
    ({"kind": "constant", "value": [0.2, -0.1]}, "controller.inertia.value"),
    ({"kind": "constant", "value": [0.2, 0.2, 0.2]}, "controller.inertia.value"),
    ({"kind": "constant"}, "controller.inertia.value"),
    ({"scale": 0.0}, "controller.inertia.scale"),
    ({"kind": "constant", "value": 0.2, "scale": -1}, "controller.inertia.scale"),
    # out_range low >= high
    ({"out_range": [0.36, 0.12]}, "controller.inertia.out_range"),
    ({"out_range": [0.2, 0.2]}, "controller.inertia.out_range"),
    ({"out_range": [0.2]}, "controller.inertia.out_range"),
    # phi_range low >= high, or wider than one turn
    ({"phi_range": [1.0, -1.0]}, "controller.inertia.phi_range"),
    ({"phi_range": [0.0, 0.0]}, "controller.inertia.phi_range"),
    ({"phi_range": [-4.0, 4.0]}, "controller.inertia.phi_range"),
    ({"phi_range": "wide"}, "controller.inertia.phi_range"),
    # unknown membership-function kind, or a set name outside VS..VL
    ({"mf": {"phi": {"VS": ["sigmf", [0.0, 1.0]]}}}, "controller.inertia.mf.phi.VS"),
    ({"mf": {"INR": {"XL": TRI}}}, "controller.inertia.mf.INR"),
    ({"mf": {"INL": {"medium": TRI}}}, "controller.inertia.mf.INL"),
    ({"mf": {"phi": {"M": "trimf"}}}, "controller.inertia.mf.phi.M"),
    ({"mf": {"phi": ["VS"]}}, "controller.inertia.mf.phi"),
    # wrong number of parameters, or parameters out of order
    ({"mf": {"phi": {"VS": ["trimf", [0.0, 1.0]]}}}, "controller.inertia.mf.phi.VS"),
    ({"mf": {"INR": {"M": ["trapmf", [0.1, 0.2, 0.3]]}}}, "controller.inertia.mf.INR.M"),
    ({"mf": {"INL": {"S": ["gaussmf", [0.2, 0.01, 0.3]]}}}, "controller.inertia.mf.INL.S"),
    ({"mf": {"phi": {"L": ["trimf", [1.0, 0.0, 2.0]]}}}, "controller.inertia.mf.phi.L"),
    ({"mf": {"phi": {"L": ["gaussmf", [1.0, 0.0]]}}}, "controller.inertia.mf.phi.L"),
    # resolutions
    ({"table_points": 3}, "controller.inertia.table_points"),
    ({"universe_points": 100.5}, "controller.inertia.universe_points"),
]


@pytest.mark.parametrize("spec, field", BAD)
def test_bad_input(spec: dict, field: str) -> None:
    with pytest.raises(InputError, match=re.escape(field)) as info:
        make_inertia(spec)
    assert info.value.field == field


def test_bad_input_not_a_table() -> None:
    with pytest.raises(InputError, match="controller.inertia"):
        make_inertia(["fuzzy"])  # type: ignore[arg-type]


def test_sets_that_leave_headings_uncovered() -> None:
    # Every input set on the positive half: at phi = -pi no rule fires and no output exists.
    half = {name: ["trimf", [0.5 * k, 0.5 * k + 0.5, 0.5 * k + 1.0]]
            for k, name in enumerate(SET_NAMES)}
    spec = {"mf": {"phi": half}, "universe_points": 101, "table_points": 9}
    with pytest.raises(InputError, match=re.escape("controller.inertia.mf")):
        make_inertia(spec)


def test_field_prefix_is_the_callers() -> None:
    with pytest.raises(InputError, match=re.escape("runs.3.inertia.kind")):
        make_inertia({"kind": "?"}, field="runs.3.inertia")


def test_coarse_table_warns() -> None:
    # Six nodes cannot follow the centroid curve: the error estimate says so.
    with pytest.warns(RuntimeWarning, match="table error estimate"):
        est = FuzzyInertia(FuzzyInertiaConfig(universe_points=101, table_points=6))
    assert est.table_error_estimate > TABLE_TOLERANCE
