"""The disturbance table: the paper's sinusoids, the feasible amplitude and the mode projections."""

import numpy as np
import pytest

from wmr_mj.build import build
from wmr_mj.disturbances import DISTURBANCE_DEFAULTS, amplitude, disturbance_table
from wmr_mj.errors import InputError
from wmr_mj.model import friction_bound
from wmr_mj.params import ReducedModel, robot_params
from wmr_mj.scenario import resolve

T = np.arange(0, 7.0, 0.01)


def _spec(**kw):
    return {**DISTURBANCE_DEFAULTS, **kw}


def test_modes_split_the_disturbance_into_the_two_modes_of_the_reduced_model():
    both = disturbance_table(_spec(phase=0.3), T)
    common = disturbance_table(_spec(phase=0.3, mode="common"), T)
    diff = disturbance_table(_spec(phase=0.3, mode="differential"), T)
    np.testing.assert_allclose(common + diff, both, rtol=0, atol=1e-9)
    assert np.array_equal(common[:, 0], common[:, 1])
    assert np.array_equal(diff[:, 0], -diff[:, 1])
    # Each part lies on one eigenvector of Mbar: [1, 1] straight motion, [1, -1] turning.
    (a, c), _ = ReducedModel(robot_params()).M
    mbar = np.array([[a, c], [c, a]])
    straight, turning = ReducedModel(robot_params()).eigen_inertias
    np.testing.assert_allclose(common @ mbar, straight * common, atol=1e-6)
    np.testing.assert_allclose(diff @ mbar, turning * diff, atol=1e-3)
    # [A sin, A cos]: the straight part has amplitude A/sqrt(2) per wheel, as the turning part.
    assert np.abs(common).max() == pytest.approx(1e4 / np.sqrt(2), rel=1e-3)
    assert np.abs(diff).max() == pytest.approx(1e4 / np.sqrt(2), rel=1e-3)


def test_both_is_the_paper_disturbance_bit_for_bit():
    spec = _spec()
    out = disturbance_table(spec, T)
    assert np.array_equal(out[:, 0], 1e4 * np.sin(T)) and np.array_equal(out[:, 1], 1e4 * np.cos(T))


def test_feasible_is_a_fraction_of_the_friction_bound_whatever_the_amplitude():
    p = robot_params()
    bound = friction_bound(p)
    assert amplitude(_spec(name="feasible"), p) == pytest.approx(0.5 * bound)
    out = disturbance_table(_spec(name="feasible", fraction=0.8, amplitude=123.0), T, p)
    np.testing.assert_array_equal(out[:, 1], 0.8 * bound * np.cos(T))
    heavier = robot_params({"m": 50.0})
    assert amplitude(_spec(name="feasible"), heavier) == pytest.approx(
        0.5 * friction_bound(heavier))
    assert friction_bound(heavier) > bound
    with pytest.raises(ValueError):
        disturbance_table(_spec(name="feasible"), T)  # no robot to take the bound from


def test_a_run_gets_the_feasible_table_of_its_robot():
    parts = build(resolve(overrides={"disturbance.name": "feasible", "plant": "analytic",
                                     "duration": 1.0, "robot.m": 40.0}))
    assert np.abs(parts.dist).max() == pytest.approx(0.5 * friction_bound(parts.params))


@pytest.mark.parametrize("key,value,allowed", [
    ("disturbance.mode", "straight", "['both', 'common', 'differential']"),
    ("disturbance.name", "random", "'feasible'"),
    ("disturbance.fraction", -0.5, ">= 0"),
    ("disturbance.fraction", "half", "a finite number"),
])
def test_bad_disturbance_keys_are_refused_naming_the_key(key, value, allowed):
    with pytest.raises(InputError) as e:
        resolve(overrides={key: value})
    msg = str(e.value)
    assert msg.startswith(f"{key}: ") and allowed in msg and "\n" not in msg
