"""The Gymnasium environment wmr_mj/Tracking-v0 (wmr_mj/gym_env.py, docs/api.md "Gymnasium")."""

import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import wmr_mj
from wmr_mj.build import make_controller
from wmr_mj.errors import InputError

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "wmr_mj/Tracking-v0"
NOISY = {"accel_noise_std": 0.01, "torque_noise_std": 0.001, "accel_bias": 0.002}


def _drive(env, controller, seed=None):
    """Run one episode with `controller` fed from info; the rows a run's log has (state at the
    start of each step, the torque of that step, the IN it used) and the episode's end."""
    obs, info = env.reset(seed=seed)
    controller.reset()
    states, torques, inertia, ends = [], [], [], []
    while True:
        o = info["obs"]
        states.append((o.t, o.px, o.py, o.x, o.y, o.phi, o.wr, o.wl))
        tau = controller.step(o, info["ref"])
        inertia.append((getattr(controller, "inertia_r", np.nan),
                        getattr(controller, "inertia_l", np.nan)))
        obs, reward, terminated, truncated, info = env.step(np.array(tau))
        assert info["torque"] == tau  # inside the action bound: not clipped
        torques.append(tau)
        ends.append((terminated, truncated))
        if terminated or truncated:
            return np.array(states), np.array(torques), np.array(inertia), ends, info


@pytest.mark.parametrize("plant, duration", [("analytic", 0.5), ("mujoco", 0.3)])
def test_pd_afc_through_step_is_the_run_to_the_bit(plant, duration):
    env = gymnasium.make(ENV_ID, plant=plant, duration=duration, disturbance="feasible",
                         sensors=NOISY, seed=7)
    u = env.unwrapped
    # The built-in controller, built as a run builds it from the environment's scenario.
    ctrl = make_controller(u.scenario, u.params)
    states, torques, inertia, ends, last = _drive(env, ctrl)
    run = wmr_mj.simulate(u.scenario)
    ts = run.timeseries
    n = len(ts["t"])
    assert run.status == "ok" and last["status"] == "ok"
    assert len(torques) == n
    assert ends == [(False, False)] * (n - 1) + [(False, True)]  # truncated at the duration
    assert np.array_equal(states[:, 0], ts["t"])
    assert np.array_equal(states[:, 1:3], ts["p"])
    assert np.array_equal(states[:, 3:6], ts["pose"])
    assert np.array_equal(states[:, 6:8], ts["wheel_speed"])
    assert np.array_equal(torques, ts["torque"])
    assert np.array_equal(inertia, ts["inertia"])
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
        env.step(np.zeros(2))


class _Constant:
    def __init__(self, tau):
        self.tau = tau

    def reset(self):
        pass

    def step(self, o, ref):
        return self.tau


def test_divergence_terminates_at_the_runs_step_with_its_reason():
    kw = {"plant": "analytic", "duration": 1.0, "disturbance": "none",
          "divergence": {"max_error": 0.01}}
    env = gymnasium.make(ENV_ID, **kw)
    *_, ends, info = _drive(env, _Constant((2.0, -1.0)))
    run = wmr_mj.simulate(env.unwrapped.scenario, controller=_Constant((2.0, -1.0)))
    assert run.status == "diverged" and ends[-1] == (True, False)
    assert len(ends) == round(run.diverged_at / 0.001) + 1
    assert (info["status"], info["diverged_at"], info["reason"]) == \
        ("diverged", run.diverged_at, run.reason)


def test_mujocos_divergence_under_the_papers_disturbance_is_the_runs():
    # PD-AFC's torques grow to 1e10 N m before MuJoCo gives up: a bound that clips none.
    env = gymnasium.make(ENV_ID, plant="mujoco", duration=0.05, max_torque=1e300)
    u = env.unwrapped
    *_, ends, info = _drive(env, make_controller(u.scenario, u.params))
    run = wmr_mj.simulate(u.scenario)
    assert run.status == "diverged" and ends[-1] == (True, False)
    assert (info["status"], info["diverged_at"], info["reason"]) == \
        ("diverged", run.diverged_at, run.reason)
    assert "friction" in info["reason"] and "MuJoCo instability" in info["reason"]
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
        env.step(np.zeros(2))


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_passes_gymnasiums_env_checker(plant):
    env = gymnasium.make(ENV_ID, plant=plant, duration=0.05, disturbance="feasible",
                         sensors=NOISY)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # Only its advice on a torque action space in N m and on unbounded observations is left.
    said = {str(w.message) for w in caught}
    assert all("normalized" in m or "infinity" in m for m in said), said


