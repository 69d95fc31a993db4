"""gymnasium.make_vec gives the Rust-batched MPGVectorEnv with gymnasium's autoreset
semantics and batched infos."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import mpg

GRID = "MPG-GridCorners-BottomLeft-v0"


def test_make_vec_is_a_native_vector_env():
    venv = gym.make_vec("MPG-Maze2D-v0", num_envs=4)
    assert isinstance(venv, VectorEnv) and isinstance(venv.unwrapped, mpg.MPGVectorEnv)
    assert venv.num_envs == 4
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (4, 12)
    assert venv.action_space.shape == (4, 2)
    assert venv.single_observation_space.dtype == np.float32
    obs, info = venv.reset(seed=0)
    assert obs.shape == (4, 12) and obs.dtype == np.float32
    assert info["_success"].all() and info["is_success"].dtype == np.bool_
    obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert rew.shape == (4,) and rew.dtype == np.float64
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert set(info) >= {"success", "_success", "is_success", "_is_success"}
    assert venv.observation_space.contains(obs)
    venv.close()


def test_next_step_autoreset():
    venv = gym.make_vec(GRID, num_envs=2, horizon=3)
    first, _ = venv.reset(seed=5)
    for t in range(3):
        obs, rew, term, trunc, info = venv.step(np.array([0, 0]))
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, info = venv.step(np.array([1, 1]))
    # The step after the end is the reset: its action is ignored, reward 0, flags false.
    assert (rew == 0).all() and not trunc.any() and not term.any()
    assert obs.shape == first.shape and info["_success"].all()


@pytest.mark.parametrize("make", ["gym", "direct"])
def test_same_step_autoreset(make):
    if make == "gym":
        venv = gym.make_vec(GRID, num_envs=3, horizon=2, autoreset_mode=AutoresetMode.SAME_STEP)
    else:
        venv = mpg.MPGVectorEnv(GRID, num_envs=3, horizon=2, autoreset_mode="same_step")
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    venv.reset(seed=0)
    _, _, _, trunc, info = venv.step(np.zeros(3, dtype=np.int64))
    assert not trunc.any() and "final_obs" not in info
    obs, rew, term, trunc, info = venv.step(np.zeros(3, dtype=np.int64))
    assert trunc.all()
    assert info["_final_obs"].all() and info["_final_info"].all()
    assert info["final_obs"].dtype == object and info["final_obs"][0].shape == (3,)
    assert info["final_info"]["_is_success"].all()
    # obs already holds the new episodes' first observations.
    assert not all(np.array_equal(obs[i], info["final_obs"][i]) for i in range(3))
    _, _, _, trunc, info = venv.step(np.zeros(3, dtype=np.int64))
    assert not trunc.any()


def test_disabled_autoreset_and_reset_mask():
    venv = gym.make_vec(GRID, num_envs=2, horizon=1, autoreset_mode="disabled")
    venv.reset(seed=0)
    _, _, _, trunc, _ = venv.step(np.array([0, 0]))
    assert trunc.all()
    with pytest.raises(mpg.StateError, match="reset"):
        venv.step(np.array([0, 0]))
    obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
    assert info["_success"].tolist() == [True, False]
    with pytest.raises(mpg.StateError):
        venv.step(np.array([0, 0]))
    venv.reset(options={"reset_mask": np.array([False, True])})
    venv.step(np.array([0, 0]))


def test_seed_list_seeds_each_env():
    venv = mpg.MPGVectorEnv("MPG-Maze2D-v0", num_envs=3)
    obs, _ = venv.reset(seed=[10, 3, 77])
    for i, s in enumerate([10, 3, 77]):
        single, _ = gym.make("MPG-Maze2D-v0").reset(seed=s)
        np.testing.assert_array_equal(obs[i], single)
    obs2, _ = venv.reset(seed=10)
    np.testing.assert_array_equal(obs2[0], obs[0])


def test_threads_release_the_gil():
    # Stepping from two Python threads at once must work and stay deterministic per env.
    import threading

    venvs = [mpg.MPGVectorEnv("MPG-Maze2D-v0", num_envs=8, num_threads=2) for _ in range(2)]
    out = [None, None]

    def run(k):
        v = venvs[k]
        v.reset(seed=1)
        acts = np.full((8, 2), 0.3, dtype=np.float32)
        for _ in range(50):
            o = v.step(acts)[0]
        out[k] = o

    ts = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    np.testing.assert_array_equal(out[0], out[1])
