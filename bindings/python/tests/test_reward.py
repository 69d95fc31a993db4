"""mpg.RewardModel: training calls, imitation's RewardFn signature, checkpoints."""

import gymnasium as gym
import numpy as np
import pytest

import mpg
from mpg import datasets

GRID = "MPG-GridCorners-BottomLeft-v0"
SMALL = dict(hidden=16, lstm_hidden=8, demo_len=8, batch_size=16)


@pytest.fixture(scope="module")
def data():
    target = datasets.generate(GRID, episodes=2, seed=0)
    pool = [datasets.generate(f"MPG-GridCorners-{c}-v0", episodes=3, seed=0) for c in ("TopRight", "TopLeft")]
    return target, pool


def transitions(n=6, seed=0):
    env = gym.make(GRID)
    obs, _ = env.reset(seed=seed)
    s, a, s2, d = [], [], [], []
    rng = np.random.default_rng(seed)
    for _ in range(n):
        act = int(rng.integers(4))
        nxt, _, term, trunc, _ = env.step(act)
        s.append(obs), a.append(act), s2.append(nxt), d.append(term or trunc)
        obs = nxt
    return np.stack(s), np.array(a), np.stack(s2), np.array(d)


def test_train_and_score(data, tmp_path):
    target, pool = data
    model = mpg.RewardModel("mpg", GRID, target=target, pool=pool, seed=1, **SMALL)
    assert model.method == "mpg" and model.num_params > 0
    assert set(model.tasks) >= {GRID}
    stats = model.pretrain(3)
    assert stats["disc_steps"] == 3
    s, a, s2, d = transitions()
    model.observe(s, a, s2, d)
    stats = model.update(2)
    assert stats["policy_transitions"] >= 6
    stats = model.update(1, prox_steps=3)
    assert (stats["disc_steps"], stats["prox_steps"], stats["steps"]) == (1, 3, 3)
    r = model(s, a, s2, d)
    assert isinstance(r, np.ndarray) and r.shape == (6,) and r.dtype == np.float32
    parts = model.score(s, a, s2, d)
    assert set(parts) == {"reward", "discriminator", "proximity", "proximity_next"}
    np.testing.assert_array_equal(parts["reward"], r)
    assert np.all((parts["discriminator"] >= 0) & (parts["discriminator"] <= 1))
    # A checkpoint gives the same scores.
    model.save(tmp_path / "ckpt")
    again = mpg.RewardModel.load(tmp_path / "ckpt")
    np.testing.assert_allclose(again(s, a, s2, d), r, atol=1e-6)
    assert again.config == model.config


def test_same_seed_same_model(data):
    target, pool = data
    s, a, s2, d = transitions(seed=3)
    r = [mpg.RewardModel("gail", GRID, target=target, pool=pool, seed=5, **SMALL) for _ in range(2)]
    for m in r:
        m.pretrain(2)
    np.testing.assert_array_equal(r[0](s, a, s2, d), r[1](s, a, s2, d))


def test_bad_input(data, tmp_path):
    target, pool = data
    with pytest.raises(mpg.InvalidOptionsError, match="bogus"):
        mpg.RewardModel("mpg", GRID, target=target, bogus=1)
    with pytest.raises(mpg.InvalidOptionsError, match="nope"):
        mpg.RewardModel("nope", GRID, target=target)
    model = mpg.RewardModel("mpg", GRID, target=target, pool=pool, **SMALL)
    s, a, s2, d = transitions()
    with pytest.raises(mpg.ShapeError):
        model(s[:, :2], a, s2, d)
    bad = s.copy()
    bad[0, 0] = np.nan
    with pytest.raises(mpg.InvalidValueError):
        model(bad, a, s2, d)
    assert model(s, a, s2, d).shape == (6,)
    with pytest.raises(mpg.MpgError):
        mpg.RewardModel.load(tmp_path / "missing")


def test_online_wrappers(data):
    from mpg.wrappers import RewardVecEnv, RewardWrapper, SB3VecEnv

    target, pool = data
    model = mpg.RewardModel("mpg", GRID, target=target, pool=pool, **SMALL)
    env = RewardWrapper(gym.make(GRID, horizon=4), model, update_every=3, update_steps=1)
    env.reset(seed=0)
    for _ in range(6):
        obs, r, term, trunc, info = env.step(0)
        assert type(r) is float and "original_env_rew" in info
        if term or trunc:
            env.reset()
    assert env.trainer.last_stats is not None

    venv = RewardVecEnv(SB3VecEnv(GRID, num_envs=2, horizon=3), model, update_every=4)
    venv.seed(0)
    venv.reset()
    for _ in range(4):
        obs, rew, dones, infos = venv.step(np.array([1, 2]))
        assert rew.shape == (2,) and rew.dtype == np.float32
        assert all("original_env_rew" in i for i in infos)
    assert venv.trainer.last_stats["policy_transitions"] >= 8
    assert venv.get_attr("num_envs") == [2, 2]
    venv.close()


def test_methods_come_from_the_core():
    from mpg import _mpg
    from mpg.reward import METHODS

    assert METHODS == tuple(_mpg.methods())
    assert METHODS == (
        "mpg", "gail", "mt-airl", "dvd", "goalpro", "sqil", "disc-only", "prox-only", "no-multitask",
        "gail-prox",
    )


def test_defaults_are_the_family_preset_as_mpg_train_uses_it(tmp_path):
    """Without data arguments the model trains on the paper preset: its target count, its pool."""
    model = mpg.RewardModel("mpg", GRID, data_dir=tmp_path, seed=2, **SMALL)
    family = datasets.preset("grid")
    target, pool = datasets.preset_data(GRID, tmp_path)  # the files the model was made from
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".npz")  # generated there
    wanted = {t: n for t, n in family["targets"]}
    assert len(target["episode_lengths"]) == wanted[GRID]
    pool_tasks = {t for t, _ in family["pool"]} - {GRID}
    assert pool_tasks and set(pool["tasks"]) == pool_tasks
    assert len(pool["episode_lengths"]) == sum(n for t, n in family["pool"] if t != GRID)
    assert set(model.tasks) == pool_tasks | {GRID}
    # The same model as when given that data explicitly.
    explicit = mpg.RewardModel("mpg", GRID, target=target, pool=pool, seed=2, **SMALL)
    s, a, s2, d = transitions(seed=4)
    np.testing.assert_array_equal(model(s, a, s2, d), explicit(s, a, s2, d))
    # Only the pool left out: the given target, the preset's pool; `pool=[]`: no pool.
    mine = datasets.generate(GRID, episodes=2, seed=9)
    assert set(mpg.RewardModel("mpg", GRID, target=mine, data_dir=tmp_path, **SMALL).tasks) == pool_tasks | {GRID}
    assert mpg.RewardModel("mpg", GRID, target=mine, pool=[], **SMALL).tasks == [GRID]


def test_step_counts_follow_the_core_rule(data):
    target, pool = data
    model = mpg.RewardModel("mpg", GRID, target=target, pool=pool, **SMALL)
    for bad in (0, 100_001):
        with pytest.raises(mpg.InvalidValueError, match="1..=100000"):
            model.pretrain(bad)
        with pytest.raises(mpg.InvalidValueError, match="1..=100000"):
            model.update(bad)
    with pytest.raises(mpg.InvalidValueError, match="at least one"):
        model.update(0, prox_steps=0)
    with pytest.raises(mpg.InvalidValueError, match="0..=100000"):
        model.update(1, prox_steps=100_001)
    with pytest.raises(mpg.InvalidValueError, match="prox_steps"):
        model.update(1, prox_steps=-1)
