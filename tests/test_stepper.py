"""Stepper: one step of the loop body at a time with the torques given gives the bits of a run
that computed those torques."""

import contextlib

import numpy as np
import pytest

from wmr_mj.build import build
from wmr_mj.loop import run_loop
from wmr_mj.scenario import resolve
from wmr_mj.schema import L_TAU_L, L_TAU_R, LOG_COLUMNS
from wmr_mj.stepper import Stepper


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_the_torques_of_a_run_stepped_again_give_its_bits(plant):
    over = {"plant": plant, "duration": 0.3, "sensors.accel_noise_std": 0.01,
            "disturbance.amplitude": 1.0,
            "trajectory.period": 360.0}
    parts = build(resolve(overrides=over))
    res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                   parts.n)
    assert res.status == "ok"
    again = build(resolve(overrides=over))
    stepper = Stepper(again.plant, again.sensors, again.ref, again.dist)
    with getattr(again.plant, "stepping", contextlib.nullcontext)():
        for tr, tl in res.log[:, [L_TAU_R, L_TAU_L]].tolist():
            assert stepper.step(tr, tl) is None
    cols = [i for i, c in enumerate(LOG_COLUMNS) if not c.startswith("in_")]
    assert np.array_equal(stepper.log[:, cols], res.log[:, cols])
    assert again.plant.obs.as_dict() == parts.plant.obs.as_dict()
    with pytest.raises(IndexError):
        stepper.step(0.0, 0.0)


def test_a_diverging_step_says_why():
    parts = build(resolve(overrides={"plant": "analytic", "duration": 0.01}))
    stepper = Stepper(parts.plant, parts.sensors, parts.ref, parts.dist, max_error=1e-6)
    assert "max_error" in stepper.step(1e3, -1e3)


def test_sensors_apply_on_an_observation_is_the_kernel_on_its_array():
    from wmr_mj.plants.base import Observation
    from wmr_mj.schema import OBS
    from wmr_mj.sensors import Sensors, apply_sensors

    spec = {"accel_noise_std": 0.1, "accel_bias": 0.2, "torque_noise_std": 0.3,
            "torque_bias": 0.4}
    sensors = Sensors(spec, 3, seed=1)
    o = Observation()
    o.load([0.5 * i for i in range(len(OBS))])
    ob = [getattr(o, f) for f in OBS]
    sensors.apply(o, sensors.chunk(0, 3)[1])
    apply_sensors(sensors.constants, sensors.noise, 1, ob)
    assert [getattr(o, f) for f in OBS] == ob and ob[8] != 4.0
