"""Steps per second of the Rust-batched vector env against gymnasium's Sync/AsyncVectorEnv
over the same MPG envs, and the per-step cost of one env through gymnasium.make.

    python bindings/python/benches/bench_vec.py [--env MPG-Maze2D-v0] [--seconds 2]
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import mpg  # noqa: F401  (registers the ids)


def rate(step, seconds):
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    return n / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="MPG-Maze2D-v0")
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--sizes", default="1,8,64")
    args = p.parse_args()

    env = gym.make(args.env)
    env.reset(seed=0)
    a = env.action_space.sample()
    raw = env.unwrapped
    raw.reset(seed=0)

    def single():
        if raw.step(a)[3]:
            raw.reset()

    sps = rate(single, args.seconds)
    print(f"single env (unwrapped): {sps:,.0f} steps/s = {1e6 / sps:.2f} us/step")

    for n in [int(s) for s in args.sizes.split(",")]:
        for mode in ("vector_entry_point", "sync", "async"):
            v = gym.make_vec(args.env, num_envs=n, vectorization_mode=mode)
            v.reset(seed=0)
            acts = v.action_space.sample()
            r = rate(lambda: v.step(acts), args.seconds) * n
            print(f"N={n:3d} {mode:18s}: {r:12,.0f} env-steps/s")
            v.close()


if __name__ == "__main__":
    main()
