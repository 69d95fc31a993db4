"""torchrl on an MPG env: `GymEnv("MPG-DoorLock-v0")`, its specs checked, a rollout, and a
short PPO loop (Collector + GAE + ClipPPOLoss, as in torchrl's PPO tutorial).

`import mpg` registers the ids with gymnasium, so torchrl's `GymEnv` finds them by name. With
`--mpg-reward` the env is the gymnasium env wrapped in `mpg.wrappers.RewardWrapper` (the learned
MPG reward, trained online from the policy's transitions) and handed to torchrl's `GymWrapper`;
the env's own reward is kept in info["original_env_rew"].

Needs `pip install torchrl` (PyTorch, tensordict) beside the `mpg` wheel:
    python examples/python/torchrl_ppo.py                      # 8 iterations x 1024 frames
    python examples/python/torchrl_ppo.py --mpg-reward         # the same on the MPG reward
    python examples/python/torchrl_ppo.py --quick              # tiny budget (smoke test)
Runtime on 2 cores: about 1 minute with the defaults, ~10 s with --quick; PPO needs far more
frames than this to open the door: the point is the wiring, not the result.
"""

import argparse
import time

import gymnasium as gym
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import GymEnv, GymWrapper
from torchrl.envs.utils import check_env_specs
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

import mpg  # registers every MPG id with gymnasium
from mpg import datasets
from mpg.wrappers import RewardWrapper


def make_env(env_id: str, mpg_reward: bool, seed: int):
    if not mpg_reward:
        return GymEnv(env_id)
    target = datasets.generate(env_id, episodes=2, seed=seed)
    pool = [datasets.generate("MPG-DrawerOpen-v0", episodes=5, seed=seed + 10_000)]
    model = mpg.RewardModel("mpg", env_id, target=target, pool=pool, seed=seed, hidden=64, lstm_hidden=32)
    model.pretrain(20)
    return GymWrapper(RewardWrapper(gym.make(env_id), model, update_every=512, update_steps=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="MPG-DoorLock-v0")
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--frames", type=int, default=1024, help="frames per iteration")
    ap.add_argument("--mpg-reward", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tiny budget (smoke test)")
    args = ap.parse_args()
    if args.quick:
        args.iterations, args.frames = 2, 128
    torch.manual_seed(args.seed)
    t0 = time.perf_counter()

    env = make_env(args.env, args.mpg_reward, args.seed)
    env.set_seed(args.seed)
    # Specs: observation float32 Box, action in [-1, 1]; check_env_specs rolls out a few steps
    # and checks that every tensor matches its spec.
    check_env_specs(env)
    obs_spec, act_spec = env.observation_spec["observation"], env.action_spec
    print(f"observation spec: {type(obs_spec).__name__} {tuple(obs_spec.shape)} {obs_spec.dtype}")
    print(f"action spec: {type(act_spec).__name__} {tuple(act_spec.shape)} in [{act_spec.space.low.min():g}, {act_spec.space.high.max():g}]")
    rollout = env.rollout(16)
    keys = sorted("/".join(k) if isinstance(k, tuple) else k for k in rollout.keys(True, True))
    print(f"rollout of {rollout.batch_size[0]} steps: {', '.join(keys)}")

    n_obs = env.observation_spec["observation"].shape[-1]
    n_act = env.action_spec.shape[-1]
    actor_net = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 2 * n_act), NormalParamExtractor())
    policy = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=env.action_spec,
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": env.action_spec.space.low, "high": env.action_spec.space.high},
        return_log_prob=True,
    )
    value = ValueOperator(nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 1)), in_keys=["observation"])
    policy(env.reset())  # materialise shapes
    collector = Collector(
        env, policy, frames_per_batch=args.frames, total_frames=args.frames * args.iterations, auto_register_policy_transforms=True
    )
    buffer = ReplayBuffer(storage=LazyTensorStorage(args.frames), sampler=SamplerWithoutReplacement())
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=value, average_gae=True)
    loss_fn = ClipPPOLoss(policy, value, clip_epsilon=0.2, entropy_coeff=1e-3)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=3e-4)

    for i, data in enumerate(collector):
        with torch.no_grad():
            advantage(data)
        buffer.extend(data.reshape(-1))
        for _ in range(4):  # epochs
            for _ in range(max(1, args.frames // 128)):
                batch = buffer.sample(min(128, args.frames))
                losses = loss_fn(batch)
                loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(loss_fn.parameters(), 1.0)
                optim.step()
        reward = data["next", "reward"].mean().item()
        print(f"iter {i}: mean reward {reward:.4f}, loss {loss.item():.4f}")
    collector.shutdown()
    env.close()
    print(f"done: {args.iterations * args.frames} frames in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
