"""Plot the parts of the learned MPG reward over one episode: the multi-task discriminator
d(s, a), the proximity p(s), and the shaped total R = d(s, a) + lambda * [p(s) - p(s')].

It pretrains an `mpg.RewardModel` for a short while on the paper's Maze2D data (2 target
demos of the red ball, a pool of demos for the other balls), feeds it a few random-policy
episodes and runs some online updates (`observe` + `update`, as the trainer does), then scores
two held-out episodes of the target task, one from the scripted expert and one from a random
policy, and draws the components of each over time into one PNG. With the default budget the
discriminator already tells them apart (the expert's d(s, a) is the higher one, and the printed
means say so). The proximity, at this budget, stays near 0 (about 1e-4) on both episodes,
random states included, so the shaping term is tiny and R is mostly d(s, a); its axis is
autoscaled so that its shape still shows.

Needs matplotlib beside the `mpg` wheel (no PyTorch):
    python examples/python/plot_reward_components.py --out reward_components.png
    python examples/python/plot_reward_components.py --quick   # a tiny budget, ~15 s
Runtime on 2 cores: about 2 minutes with the defaults (200 pretraining steps, 100 online
updates), ~15 s with --quick.
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import mpg
from mpg import datasets


def episode(env_id, policy, seed):
    """One episode as arrays (obs, actions, next_obs, dones); `policy` is 'expert' or 'random'."""
    env = gym.make(env_id, terminate_on_success=True)  # the expert's episode ends at its goal
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    expert = env.unwrapped.expert()
    expert.reset(seed)
    s, a, s2, d = [], [], [], []
    success = False
    while True:
        act = expert(obs) if policy == "expert" else env.action_space.sample()
        nxt, _, terminated, truncated, info = env.step(act)
        s.append(obs), a.append(act), s2.append(nxt), d.append(terminated or truncated)
        success = success or info["is_success"]
        obs = nxt
        if terminated or truncated:
            break
    env.close()
    return (np.stack(s), np.stack(a), np.stack(s2), np.array(d)), success


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="MPG-Maze2D-Red-v0")
    ap.add_argument("--pretrain", type=int, default=200, help="reward pretraining steps (mpg train's default)")
    ap.add_argument("--pool", help="comma-separated pool env ids (default: the other Maze2D balls)")
    ap.add_argument("--pool-demos", type=int, default=50, help="demos per pool task")
    ap.add_argument("--online-episodes", type=int, default=3, help="random-policy episodes observed")
    ap.add_argument("--updates", type=int, default=100, help="online update steps on them")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="reward_components.png")
    ap.add_argument("--quick", action="store_true", help="tiny budget (smoke test)")
    args = ap.parse_args()
    if args.quick:
        args.pretrain, args.pool_demos, args.online_episodes, args.updates = 20, 5, 1, 10

    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    t0 = time.perf_counter()
    # The paper's Maze2D data (preset "maze2d"): the target's demos and the other balls as the pool.
    preset = datasets.preset("maze2d")
    n_target = dict(preset["targets"]).get(args.env, 2)
    pool_ids = [i for i, _ in preset["pool"] if i != args.env] if args.pool is None else args.pool.split(",")
    target = datasets.generate(args.env, episodes=n_target, seed=args.seed)
    pool = [datasets.generate(i, episodes=args.pool_demos, seed=10_000 * (k + 1)) for k, i in enumerate(pool_ids)]
    model = mpg.RewardModel("mpg", args.env, target=target, pool=pool or None, seed=args.seed)
    stats = model.pretrain(args.pretrain)
    print(f"pretrained {args.pretrain} steps in {stats['seconds']:.1f} s: {model}")
    # A taste of the online phase, as in training: the policy's transitions (here a random
    # policy's) become the discriminator's negatives and the proximity's policy states.
    for k in range(args.online_episodes):
        batch, _ = episode(args.env, "random", seed=args.seed + 100 + k)
        model.observe(*batch)
    if args.online_episodes:
        stats = model.update(args.updates)
        print(f"{args.updates} online updates on {stats['policy_transitions']} policy transitions in {stats['seconds']:.1f} s")

    # Held-out seeds: neither episode is one of the demos.
    runs = {}
    for policy in ("expert", "random"):
        batch, success = episode(args.env, policy, seed=args.seed + 1_000)
        runs[policy] = (model.score(*batch), success)

    lam = model.config["lambda"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for policy, (parts, success) in runs.items():
        label = f"{policy} ({'success' if success else 'no success'}, {len(parts['reward'])} steps)"
        axes[0].plot(parts["discriminator"], label=label)
        axes[1].plot(parts["proximity"], label=label)
        axes[2].plot(parts["reward"], label=label)
        print(
            f"{policy:6s}: mean d(s,a) {parts['discriminator'].mean():.3f}, "
            f"mean p(s) {parts['proximity'].mean():.2e}, "
            f"return {parts['reward'].sum():.2f}"
        )
    axes[0].set_ylabel("discriminator d(s, a)")
    axes[0].set_ylim(-0.05, 1.05)
    axes[1].set_ylabel("proximity p(s)")  # autoscaled: in [0, 1], 0 at expert states
    axes[2].set_ylabel(f"R = d + {lam:g} [p(s) - p(s')]")
    axes[2].set_xlabel("step")
    axes[0].legend(loc="best", fontsize="small")
    fig.suptitle(f"MPG reward components on {args.env} ({args.pretrain} pretraining steps)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out} in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
