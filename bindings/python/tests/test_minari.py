"""Export to Minari with the real `minari` package (the torch stage installs it): the episodes
read back through Minari's own loader equal the MPG dataset, and the env comes back."""

import gymnasium as gym
import numpy as np
import pytest

from mpg import datasets
from conftest import need


@pytest.fixture
def minari(tmp_path, monkeypatch):
    m = need("minari")
    need("h5py")  # minari's default HDF5 storage
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return m


@pytest.mark.parametrize(
    "env_id,options",
    [("MPG-GridCorners-BottomLeft-v0", {}), ("MPG-Maze2D-Red-v0", {"horizon": 1200, "terminate_on_success": True})],
)
def test_minari_round_trip(minari, env_id, options):
    data = datasets.generate(env_id, episodes=3, seed=4, **options)
    name = "mpg/" + env_id.lower().removeprefix("mpg-").removesuffix("-v0") + "/expert-v0"
    created = datasets.to_minari(data, name, author="mpg tests")
    assert created.total_episodes == 3 and created.total_steps == len(data["rewards"])

    ds = minari.load_dataset(name)
    assert ds.spec.env_spec.id == env_id
    meta = ds.storage.metadata
    assert meta["algorithm_name"].startswith("expert:")
    seeds = [int(s) for s in data["episode_seeds"]]
    assert f"episode seeds {seeds}" in meta["description"]
    assert meta["author"] == {"mpg tests"} or "mpg tests" in str(meta["author"])
    ours = datasets.episodes(data)
    theirs = list(ds.iterate_episodes())
    assert len(theirs) == len(ours)
    for e, (a, b) in enumerate(zip(ours, theirs)):
        n = len(a["actions"])
        assert b.id == e
        assert b.observations.shape == (n + 1,) + a["observations"].shape[1:]
        np.testing.assert_array_equal(b.observations[:-1], a["observations"])
        np.testing.assert_array_equal(b.observations[1:], a["next_observations"])
        np.testing.assert_array_equal(np.asarray(b.actions).reshape(a["actions"].shape), a["actions"])
        np.testing.assert_allclose(b.rewards, a["rewards"], rtol=0, atol=0)
        np.testing.assert_array_equal(b.terminations, a["terminals"])
        np.testing.assert_array_equal(b.truncations, a["timeouts"])
        assert not b.infos["success"][0]  # the reset's info
        np.testing.assert_array_equal(b.infos["success"][1:], a["successes"])
    # Expert demos that stop on success end in success.
    assert all(ep.infos["success"][-1] for ep in theirs)

    # The env comes back with the dataset's options, and replays an episode exactly.
    env = ds.recover_environment()
    assert env.spec.id == env_id
    if "horizon" in options:
        assert env.unwrapped.horizon == options["horizon"]
    first = ours[0]
    obs, _ = env.reset(seed=first["seed"])
    np.testing.assert_array_equal(obs, theirs[0].observations[0])
    for t in range(len(first["actions"])):
        act = first["actions"][t]
        obs, *_ = env.step(int(act[0]) if isinstance(env.action_space, gym.spaces.Discrete) else act)
    np.testing.assert_array_equal(obs, theirs[0].observations[-1])
    env.close()


def test_minari_needs_one_task(minari):
    pool = datasets.concat(
        [datasets.generate(f"MPG-GridCorners-{c}-v0", episodes=1, seed=0) for c in ("TopLeft", "TopRight")]
    )
    with pytest.raises(ValueError, match="one env"):
        datasets.to_minari(pool, "mpg/pool-v0")
