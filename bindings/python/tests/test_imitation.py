"""mpg.RewardModel as imitation's RewardFn inside imitation's own RewardVecEnvWrapper (the torch
stage installs imitation 1.0.1 with --no-deps: its metadata pins gymnasium~=0.29 and SB3~=2.2,
but the reward wrapper imports only numpy, torch and SB3)."""

import numpy as np
import pytest

import mpg
from mpg import datasets
from mpg.wrappers import SB3VecEnv
from conftest import need

GRID = "MPG-GridCorners-BottomLeft-v0"
SMALL = dict(hidden=16, lstm_hidden=8, demo_len=8, batch_size=16)


@pytest.fixture(scope="module")
def model():
    target = datasets.generate(GRID, episodes=2, seed=0)
    pool = [datasets.generate("MPG-GridCorners-TopRight-v0", episodes=3, seed=0)]
    m = mpg.RewardModel("mpg", GRID, target=target, pool=pool, seed=0, **SMALL)
    m.pretrain(5)
    return m


def test_reward_vec_env_wrapper_scores_with_the_model(model):
    RewardVecEnvWrapper = need("imitation.rewards.reward_wrapper").RewardVecEnvWrapper
    venv = RewardVecEnvWrapper(SB3VecEnv(GRID, num_envs=3, horizon=4), reward_fn=model)
    venv.seed(7)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    dones_seen = 0
    for _ in range(10):
        acts = rng.integers(4, size=3)
        nxt, rews, dones, infos = venv.step(acts)
        # The wrapper passes the true next obs (terminal_observation at an episode's end).
        true_next = np.stack([i["terminal_observation"] if d else o for o, d, i in zip(nxt, dones, infos)])
        expected = model(obs, acts, true_next, dones)
        assert rews.shape == (3,)
        np.testing.assert_allclose(rews, expected, atol=1e-6)
        assert all("original_env_rew" in i for i in infos)
        dones_seen += int(dones.sum())
        obs = nxt
    assert dones_seen >= 3  # horizon 4: episodes ended, so terminal observations were used
    assert len(venv.episode_rewards) == dones_seen
    venv.close()


def test_sb3_ppo_learns_on_the_imitation_wrapper(model):
    RewardVecEnvWrapper = need("imitation.rewards.reward_wrapper").RewardVecEnvWrapper
    PPO = need("stable_baselines3").PPO
    venv = RewardVecEnvWrapper(SB3VecEnv(GRID, num_envs=2), reward_fn=model)
    algo = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    algo.learn(total_timesteps=64, callback=venv.make_log_callback())
    assert algo.num_timesteps == 64
    venv.close()
