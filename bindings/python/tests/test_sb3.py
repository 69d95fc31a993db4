"""Stable-Baselines3 conventions: the rules of SB3's env checker asserted directly (SB3 needs
PyTorch, which the core test stage does not install), the SB3 VecEnv adapter, and SB3's own
checker where SB3 is installed (the torch stage: run_tests.sh --torch)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import mpg
from mpg.wrappers import SB3VecEnv
from conftest import ALL_IDS, box_action, need


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_checker_rules(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=0)
    assert isinstance(obs, np.ndarray) and obs.shape == env.observation_space.shape
    assert np.can_cast(obs.dtype, env.observation_space.dtype)
    assert env.observation_space.contains(obs) and isinstance(info, dict)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(box_action(env, rng))
        # np.float32 and np.bool_ fail SB3's isinstance checks.
        assert type(reward) is float
        assert type(terminated) is bool and type(truncated) is bool
        assert env.observation_space.contains(obs) and not np.isnan(obs).any()
        assert type(info["success"]) is float and type(info["is_success"]) is bool
    space = env.action_space
    if isinstance(space, gym.spaces.Box):
        assert space.dtype == np.float32
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        # SB3 warns unless the action box is symmetric and normalised.
        assert np.all(space.low == -1) and np.all(space.high == 1), (space.low, space.high)
    env.close()


def test_sb3_vec_env_adapter():
    venv = SB3VecEnv("MPG-GridCorners-TopRight-v0", num_envs=2, horizon=2)
    assert venv.num_envs == 2 and isinstance(venv.action_space, gym.spaces.Discrete)
    assert venv.seed(4) == [4, 5]
    obs = venv.reset()
    assert obs.shape == (2, 3)
    single = gym.make("MPG-GridCorners-TopRight-v0", horizon=2)
    np.testing.assert_array_equal(obs[1], single.reset(seed=5)[0])
    obs, rew, dones, infos = venv.step(np.array([0, 1]))
    assert rew.dtype == np.float32 and dones.dtype == np.bool_ and not dones.any()
    assert isinstance(infos, list) and len(infos) == 2
    assert infos[0]["TimeLimit.truncated"] is False
    obs, rew, dones, infos = venv.step(np.array([0, 1]))
    assert dones.all()
    for i in range(2):
        term_obs = infos[i]["terminal_observation"]
        assert term_obs.shape == (3,)
        assert infos[i]["TimeLimit.truncated"] is True
        assert "is_success" in infos[i] and "is_success" in venv.reset_infos[i]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    assert venv.get_attr("num_envs") == [2, 2]
    venv.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_check_env(env_id):
    check_env = need("stable_baselines3.common.env_checker").check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(env_id).unwrapped, warn=True)
    assert not [str(w.message) for w in caught]


def test_sb3_sees_a_vec_env():
    VecEnv = need("stable_baselines3.common.vec_env").VecEnv
    assert isinstance(SB3VecEnv("MPG-Maze2D-v0", num_envs=2), VecEnv)
