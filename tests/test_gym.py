"""The Gymnasium environment ``neurotrack/Tracking-v0`` (issue 14, item 4)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import neurotrack as nt  # noqa: E402
from neurotrack.control.protocol import Estimate, ReferenceState  # noqa: E402
from neurotrack.errors import InputError, RunError  # noqa: E402
from neurotrack.gym import ACTIONS, ENV_ID, TrackingEnv  # noqa: E402
from neurotrack.simulate import SimulationError  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PRESETS = Path(nt.__file__).resolve().parent / "presets"


def _short(duration=1.0, **overrides):
    return nt.load_scenario("report", overrides={"sim.duration": duration, **overrides})


def _episode(env, seed, actions):
    """Observations, rewards and flags of an episode driven by ``actions`` (cycled)."""
    obs, _ = env.reset(seed=seed)
    seen, rewards = [obs], []
    i = 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(actions[i % len(actions)])
        seen.append(obs)
        rewards.append(reward)
        i += 1
        if terminated or truncated:
            return np.array(seen), np.array(rewards)


@pytest.mark.parametrize("action", ACTIONS)
def test_check_env_passes(action):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, scenario=_short(0.5), action=action, render_mode="rgb_array")
    check_env(env.unwrapped)


def test_same_seed_same_run_other_seed_other_run():
    env = TrackingEnv(_short(0.5, **{"controller.rate": 20.0}))
    actions = np.random.default_rng(0).uniform(env.action_space.low, env.action_space.high, (7, 2))
    obs_a, rew_a = _episode(env, 11, actions)
    obs_b, rew_b = _episode(env, 11, actions)
    obs_c, _ = _episode(env, 12, actions)
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    # The seed reaches the noise streams: another seed gives another estimate.
    assert not np.array_equal(obs_a, obs_c)


def test_truncated_at_duration_after_one_step_per_control_period():
    # dt = 0.01 s, 20 Hz: an update every 5 steps; 1 s = 100 steps, updates at 0, 5, …, 100.
    scenario = _short(1.0, **{"controller.rate": 20.0})
    env = TrackingEnv(scenario)
    env.reset(seed=1)
    flags, times = [], []
    while True:
        _, _, terminated, truncated, info = env.step(np.array([0.5, 0.25]))
        flags.append((terminated, truncated))
        times.append(info["t"])
        if terminated or truncated:
            break
    assert len(flags) == 100 // 5 + 1
    assert flags[-1] == (False, True) and not any(any(f) for f in flags[:-1])
    assert info["reason"] == "duration"
    assert times[:-1] == pytest.approx([0.05 * (i + 1) for i in range(20)])
    assert times[-1] == pytest.approx(scenario.sim.duration)
    assert env.result().data.shape[0] == 101
    with pytest.raises(RunError, match="reset"):
        env.step(np.array([0.5, 0.25]))


def test_terminated_on_divergence():
    env = TrackingEnv(_short(1.0))
    env.reset(seed=1)
    # 1e308 m/s through the torque law (m r C4 / 2 = 25) overflows the torque: the state
    # becomes non-finite on the next plant step.
    _, _, terminated, truncated, info = env.step(np.array([1e308, 0.0]))
    assert terminated and not truncated and info["reason"] == "diverged"
    # The same command diverges neurotrack.simulate's run.
    with pytest.raises(SimulationError, match="diverged"):
        nt.simulate(_short(1.0), controller=_Constant(1e308, 0.0))


class _Constant:
    """A Python controller that always commands (v, ω) with zero rates."""

    def __init__(self, v, w):
        self.v, self.w = v, w

    def reset(self, scenario):
        pass

    def command(self, t, estimate, reference):
        return (self.v, self.w, 0.0, 0.0)


def test_reward_and_observation_follow_their_formulas():
    w_th, lam = 2.5, 0.1
    env = TrackingEnv(
        _short(0.5, **{"controller.rate": 20.0}), heading_weight=w_th, effort_weight=lam
    )
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(1)
    steps = []
    while True:
        new, reward, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, 2))
        steps.append((obs, new, reward, info))
        obs = new
        if terminated or truncated:
            break
    res = env.result()
    dt = res.scenario.sim.dt
    for j, (before, after, reward, info) in enumerate(steps):
        # The observation at update j (row 5j, logged once its command ran), from the log's
        # estimate and reference with report eq. (33) written out here.
        row = 5 * j
        xh, yh, th = res["x_hat"][row], res["y_hat"][row], res["theta_hat"][row]
        dx, dy = res["x_ref"][row] - xh, res["y_ref"][row] - yh
        e_th = (res["theta_ref"][row] - th + math.pi) % (2 * math.pi) - math.pi
        expected = [
            math.cos(th) * dx + math.sin(th) * dy,
            -math.sin(th) * dx + math.cos(th) * dy,
            e_th,
            res["v_hat"][row],
            res["omega_hat"][row],
            res["v_ref"][row],
            res["omega_ref"][row],
        ]
        assert before == pytest.approx(expected, rel=1e-12, abs=1e-12)
        # The effort of the steps this action drove, from the applied torques of the log.
        rows = slice(row, min(row + 5, res.data.shape[0]))
        effort = float(np.sum(res["tau_r"][rows] ** 2 + res["tau_l"][rows] ** 2) * dt)
        assert info["effort"] == pytest.approx(effort, rel=1e-12)
        cost = after[0] ** 2 + after[1] ** 2 + w_th * after[2] ** 2
        assert reward == pytest.approx(-cost - lam * effort, rel=1e-12, abs=1e-15)


def test_torque_action_applies_the_torques():
    env = TrackingEnv(_short(0.2), action="torques")
    env.reset(seed=2)
    torques = np.random.default_rng(3).uniform(-2.0, 2.0, (20, 2))
    for tau in torques:
        env.step(tau)
    res = env.result()
    applied = np.column_stack([res["tau_r"], res["tau_l"]])
    np.testing.assert_allclose(applied, torques, rtol=1e-12, atol=1e-12)


def test_render_is_an_rgb_image_of_the_run():
    env = TrackingEnv(_short(1.0), render_mode="rgb_array")
    env.reset(seed=1)
    first = env.render()
    for _ in range(50):
        env.step(np.array([1.0, 1.0]))
    later = env.render()
    for image in (first, later):
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    assert first.shape == later.shape and not np.array_equal(first, later)
    assert TrackingEnv(_short(1.0)).render() is None


@pytest.mark.parametrize("source", ["report", PRESETS / "line.toml", "object"])
def test_built_from_any_scenario(source):
    scenario = _short(0.3) if source == "object" else source
    env = gymnasium.make(ENV_ID, scenario=scenario)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (7,) and obs.dtype == np.float64
    expected = _short(0.3) if source == "object" else nt.load_scenario(source)
    assert env.unwrapped.result().scenario.name == expected.name


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action": "wheels"}, "action 'wheels' is not one of"),
        ({"render_mode": "human"}, "render_mode 'human'"),
        ({"max_speed": -1.0}, "max_speed must be"),
    ],
)
def test_bad_options_are_refused(kwargs, message):
    with pytest.raises(InputError, match=message):
        TrackingEnv(_short(0.3), **kwargs)


def test_torques_need_an_update_every_step_and_kinematic_is_refused():
    with pytest.raises(InputError, match="every sim step"):
        TrackingEnv(_short(0.3, **{"controller.rate": 20.0}), action="torques")
    with pytest.raises(InputError, match="dynamic"):
        TrackingEnv(_short(0.3, **{"sim.mode": "kinematic", "estimator.kind": "oracle"}))


@pytest.mark.parametrize("seed", [-1, 2**62, 1.5])
def test_a_seed_outside_sim_seeds_range_is_refused(seed):
    with pytest.raises(InputError, match=r"seed must be an integer in \[0, 2\*\*62\)"):
        TrackingEnv(_short(0.3)).reset(seed=seed)


def test_non_finite_or_misshapen_action_is_refused():
    env = TrackingEnv(_short(0.3))
    env.reset(seed=0)
    for bad in (np.array([math.nan, 0.0]), np.array([1.0, 2.0, 3.0])):
        with pytest.raises(InputError, match="2 finite numbers"):
            env.step(bad)


def _example():
    spec = importlib.util.spec_from_file_location(
        "gym_bioinspired", EXAMPLES / "gym_bioinspired.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("rate", [None, 20.0])
def test_example_policy_has_the_compiled_laws_metrics(rate):
    overrides = {"controller.kind": "bioinspired"}
    if rate is not None:
        overrides["controller.rate"] = rate
    scenario = _short(3.0, **overrides)
    mine = _example().run_policy(scenario).metrics()
    compiled = nt.simulate(scenario).metrics()
    assert mine.keys() == compiled.keys()
    for name, value in compiled.items():
        # Bit for bit: the same kernels on the same numbers in the same order.
        assert mine[name] == value or (math.isnan(mine[name]) and math.isnan(value)), name


class _Law:
    """A Python controller with a command that depends on the estimate (for the log test)."""

    def reset(self, scenario):
        pass

    def command(self, t, estimate, reference):
        return (reference.v + 0.3 * math.sin(t), reference.omega - 0.2 * estimate.omega, 0.1, -0.2)


@pytest.mark.parametrize("rate", [None, 20.0])
def test_env_run_is_simulates_run_with_the_same_commands(rate):
    # The environment runs the same compiled loop: a policy giving a Python controller's
    # commands records simulate()'s log, every column, bit for bit.
    overrides = {} if rate is None else {"controller.rate": rate}
    scenario = _short(1.0, **overrides)
    env = TrackingEnv(scenario, action="command")
    law = _Law()
    env.reset(seed=scenario.sim.seed)
    while True:
        t = env.unwrapped.result().data.shape[0] * scenario.sim.dt
        est = Estimate(*env.estimate)
        ref = ReferenceState(*env.reference)
        *_, terminated, truncated, _ = env.step(np.array(law.command(t, est, ref)))
        if terminated or truncated:
            break
    expected = nt.simulate(scenario, controller=_Law()).data
    assert np.array_equal(env.result().data, expected, equal_nan=True)


def test_reset_without_seed_uses_the_scenarios_seed_first():
    scenario = _short(0.3)
    env = TrackingEnv(scenario)
    first, info = env.reset()
    assert info["seed"] == scenario.sim.seed
    again, _ = env.reset(seed=scenario.sim.seed)
    assert np.array_equal(first, again)
    _, info = env.reset()
    assert info["seed"] != scenario.sim.seed


def test_terminated_when_the_mujoco_robot_tips_over():
    pytest.importorskip("mujoco")
    scenario = nt.load_scenario("mujoco_report", overrides={"sim.duration": 3.0})
    env = TrackingEnv(scenario)
    env.reset(seed=0)
    # Spinning at 10⁴ rad/s (no torque limit) lifts the robot about its axle.
    while True:
        _, _, terminated, truncated, info = env.step(np.array([0.0, 1e4]))
        if terminated or truncated:
            break
    assert terminated and not truncated and info["reason"] == "tipped"
    with pytest.raises(SimulationError, match="tipped over"):
        nt.simulate(scenario, controller=_Constant(0.0, 1e4))
