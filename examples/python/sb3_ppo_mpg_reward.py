"""PPO from stable-baselines3 on MPG-DoorLock-v0, trained on the learned MPG reward.

Needs `pip install stable-baselines3` (which pulls PyTorch) beside the `mpg` wheel:
    python examples/python/sb3_ppo_mpg_reward.py --steps 20000
The env's own (sparse success) reward is kept in info["original_env_rew"] for logging.
"""
import argparse

import mpg
from mpg import datasets
from mpg.wrappers import RewardVecEnv, SB3VecEnv


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", default="MPG-DoorLock-v0")
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--num-envs", type=int, default=4)
    args = ap.parse_args()

    from stable_baselines3 import PPO  # imported here: only this example needs PyTorch

    # The paper's data: a few target demos, and 200 demos each of other tasks as the pool.
    target = datasets.generate(args.env, episodes=10, seed=0)
    pool_ids = [i for i in ("MPG-DrawerOpen-v0", "MPG-DoorUnlock-v0", "MPG-LeverPull-v0") if i != args.env]
    pool = [datasets.generate(i, episodes=200, seed=1_000_000 * (k + 1)) for k, i in enumerate(pool_ids)]
    reward = mpg.RewardModel("mpg", args.env, target=target, pool=pool, seed=0)
    reward.pretrain(1000)

    venv = RewardVecEnv(SB3VecEnv(args.env, num_envs=args.num_envs), reward, update_every=2048, update_steps=1)
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=128, learning_rate=3e-4, verbose=1)
    model.learn(total_timesteps=args.steps)


if __name__ == "__main__":
    main()
