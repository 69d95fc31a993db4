"""torchrl's own GymEnv over every registered id: made by name (torchrl passes `frameskip`,
which an MPG env must refuse as Python does for an unknown keyword), specs that torchrl's
check_env_specs accepts, and seeded rollouts that repeat."""

import pytest

from conftest import ALL_IDS, need


@pytest.fixture(scope="module")
def torchrl_envs():
    need("torch")
    return need("torchrl.envs")


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_torchrl_gym_env(torchrl_envs, env_id):
    import torch
    from torchrl.envs.utils import check_env_specs

    env = torchrl_envs.GymEnv(env_id)
    obs_spec = env.observation_spec["observation"]
    assert obs_spec.dtype == torch.float32
    check_env_specs(env, seed=0)
    env.set_seed(3)
    a = env.rollout(8, break_when_any_done=False)
    env.set_seed(3)
    torch.manual_seed(0)
    b = env.rollout(8, break_when_any_done=False, policy=None)
    assert a.batch_size == torch.Size([8]) and b.batch_size == torch.Size([8])
    # Same seed: same first observation (actions are random, so only the start repeats).
    torch.testing.assert_close(a["observation"][0], b["observation"][0])
    env.close()