def test_a_seeded_reset_repeats_its_episode_and_another_seed_does_not():
    env = gymnasium.make(ENV_ID, plant="analytic", duration=0.05, disturbance="feasible",
                         sensors=NOISY)
    actions = np.random.default_rng(1).uniform(-3, 3, (50, 2))

    def episode(seed):
        out = [env.reset(seed=seed)[0]]
        out += [env.step(a)[0] for a in actions]
        return np.array(out), env.unwrapped.episode_seed

    a, sa = episode(5)
    b, sb = episode(5)
    c, _ = episode(6)
    assert sa == sb == 5 and np.array_equal(a, b)
    assert not np.array_equal(a[:, 6:], c[:, 6:])  # another seed: other accelerometer noise
    # Unseeded resets follow the last seed given: reproducible, and each another episode.
    env.reset(seed=5)
    s1 = [env.reset()[1]["seed"] for _ in range(2)]
    env.reset(seed=5)
    assert [env.reset()[1]["seed"] for _ in range(2)] == s1 and s1[0] != s1[1]


def test_the_first_reset_uses_the_scenarios_seed():
    env = gymnasium.make(ENV_ID, plant="analytic", duration=0.05, sensors=NOISY, seed=11)
    assert env.reset()[1]["seed"] == 11


def test_observation_reward_and_action_bound():
    env = gymnasium.make(ENV_ID, plant="analytic", duration=0.05, disturbance="feasible",
                         effort_weight=0.5)
    u = env.unwrapped
    # The friction-torque bound plus the largest disturbance torque of the scenario.
    assert u.max_torque == pytest.approx(1.5 * u.friction_torque)
    obs, info = env.reset()
    assert obs.shape == (8,) and np.all(np.abs(obs[:4]) < 1e-12)  # on the path at the start
    obs, reward, *_, info = env.step(np.array([1e6, -1e6]))
    assert info["torque"] == (u.max_torque, -u.max_torque)  # clipped to the Box
    o, ref = info["obs"], info["ref"]
    err = np.hypot(ref[0] - o.px, ref[1] - o.py)
    assert np.hypot(*obs[:2]) == pytest.approx(err, rel=1e-12)
    assert reward == pytest.approx(-err**2 - 0.5 * 2.0, rel=1e-12)
    assert tuple(obs[4:]) == (o.wr, o.wl, o.ar, o.al)


def test_error_rate_is_the_derivative_of_the_body_frame_error():
    env = gymnasium.make(ENV_ID, plant="analytic", duration=0.2, disturbance="none")
    obs = [env.reset()[0]]
    # Smooth torques: a central difference of the error then has only its O(dt^2) error.
    obs += [env.step(np.array([0.5 * np.sin(0.03 * k), -0.3]))[0] for k in range(199)]
    obs = np.array(obs)
    numeric = np.gradient(obs[:, :2], 0.001, axis=0)[5:-5]
    assert np.allclose(numeric, obs[5:-5, 2:4], rtol=1e-3, atol=1e-6)


def test_bad_arguments_name_the_key():
    with pytest.raises(InputError, match="plant"):
        gymnasium.make(ENV_ID, plant="simulink")
    with pytest.raises(InputError, match="max_torque"):
        gymnasium.make(ENV_ID, plant="analytic", duration=0.05, max_torque=0.0)
    env = gymnasium.make(ENV_ID, plant="analytic", duration=0.05)
    with pytest.raises(InputError, match="options.x"):
        env.reset(options={"x": 1})


REGISTRATION = """
import sys
import wmr_mj
print('gymnasium' in sys.modules)
import gymnasium
print('{id}' in gymnasium.registry, 'wmr_mj.gym_env' in sys.modules, 'mujoco' in sys.modules)
print(type(gymnasium.__spec__.loader).__name__)
"""


def test_import_wmr_mj_registers_the_id_without_importing_gymnasium():
    r = subprocess.run([sys.executable, "-c", REGISTRATION.format(id=ENV_ID)],
                       capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    imported, registered, loader = r.stdout.strip().splitlines()
    assert imported == "False"
    # Registered once gymnasium is imported, lazily: neither the environment nor MuJoCo yet.
    assert registered == "True False False"
    assert loader == "SourceFileLoader"  # gymnasium keeps its own loader


def test_with_gymnasium_imported_first_the_id_is_registered_at_once(monkeypatch):
    from wmr_mj import gym_registration

    monkeypatch.delitem(gymnasium.registry, ENV_ID)
    gym_registration.install()
    assert gymnasium.registry[ENV_ID].entry_point == "wmr_mj.gym_env:TrackingEnv"
    assert not any(isinstance(f, gym_registration.RegisterOnImport) for f in sys.meta_path)
