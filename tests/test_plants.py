import math

import numpy as np
import pytest

from wmr_mj.params import robot_params
from wmr_mj.plants.analytic import AnalyticPlant
from wmr_mj.plants.mujoco_plant import MujocoPlant
from wmr_mj.validate import PROFILES, run_validation

P = robot_params()


def test_straight_line_under_equal_torques_matches_the_closed_form():
    plant = AnalyticPlant(P, dt=0.01)
    tau, T = 0.2, 5.0
    for _ in range(int(T / 0.01)):
        plant.step(tau, tau, 0.0, 0.0)
    a = 2 * tau / P.r / (P.m + 2 * P.Iw / P.r**2)
    o = plant.obs
    assert o.x == pytest.approx(0.5 * a * T**2, rel=1e-9)
    assert o.y == pytest.approx(0.0, abs=1e-12) and o.phi == pytest.approx(0.0, abs=1e-12)
    assert o.ar == pytest.approx(a / P.r, rel=1e-9)


def test_pure_spin_under_opposite_torques_matches_the_closed_form():
    p = robot_params({"d": 0.0})  # with d = 0 the spin does not push A forward
    plant = AnalyticPlant(p, dt=0.01)
    tau, T = 1.0, 4.0
    for _ in range(int(T / 0.01)):
        plant.step(tau, -tau, 0.0, 0.0)
    wdot = p.b * 2 * tau / p.r / (p.I + 2 * p.Iw * p.b**2 / p.r**2)
    assert plant.obs.phi == pytest.approx(0.5 * wdot * T**2, rel=1e-9)
    assert math.hypot(plant.obs.x, plant.obs.y) < 1e-12


def test_ode3_is_third_order():
    """Halving the step cuts the error about 8x. Constant torques (a held input would be first
    order), turning hard so that the Coriolis coupling and the pose kinematics are nonlinear."""
    def final(dt):
        plant = AnalyticPlant(P, dt=dt)
        plant.reset(0.0, 0.0, 0.0, 5.0, 5.0)
        for _ in range(int(round(4.0 / dt))):
            plant.step(20.0, -20.0, 0.0, 0.0)
        return np.array(plant.state)

    ref = final(0.0005)
    e1 = np.abs(final(0.02) - ref).max()
    e2 = np.abs(final(0.01) - ref).max()
    assert 6.0 < e1 / e2 < 10.0


def test_torque_sensor_does_not_see_the_disturbance():
    for plant in (MujocoPlant(P), AnalyticPlant(P)):
        plant.step(0.5, 0.25, 3.0, -2.0)
        assert (plant.obs.tr, plant.obs.tl) == pytest.approx((0.5, 0.25))


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_plants_agree_in_open_loop(profile):
    res = run_validation(P, profile, duration=20.0, tol=0.01)
    if res.judged_on == "heading":
        frac = res.max_heading_deviation / res.angle_turned
    else:
        frac = res.max_deviation / res.distance
    print(f"{profile}: deviation {frac:.3%} of what it is judged on (tol 1%)")
    assert res.ok, res.to_json()
    assert "health" not in res.plants["mujoco"]


def test_plants_agree_on_a_csv_profile(tmp_path):
    f = tmp_path / "prof.csv"
    f.write_text("t,tau_r,tau_l\n0,0.2,0.2\n5,0.3,0.15\n10,0.1,0.25\n20,0,0\n")
    res = run_validation(P, str(f), tol=0.01)
    assert res.duration == 20.0
    assert res.ok, res.to_json()


def test_mujoco_robot_stays_upright_for_60_s_of_the_sine_profile():
    plant = MujocoPlant(P)
    for k in range(60000):
        plant.step(*PROFILES["sine"](k * 0.001), 0.0, 0.0)
        if k % 1000 == 0:
            assert plant.health() is None
    up = plant.data.xmat[plant.model.body("chassis").id].reshape(3, 3)[:, 2]
    assert up[2] > 0.99
    assert plant.data.ncon == 3  # on its three wheels, nothing else touching
    assert plant.obs.is_finite()


def test_reset_places_the_robot_and_its_speeds():
    for plant in (MujocoPlant(P), AnalyticPlant(P)):
        plant.reset(1.0, 2.0, 0.5, 3.0, 3.0)
        o = plant.obs
        assert (o.x, o.y, o.phi) == pytest.approx((1.0, 2.0, 0.5), abs=1e-9)
        assert (o.wr, o.wl) == pytest.approx((3.0, 3.0))
        assert o.px == pytest.approx(1.0 + P.d * math.cos(0.5))


def test_measured_wheel_speeds_are_those_after_the_step_on_both_plants():
    """Speed, acceleration and pose all belong to the end of the step just taken: the speed
    reported after a step is the one before it plus dt times the step's measured acceleration
    (MuJoCo's jointvel sensor would still give the speed the step started from)."""
    for plant in (MujocoPlant(P), AnalyticPlant(P)):
        o = plant.obs
        for k in range(5):
            before = (o.wr, o.wl)
            plant.step(2.0 + k, -1.0, 0.5, 0.0)
            assert (o.wr, o.wl) == pytest.approx(
                (before[0] + plant.dt * o.ar, before[1] + plant.dt * o.al), rel=1e-9, abs=1e-12)
            assert o.wr != before[0]
        if isinstance(plant, MujocoPlant):
            qvel = plant.data.qvel
            assert (o.wr, o.wl) == (qvel[plant._vr], qvel[plant._vl])
