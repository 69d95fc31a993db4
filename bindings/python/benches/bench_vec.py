"""Env-steps per second of the Rust-batched vector env (`gymnasium.make_vec`) against
gymnasium's SyncVectorEnv and AsyncVectorEnv over the same MPG envs, and the per-step cost of
one env at each Python layer; or, with --metaworld, Meta-World under the same vector envs.

    python bindings/python/benches/bench_vec.py [--env MPG-DoorLock-v0] [--seconds 2] [--json]
    # in a venv with metaworld==3.1.1 mujoco==3.3.0 gymnasium==1.4.0 (no mpg needed):
    python bindings/python/benches/bench_vec.py --metaworld door-lock-v3

Every env steps uniformly random actions (16 batches drawn up front and cycled) and
autoresets (gymnasium's default, next-step); rates count env steps (batch steps x N) over
`--seconds` of stepping, construction and the first reset excluded.
"""

import argparse
import functools
import json
import time

import gymnasium as gym
import numpy as np


def rate(step, seconds):
    step()  # warm-up: first-call costs stay out of the figure
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    return n / (time.perf_counter() - t0)


def single_env_layers(env_id, seconds):
    """Microseconds per step of one env: the extension call, MPGEnv.step, and gymnasium.make's
    wrapper stack; and of GridCorners, whose Rust step is a few ns, so its figures are the
    Python overhead itself."""
    import mpg.envs as me

    out = {}
    for eid in (env_id, "MPG-GridCorners-BottomLeft-v0"):
        env = gym.make(eid)
        env.reset(seed=0)
        raw = env.unwrapped
        env.action_space.seed(0)
        acts = [env.action_space.sample() for _ in range(16)]
        # The actions as MPGEnv.step hands them to the extension.
        core = [me._discrete_action(a) if raw._discrete else me._box_action(a) for a in acts]
        layers = {}
        k = [0]

        def wrapped():
            k[0] += 1
            if env.step(acts[k[0] & 15])[3]:
                env.reset()

        def unwrapped():
            k[0] += 1
            if raw.step(acts[k[0] & 15])[3]:
                raw.reset()

        def extension():
            k[0] += 1
            if raw._raw.step(core[k[0] & 15])[3]:
                raw.reset()

        for name, f in (("extension (_mpg.Env.step)", extension), ("MPGEnv.step", unwrapped), ("gymnasium.make", wrapped)):
            layers[name] = 1e6 / rate(f, seconds)
        out[eid] = layers
        env.close()
    return out


def vector_rates(make, sizes, modes, seconds):
    rows = []
    for n in sizes:
        for mode in modes:
            v = make(n, mode)
            v.reset(seed=0)
            v.action_space.seed(0)
            acts = [v.action_space.sample() for _ in range(16)]
            k = [0]

            def step():
                k[0] += 1
                v.step(acts[k[0] & 15])

            r = rate(step, seconds) * n
            rows.append({"num_envs": n, "mode": mode, "env_steps_per_s": r})
            print(f"  N={n:3d} {mode:18s}: {r:12,.0f} env-steps/s", flush=True)
            v.close()
    return rows


def make_metaworld(name, seed):
    """One Meta-World MT1 env, its first train task set (as in shared/anchors/metaworld_bench.py)."""
    import metaworld

    mt1 = metaworld.MT1(name, seed=seed)
    env = mt1.train_classes[name]()
    env.set_task(mt1.train_tasks[0])
    return env


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="MPG-DoorLock-v0")
    p.add_argument("--metaworld", metavar="TASK", help="bench Meta-World TASK (e.g. door-lock-v3) instead")
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--sizes", default="1,8,64")
    p.add_argument("--modes", default=None, help="comma list of vector_entry_point,sync,async")
    p.add_argument("--json", action="store_true", help="also print the figures as one JSON line")
    args = p.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    result = {}

    if args.metaworld:
        import warnings

        warnings.filterwarnings("ignore")  # Meta-World's own deprecation noise
        modes = (args.modes or "sync,async").split(",")
        print(f"Meta-World {args.metaworld}:")

        def make(n, mode):
            fns = [functools.partial(make_metaworld, args.metaworld, i) for i in range(n)]
            cls = gym.vector.SyncVectorEnv if mode == "sync" else gym.vector.AsyncVectorEnv
            return cls(fns)

        result = {"env": args.metaworld, "vector": vector_rates(make, sizes, modes, args.seconds)}
    else:
        import mpg

        modes = (args.modes or "vector_entry_point,sync,async").split(",")
        print(f"mpg {mpg.__version__}, one env:")
        layers = single_env_layers(args.env, args.seconds)
        for eid, ls in layers.items():
            print(f"  {eid}: " + ", ".join(f"{k} {v:.2f} us" for k, v in ls.items()), flush=True)
        print(f"{args.env} vector envs:")

        def make(n, mode):
            return gym.make_vec(args.env, num_envs=n, vectorization_mode=mode)

        result = {"env": args.env, "single_us_per_step": layers, "vector": vector_rates(make, sizes, modes, args.seconds)}
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
