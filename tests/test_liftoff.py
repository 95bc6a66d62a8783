"""What launches the MuJoCo robot under the paper's disturbance, measured on the first step."""

import pytest

from wmr_mj.liftoff import VARIANTS, first_steps, main
from wmr_mj.params import robot_params, static_wheel_load

LOAD = static_wheel_load(robot_params())


def test_the_launch_comes_from_the_wheel_contact_not_the_hinge_reaction():
    (first,) = first_steps(1)
    # The cos term puts 10 kN m on the left wheel at t = 0. Its floor contact passes about
    # 94 kN of friction with as much normal force, some 800 times the wheel's static load, and
    # the chassis leaves the floor at metres per second.
    assert first.disturbance == (0.0, 1e4)
    assert first.friction[1] == pytest.approx(first.normal[1], rel=1e-3)
    assert 8e4 < first.normal[1] < 1e5 and first.normal[1] > 500 * LOAD
    assert first.vz > 3.0
    # Frictionless drive wheels: the same 10 kN m, its reaction on the chassis about the axle
    # alone. It pitches the chassis (about 0.6 rad/s after a step) and hardly moves it
    # vertically.
    (alone,) = first_steps(1, "frictionless drive wheels")
    assert alone.friction == (0.0, 0.0)
    assert abs(alone.vz) < 0.05 and -1.0 < alone.pitch_rate < -0.3


@pytest.mark.parametrize("variant", [v for v in VARIANTS if "(the model has" in v])
def test_the_launch_does_not_depend_on_the_contact_solver_options(variant):
    (first,) = first_steps(1, variant)
    assert 8e4 < first.normal[1] < 1e5 and first.vz > 3.0


def test_the_script_prints_every_variant(capsys):
    assert main(["--steps", "1"]) == 0
    out = capsys.readouterr().out
    assert all(v.split(" (")[0] in out for v in VARIANTS)
