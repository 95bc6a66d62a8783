"""A controller without a kernel called back from the compiled body (wmr_mj/callback.py): the
same bits as the whole body run as Python, whichever way the run ends, its exceptions included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_mj.build import build
from wmr_mj.callback import CallbackSteps
from wmr_mj.compiled_loop import compile_callback
from wmr_mj.loop import run_loop
from wmr_mj.scenario import resolve

_OVER = {"plant": "analytic", "duration": 0.3, "sensors.accel_noise_std": 0.01,
         "sensors.torque_bias": 0.1}


class Boom(Exception):
    pass


class PlainPD:
    """reset() and step(obs, ref) only, with one extra (the others NaN in the log); `fail` is
    an exception it raises at step `at`."""

    def __init__(self, fail: BaseException | None = None, at: int = -1) -> None:
        self.fail, self.at = fail, at

    def reset(self) -> None:
        self.k = 0
        self.estimate_r = 0.0

    def step(self, o, ref):
        if self.k == self.at:
            raise self.fail
        self.k += 1
        self.estimate_r = o.ar - o.tr  # reads the sensed fields: noise and bias
        ur = 4.0 * (ref[0] - o.px) + 2.0 * (ref[2] - o.wr * 0.1)
        ul = 4.0 * (ref[1] - o.py) + 2.0 * (ref[3] - o.wl * 0.1)
        return ur + 0.05 * math.sin(o.phi), ul


def _run(compiled: bool, ctrl: PlainPD):
    parts = build(resolve(overrides=_OVER))
    res = run_loop(parts.plant, ctrl, parts.ref, parts.dist, parts.sensors, parts.n,
                   compiled=compiled)
    return parts, res


def _same(a, b) -> None:
    (pa, ra), (pb, rb) = a, b
    assert (ra.status, ra.steps, ra.diverged_at, ra.reason) == \
        (rb.status, rb.steps, rb.diverged_at, rb.reason)
    assert np.array_equal(ra.log, rb.log, equal_nan=True)
    assert np.array_equal(ra.estimate, rb.estimate, equal_nan=True)
    assert pa.plant.obs.as_dict() == pb.plant.obs.as_dict()
    assert not ra.compiled and not rb.compiled  # the controller ran in Python both times


def test_a_plain_controller_is_called_back_to_the_bit():
    parts = build(resolve(overrides=_OVER))
    steps = compile_callback(parts.plant, PlainPD(), parts.sensors, parts.ref, parts.dist,
                             np.zeros((parts.n, 16)), math.inf)
    assert isinstance(steps, CallbackSteps)
    back, python = _run(True, PlainPD()), _run(False, PlainPD())
    _same(back, python)
    assert back[1].status == "ok"
    log = back[1].log
    assert np.isfinite(log[:, 8:10]).all() and np.isnan(log[:, 12:14]).all()
    assert np.isfinite(back[1].estimate[:-1, 0]).all()
    assert np.isnan(back[1].estimate[:, 1]).all()


def test_a_plain_controller_that_raises_ends_the_run_alike():
    # ValueError: a diverged run dated to its step; KeyboardInterrupt: interrupted; anything
    # else reaches the caller as it is. The failed step's row and plant step never happen.
    for fail, status in ((ValueError("bad"), "diverged"), (KeyboardInterrupt(), "interrupted")):
        back, python = _run(True, PlainPD(fail, 57)), _run(False, PlainPD(fail, 57))
        _same(back, python)
        assert back[1].status == status and back[1].steps == 57
        assert np.isnan(back[1].log[57:]).all() and np.isfinite(back[1].log[:57, :10]).all()
    for compiled in (True, False):
        with pytest.raises(Boom, match="mine"):
            _run(compiled, PlainPD(Boom("mine"), 3))


def test_an_algebraic_plain_controller_runs_the_body_as_python():
    parts = build(resolve(overrides=_OVER))
    ctrl = PlainPD()
    ctrl.needs_response = True
    assert compile_callback(parts.plant, ctrl, parts.sensors, parts.ref, parts.dist,
                            np.zeros((parts.n, 16)), math.inf) is None
