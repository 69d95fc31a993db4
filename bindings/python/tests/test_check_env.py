"""Every registered id passes gymnasium's env checker, with no warnings."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mpg
from conftest import ALL_IDS


def test_every_core_id_is_registered():
    assert ALL_IDS, "the core registers no env"
    for env_id in ALL_IDS:
        spec = gym.spec(env_id)
        assert spec.entry_point == "mpg.envs:MPGEnv"
        assert spec.vector_entry_point == "mpg.envs:MPGVectorEnv"


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env(env_id, no_warnings):
    env = gym.make(env_id)
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_render_modes(env_id, no_warnings):
    env = gym.make(env_id)
    modes = env.unwrapped.metadata["render_modes"]
    env.close()
    if not modes:
        with pytest.raises(mpg.InvalidOptionsError, match="render_mode"):
            gym.make(env_id, render_mode="rgb_array")
        return
    env = gym.make(env_id, render_mode="rgb_array", render_width=64, render_height=48)
    check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0, "a blank frame"
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_spaces_are_finite_float32(env_id):
    env = gym.make(env_id)
    obs_space = env.observation_space
    assert isinstance(obs_space, gym.spaces.Box) and obs_space.dtype == np.float32
    assert np.all(np.isfinite(obs_space.low)) and np.all(np.isfinite(obs_space.high))
    act = env.action_space
    if isinstance(act, gym.spaces.Box):
        assert act.dtype == np.float32
        assert np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))
    else:
        assert isinstance(act, gym.spaces.Discrete)
    env.close()


def test_id_forms():
    first = ALL_IDS[0]
    assert gym.make("mpg:" + first).unwrapped.env_id == first
    unversioned = first[: -len("-v0")]
    with warnings.catch_warnings():
        # gymnasium says it picked the latest version; that is the point.
        warnings.simplefilter("ignore")
        assert gym.make(unversioned).unwrapped.env_id == first
    assert mpg.MPGEnv(unversioned).env_id == first
    env = gym.make("MPG-Maze2D-v0", horizon=5, terminate_on_success=True)
    assert env.unwrapped.horizon == 5
    env.reset(seed=1)
    for _ in range(4):
        assert not env.step(env.action_space.sample())[3]
    assert env.step(env.action_space.sample())[3]
