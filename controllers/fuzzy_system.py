"""The paper's fuzzy IN estimator as a real scikit-fuzzy Mamdani system (Sec. 2.3, Table 1).

Apart from controllers/inertia.py so that a run whose table is in the disk cache never imports
scikit-fuzzy (nor the matplotlib, networkx and scipy it pulls in: about 50 MB of a run's peak
memory). inertia.py imports this module only to compute a table or to answer `reference`; both
read the config from controllers/fuzzy_config.py.
"""

from __future__ import annotations

import numpy as np
import skfuzzy as fuzz
from skfuzzy import control as ctrl
from skfuzzy.control.controlsystem import RuleOrderGenerator

from wmr_mj.controllers.fuzzy_config import RULES, FuzzyInertiaConfig, resolved_mf
from wmr_mj.errors import InputError


class _FixedRulesSystem(ctrl.ControlSystem):
    """A ControlSystem that keeps its rule-order generator instead of building one per access.

    scikit-fuzzy 0.5 makes a new RuleOrderGenerator on every `rules` access, and each one re-sorts
    the rules by composing networkx graphs: about two thirds of compute()'s time. The generator
    itself re-sorts whenever the system's graph object changes (addrule replaces it), so keeping
    it changes no result, only the cost (about 4.3 ms -> 1.5 ms a compute).
    """

    @property
    def rules(self) -> RuleOrderGenerator:
        gen = self.__dict__.get("_rule_order")
        if gen is None:
            gen = self.__dict__["_rule_order"] = RuleOrderGenerator(self)
        return gen


def _mf_values(universe: np.ndarray, kind: str, params: tuple[float, ...]) -> np.ndarray:
    if kind == "gaussmf":
        return fuzz.gaussmf(universe, params[0], params[1])
    return getattr(fuzz, kind)(universe, list(params))


def build_fuzzy_system(cfg: FuzzyInertiaConfig) -> ctrl.ControlSystemSimulation:
    """The paper's fuzzy estimator as a scikit-fuzzy Mamdani system (input "phi", outputs "INR",
    "INL"; min implication, max aggregation, centroid defuzzification; rules of Table 1).

    The input is not wrapped here: feed it a heading inside cfg.phi_range (scikit-fuzzy clips
    inputs outside the universe to its ends).
    """
    mfs = resolved_mf(cfg)
    n = cfg.universe_points
    phi = ctrl.Antecedent(np.linspace(*cfg.phi_range, n), "phi")
    inr = ctrl.Consequent(np.linspace(*cfg.out_range, n), "INR", defuzzify_method="centroid")
    inl = ctrl.Consequent(np.linspace(*cfg.out_range, n), "INL", defuzzify_method="centroid")
    for var in (phi, inr, inl):
        for name, (kind, params) in mfs[var.label].items():
            var[name] = _mf_values(var.universe, kind, params)
    rules = [ctrl.Rule(phi[a], (inr[r], inl[lft]), label=f"phi {a} -> INR {r}, INL {lft}")
             for a, r, lft in RULES]
    return ctrl.ControlSystemSimulation(_FixedRulesSystem(rules))


def compute_in(sim: ctrl.ControlSystemSimulation, phi: float, field: str
               ) -> tuple[float, float]:
    """(INR, INL) of the system at heading phi; a system that gives no output there is bad
    input (InputError under `field`.mf)."""
    sim.input["phi"] = phi
    try:
        sim.compute()
        return float(sim.output["INR"]), float(sim.output["INL"])
    except (KeyError, ValueError, AssertionError) as exc:
        # scikit-fuzzy (lenient) drops an output whose aggregate is empty: no rule fired, or
        # the fired output sets have no area inside out_range.
        raise InputError(f"{field}.mf", f"phi={phi:.6g}",
                         "membership functions under which, at every heading in phi_range, "
                         "some rule fires onto output sets with area inside out_range") from exc
