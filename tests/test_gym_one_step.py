"""The Gymnasium environment's step run as one compiled call of the loop body
(compiled_loop.compile_one_step) against its Python path (WMR_MJ_NO_COMPILE=1): the same
observations, rewards, readings and episode end, to the bit."""

import gymnasium
import numpy as np
import pytest

import wmr_mj  # noqa: F401  (registers the id)
from wmr_mj.compiled_loop import compile_one_step

NOISY = {"accel_noise_std": 0.01, "torque_noise_std": 0.001, "torque_bias": 0.002}


def _episode(monkeypatch, compiled: bool, **kw):
    monkeypatch.setenv("WMR_MJ_NO_COMPILE", "" if compiled else "1")
    env = gymnasium.make("wmr_mj/Tracking-v0", sensors=NOISY, seed=3, **kw)
    u = env.unwrapped
    obs, info = env.reset()
    assert (u._sync is not None) is compiled  # which path the episode took
    rows = [(obs, None, info["obs"], info["ref"])]
    rng = np.random.default_rng(0)
    while True:
        obs, reward, term, trunc, info = env.step(rng.uniform(-0.5, 0.5, 2))
        rows.append((obs, reward, info["obs"], info["ref"], term, trunc, info.get("status"),
                     info.get("reason")))
        if term or trunc:
            env.close()
            return rows, u.plant.obs.as_dict()


@pytest.mark.parametrize("kw", [
    {"plant": "analytic", "duration": 0.3},
    {"plant": "analytic", "duration": 1.0, "divergence": {"max_error": 0.02}},  # too far
    {"plant": "mujoco", "duration": 0.1}])
def test_the_compiled_step_is_the_python_step_to_the_bit(monkeypatch, kw):
    a, b = _episode(monkeypatch, True, **kw), _episode(monkeypatch, False, **kw)
    assert len(a[0]) == len(b[0])
    for ra, rb in zip(a[0], b[0], strict=True):
        assert np.array_equal(ra[0], rb[0]) and ra[1:] == rb[1:]
    assert a[1] == b[1]  # the plant's observation as the episode left it
    if "divergence" in kw:
        assert a[0][-1][4:7] == (True, False, "diverged")


def test_without_compiled_kernels_there_is_no_one_step(monkeypatch):
    monkeypatch.setenv("WMR_MJ_NO_COMPILE", "1")
    u = gymnasium.make("wmr_mj/Tracking-v0", plant="analytic", duration=0.1).unwrapped
    assert compile_one_step(u.plant, u._sensors, u._ref, u._dist, 1.0) is None


def test_the_held_arguments_are_released_with_the_stepper():
    import gc
    import sys

    u = gymnasium.make("wmr_mj/Tracking-v0", plant="analytic", duration=0.2).unwrapped
    u.reset(seed=1)
    table = u._ref  # held as it is (already contiguous float64)
    before = sys.getrefcount(table)
    step = compile_one_step(u.plant, u._sensors, table, u._dist, 1e9)
    assert sys.getrefcount(table) == before + 1  # the compiled form's one reference
    for k in range(100):
        assert step(k, 0.1, 0.1) is None
    assert sys.getrefcount(table) == before + 1  # none taken or dropped per step
    del step
    gc.collect()
    assert sys.getrefcount(table) == before
