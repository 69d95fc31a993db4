"""Same seed and same actions give identical arrays: single envs, vector envs, and both
against each other (the vector env equals N single envs step for step)."""

import gymnasium as gym
import numpy as np
import pytest

import mpg
from conftest import ALL_IDS, box_action


def rollout(env_id, seed, steps, **options):
    env = gym.make(env_id, **options)
    rng = np.random.default_rng(1234)
    obs, info = env.reset(seed=seed)
    trace = [obs]
    rewards, flags = [], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(box_action(env, rng))
        trace.append(obs)
        rewards.append(r)
        flags.append((term, trunc, info["is_success"]))
        if term or trunc:
            obs, info = env.reset()
            trace.append(obs)
    env.close()
    return np.stack(trace), rewards, flags


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_single_env_same_seed_same_trajectory(env_id):
    a = rollout(env_id, 7, 30, horizon=12)
    b = rollout(env_id, 7, 30, horizon=12)
    assert a[0].dtype == np.float32
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and a[2] == b[2]
    c = rollout(env_id, 8, 30, horizon=12)
    assert not np.array_equal(a[0], c[0]), "the seed changes nothing"


def test_python_seed_is_the_core_seed():
    # reset(seed=s) must give the episode the Rust CLI, C ABI and HTTP give for seed s: the
    # core's vector env seeds env i with s + i, so env 0 of a batch is that same episode.
    env = gym.make("MPG-Maze2D-v0")
    venv = mpg.MPGVectorEnv("MPG-Maze2D-v0", num_envs=2)
    obs, _ = env.reset(seed=11)
    vobs, _ = venv.reset(seed=11)
    np.testing.assert_array_equal(obs, vobs[0])
    obs12, _ = env.reset(seed=12)
    np.testing.assert_array_equal(obs12, vobs[1])


def test_expert_trajectory_is_reproducible_and_succeeds():
    def run():
        env = gym.make("MPG-GridCorners-BottomLeft-v0")
        policy = env.unwrapped.expert()
        obs, _ = env.reset(seed=3)
        policy.reset(3)
        out, solved = [obs], False
        for _ in range(env.unwrapped.horizon):
            a = policy(obs)
            assert isinstance(a, int)
            obs, r, term, trunc, info = env.step(a)
            out.append(obs)
            solved |= info["is_success"]
            if term or trunc:
                break
        return np.stack(out), solved

    (a, sa), (b, sb) = run(), run()
    np.testing.assert_array_equal(a, b)
    assert sa and sb


@pytest.mark.parametrize("env_id", ["MPG-Maze2D-v0", "MPG-GridCorners-TopRight-v0"])
@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_vector_env_equals_single_envs(env_id, mode):
    n, horizon, steps = 3, 5, 13
    venv = gym.make_vec(env_id, num_envs=n, autoreset_mode=mode, horizon=horizon)
    envs = [gym.make(env_id, horizon=horizon) for _ in range(n)]
    vobs, _ = venv.reset(seed=40)
    obs = [e.reset(seed=40 + i)[0] for i, e in enumerate(envs)]
    np.testing.assert_array_equal(vobs, np.stack(obs))
    rng = np.random.default_rng(0)
    pending = [False] * n
    for _ in range(steps):
        actions = np.stack([np.asarray(box_action(e, rng)) for e in envs])
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, e in enumerate(envs):
            if mode == "next_step" and pending[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                pending[i] = False
            else:
                o, r, te, tr, info = e.step(actions[i].item() if actions.ndim == 1 else actions[i])
                if te or tr:
                    if mode == "same_step":
                        np.testing.assert_array_equal(vinfo["final_obs"][i], o)
                        assert vinfo["final_info"]["is_success"][i] == info["is_success"]
                        o, _ = e.reset()
                    else:
                        pending[i] = True
            np.testing.assert_array_equal(vobs[i], o)
            assert vrew[i] == r and vterm[i] == te and vtrunc[i] == tr


def test_vector_env_determinism():
    def run():
        venv = gym.make_vec("MPG-Maze2D-v0", num_envs=4, horizon=6)
        venv.action_space.seed(5)
        out = [venv.reset(seed=9)[0]]
        for _ in range(15):
            out.append(venv.step(venv.action_space.sample())[0])
        venv.close()
        return np.stack(out)

    np.testing.assert_array_equal(run(), run())


def test_fresh_arrays_every_call():
    env = gym.make("MPG-Maze2D-v0")
    o1, i1 = env.reset(seed=0)
    o2, _, _, _, i2 = env.step(env.action_space.sample())
    assert not np.shares_memory(o1, o2) and i1 is not i2
    venv = gym.make_vec("MPG-Maze2D-v0", num_envs=2)
    v1, _ = venv.reset(seed=0)
    v2 = venv.step(venv.action_space.sample())[0]
    assert not np.shares_memory(v1, v2)
