"""PPO from stable-baselines3 on MPG-DoorLock-v0, trained on the learned MPG reward.

The paper's recipe through SB3: 10 target demos of DoorLock and a multi-task pool of other
FactorWorld tasks give an `mpg.RewardModel`, pretrained on the demos; `mpg.wrappers.SB3VecEnv`
(the Rust-batched VecEnv) wrapped in `mpg.wrappers.RewardVecEnv` replaces the env's reward by
the MPG reward and trains the reward online from the policy's transitions every
`update_every` steps. The env's own (sparse success) reward is kept in info["original_env_rew"].

Needs `pip install stable-baselines3` (which pulls PyTorch) beside the `mpg` wheel:
    python examples/python/sb3_ppo_mpg_reward.py --steps 20000
    python examples/python/sb3_ppo_mpg_reward.py --quick     # tiny budget (smoke test)
Runtime on 2 cores (loaded machine): 3.5 minutes with the defaults (demos and 1000 reward
pretraining steps 76 s, 20k PPO steps with online reward updates 130 s), ~10 s with --quick.
20k steps are far too few to open the door (the greedy evaluation prints 0/4):
`mpg train MPG-DoorLock-v0` is the full loop (BC initialisation, auxiliary BC loss).
"""
import argparse
import time

import mpg
from mpg import datasets
from mpg.wrappers import RewardVecEnv, SB3VecEnv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="MPG-DoorLock-v0")
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="tiny budget (smoke test)")
    args = ap.parse_args()

    from stable_baselines3 import PPO  # imported here: only this example needs PyTorch

    t0 = time.perf_counter()
    # The paper's data: a few target demos, and 200 demos each of other tasks as the pool.
    n_target, n_pool, pretrain, small = 10, 200, 1000, {}
    n_steps, update_every = 512, 2048
    if args.quick:
        n_target, n_pool, pretrain = 2, 5, 10
        small = dict(hidden=64, lstm_hidden=32)
        args.steps, n_steps, update_every = 256, 64, 128
    target = datasets.generate(args.env, episodes=n_target, seed=0)
    pool_ids = [i for i in ("MPG-DrawerOpen-v0", "MPG-DoorUnlock-v0", "MPG-LeverPull-v0") if i != args.env]
    pool = [datasets.generate(i, episodes=n_pool, seed=1_000_000 * (k + 1)) for k, i in enumerate(pool_ids)]
    reward = mpg.RewardModel("mpg", args.env, target=target, pool=pool, seed=0, **small)
    reward.pretrain(pretrain)
    print(f"reward ready in {time.perf_counter() - t0:.1f} s: {reward}")

    venv = RewardVecEnv(SB3VecEnv(args.env, num_envs=args.num_envs), reward, update_every=update_every, update_steps=1)
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(128, n_steps * args.num_envs), learning_rate=3e-4, verbose=1, seed=0)
    model.learn(total_timesteps=args.steps)

    # One greedy episode per env on held-out seeds, scored by the env's own success signal.
    evals = SB3VecEnv(args.env, num_envs=args.num_envs)
    evals.seed(10_000)
    obs, successes, episodes = evals.reset(), 0, 0
    for _ in range(evals.venv.mpg_spec["horizon"]):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, dones, infos = evals.step(action)
        for done, info in zip(dones, infos):
            if done:
                episodes += 1
                successes += bool(info.get("is_success"))
    stats = venv.trainer.last_stats or {}
    print(
        f"done: {args.steps} steps in {time.perf_counter() - t0:.1f} s; reward updates on "
        f"{stats.get('policy_transitions', 0)} policy transitions; eval successes {successes}/{episodes}"
    )
    venv.close()
    evals.close()


if __name__ == "__main__":
    main()
