"""PPO from Ray RLlib on MPG-Maze2D-v0, every EnvRunner rewarded by one MPG reward served over HTTP.

The example starts `mpg serve` on a free loopback port (the binary: $MPG_BIN, else
target/release/mpg), makes a Maze2D reward there from expert demos (the target task and a
multi-task pool) and pretrains it, then runs RLlib's PPO (new API stack) on a local Ray
cluster (loopback only, no dashboard, a small object store) with 2 EnvRunners. Each runner
builds its env through `mpg.rllib.EnvCreator` (which imports mpg there) and, at the end of
every sample, sends the batch to the server (`observe`, then `infer`: two requests per batch)
and writes the MPG rewards into the episodes; the driver runs one reward `update` job per
training iteration. Success (the env's own signal) is printed before and after.

Needs `pip install "ray[rllib]==2.61.0" torch` beside the `mpg` wheel:
    python examples/python/rllib_ppo_mpg.py                       # 10 iterations of 2000 steps
    python examples/python/rllib_ppo_mpg.py --quick               # 3 tiny iterations (tests)
    python examples/python/rllib_ppo_mpg.py --reward env          # the same PPO, the env's reward
    python examples/python/rllib_ppo_mpg.py --num-env-runners 1
The run's throughput line (env-steps/s, the share of the iterations spent in reward calls) is
the figure in docs/BENCHMARKS.md. A failing server fails the run (exit status 1), never
training on the env's rewards.
Runtime on this shared 2-core host (load average 10-17): about 35 s with --quick (Ray's start
is ~15 s of it); the defaults 199 s (the reward made and pretrained in 16.5 s, then 10
iterations of 10-14 s; 161.6 env-steps/s, 10.1% of it in reward calls). Maze2D needs far more
steps than 20k: success was 0/8 before and after (`mpg train MPG-Maze2D-v0` is the full loop).
"""
import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

# Ray binds its node (GCS, raylet, object store, workers) to the host's reachable address even
# when asked for 127.0.0.1, unless this switch (Ray's own, for single-node laptops) is off: then
# its node address is the loopback one, inherited by every Ray process. Set before Ray is
# imported (mpg.rllib imports it).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import mpg  # noqa: E402
import mpg.rllib  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV_ID = "MPG-Maze2D-v0"
POOL = ["MPG-Maze2D-Green-v0", "MPG-Maze2D-Blue-v0", "MPG-Maze2D-Yellow-v0"]


def start_server(data_dir):
    binary = os.environ.get("MPG_BIN", str(ROOT / "target" / "release" / "mpg"))
    if not os.path.exists(binary):
        sys.exit(f"error: no mpg binary at {binary} (cargo build --release -p mpg-cli, or set MPG_BIN)")
    proc = subprocess.Popen(
        [binary, "serve", "--addr", "127.0.0.1:0", "--data-dir", str(data_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = proc.stdout.readline()
    if not line.startswith("listening on http://"):
        proc.kill()
        sys.exit(f"error: mpg serve did not start: {line!r}")
    return proc, "http://" + line.split("http://", 1)[1].strip()


def stop_server(proc):
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Recording(mpg.rllib.MPGRewardCallback):
    """--record DIR: each runner writes every batch it rewarded (with where the server logged it),
    and the driver snapshots the server's checkpoint each time the reward changes, so that a test
    can score the same transitions in-process with the weights the server used."""

    record_dir = ""
    model_dir = ""

    def on_algorithm_init(self, **kw):
        super().on_algorithm_init(**kw)
        self._snapshot()

    def on_sample_end(self, **kw):
        super().on_sample_end(**kw)
        b = self.last_batch
        if b is None or kw.get("env_runner") is None:
            return
        start = int(b["observe"]["total_observed"]) - int(b["observe"]["observed"])
        out = pathlib.Path(self.record_dir) / f"batch-{start:09d}.npz"
        np.savez(out, obs=b["obs"], action=b["action"], next_obs=b["next_obs"], done=b["done"], reward=self._episode_rewards(kw["samples"]))

    @staticmethod
    def _episode_rewards(episodes):
        # Read back from the episodes RLlib returns: what the learner trains on.
        return np.concatenate([np.asarray(ep.get_rewards(), np.float32) for ep in episodes if len(ep)])

    def on_train_result(self, **kw):
        super().on_train_result(**kw)
        self._snapshot()

    def _snapshot(self):
        # The reward's checkpoint in the model's directory, as of now: every transition logged
        # from here on is scored with these weights (updates run only between iterations).
        observed = int(self.client.describe()["observed"])
        dst = pathlib.Path(self.record_dir) / f"ckpt-{observed:09d}"
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(self.model_dir, dst, ignore=shutil.ignore_patterns("observed.f32"))


def evaluate(algo, episodes, horizon, seed):
    """Greedy episodes on held-out seeds, in this process; the env's own success signal."""
    import gymnasium
    import torch
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    module = algo.get_module()
    dist_cls = module.get_inference_action_dist_cls()
    env = gymnasium.make(ENV_ID, horizon=horizon)
    wins = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        for _ in range(horizon):
            with torch.no_grad():
                out = module.forward_inference({"obs": torch.as_tensor(obs[None], dtype=torch.float32)})
            a = dist_cls.from_logits(out["action_dist_inputs"]).to_deterministic().sample()[0].numpy()
            obs, _, terminated, truncated, info = env.step(unsquash_action(a, env.action_space))
            if info.get("is_success"):
                wins += 1
                break
            if terminated or truncated:
                break
    env.close()
    return wins


def make_reward(client, quick, pretrain):
    target, pool = (2, 20) if quick else (4, 200)
    config = {"hidden": 64, "lstm_hidden": 32, "batch_size": 64} if quick else {}
    body = {
        "name": client.model,
        "env_id": ENV_ID,
        "method": "mpg",
        "seed": 0,
        "config": config,
        "demos": {"target_episodes": target, "seed": 0, "pool": [[p, pool] for p in POOL]},
    }
    client._json("POST", "/v1/models", body, ok=(201,))
    client.pretrain(pretrain)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reward", choices=["mpg", "env"], default="mpg")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--train-batch", type=int, default=2000, help="env steps per iteration")
    ap.add_argument("--num-env-runners", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=500)
    ap.add_argument("--update-steps", type=int, default=20, help="reward update steps per iteration")
    ap.add_argument("--pretrain", type=int, default=500, help="reward pretraining steps on the demos")
    ap.add_argument("--eval-episodes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="3 iterations of 256 steps (smoke test)")
    ap.add_argument("--record", metavar="DIR", help="write the rewarded batches and the reward's checkpoints (tests)")
    ap.add_argument("--stop-server-before-iteration", type=int, metavar="K", help="fault injection (tests): stop the server before iteration K")
    args = ap.parse_args()
    if args.quick:
        args.iterations, args.train_batch, args.horizon = 3, 256, 100
        args.update_steps, args.eval_episodes, args.pretrain = 2, 2, 20

    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    torch.set_num_threads(1)
    t_start = time.perf_counter()
    data_dir = pathlib.Path(tempfile.mkdtemp(prefix="mpg-rllib-"))
    server, client, callbacks = None, None, None
    algo = None
    try:
        if args.reward == "mpg":
            server, url = start_server(data_dir / "server")
            client = mpg.rllib.RewardClient(url, "maze")
            make_reward(client, args.quick, args.pretrain)
            base = mpg.rllib.MPGRewardCallback
            if args.record:
                os.makedirs(args.record, exist_ok=True)
                base = Recording
            callbacks = mpg.rllib.reward_callback(url, "maze", update_steps=args.update_steps, base=base)
            if args.record:
                callbacks.record_dir = os.path.abspath(args.record)
                callbacks.model_dir = str(data_dir / "server" / "models" / "maze")
            print(f"reward server {url}: model `maze` ready ({time.perf_counter() - t_start:.1f} s)", flush=True)

        ray.init(
            num_cpus=max(2, args.num_env_runners),
            include_dashboard=False,
            object_store_memory=100 * 1024 * 1024,
            _node_ip_address="127.0.0.1",
            runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}},
        )
        print(f"ray node: {ray.util.get_node_ip_address()}", flush=True)
        mpg.rllib.register_envs([ENV_ID])
        config = (
            PPOConfig()
            .environment(ENV_ID, env_config={"horizon": args.horizon})
            .env_runners(num_env_runners=args.num_env_runners, num_envs_per_env_runner=1)
            .learners(num_learners=0)
            .training(
                train_batch_size_per_learner=args.train_batch,
                minibatch_size=min(128, args.train_batch),
                num_epochs=2 if args.quick else 5,
                lr=3e-4,
            )
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64]))
            .fault_tolerance(restart_failed_env_runners=False, ignore_env_runner_failures=False)
            .debugging(seed=args.seed)
        )
        if callbacks is not None:
            config = config.callbacks(callbacks)
        algo = config.build_algo()

        before = evaluate(algo, args.eval_episodes, args.horizon, 10_000)
        print(f"success before: {before}/{args.eval_episodes}", flush=True)
        train_seconds, reward_seconds, update_seconds, steps = 0.0, 0.0, 0.0, 0
        for i in range(args.iterations):
            if args.stop_server_before_iteration == i:
                print(f"stopping the reward server before iteration {i} (fault injection)", flush=True)
                stop_server(server)
            t0 = time.perf_counter()
            result = algo.train()
            dt = time.perf_counter() - t0
            er = result["env_runners"]
            n = int(er["num_env_steps_sampled"])
            # The runners sample in parallel: their reward-call time over the iteration is the
            # busiest runner's at most, and on average the sum over the runners / their count.
            rs = float(er.get("mpg_reward_seconds", 0.0)) / args.num_env_runners
            us = float(result.get("mpg_reward", {}).get("update_seconds", 0.0))
            if i > 0:  # the first iteration includes the runners' warm-up: left out of the rate
                train_seconds, reward_seconds, update_seconds, steps = train_seconds + dt, reward_seconds + rs, update_seconds + us, steps + n
            line = f"iter {i}: {n} env steps in {dt:.2f} s"
            if callbacks is not None:
                line += f", reward calls {rs:.3f} s/runner, update {us:.3f} s, reward mean {np.mean(_rewards(result)):.4f}"
            print(line, flush=True)
        after = evaluate(algo, args.eval_episodes, args.horizon, 10_000)
        print(f"success after: {after}/{args.eval_episodes}", flush=True)

        sampled = int(result["env_runners"]["num_env_steps_sampled_lifetime"])
        if client is not None:
            observed = int(client.describe()["observed"])
            print(f"sampled {sampled} transitions; the server observed {observed}", flush=True)
        if steps:
            share = (reward_seconds + update_seconds) / train_seconds
            print(
                f"throughput: {steps / train_seconds:.1f} env-steps/s with {args.num_env_runners} EnvRunner(s), "
                f"reward {args.reward}; reward calls {100 * reward_seconds / train_seconds:.1f}% + update "
                f"{100 * update_seconds / train_seconds:.1f}% = {100 * share:.1f}% of the iterations after the first",
                flush=True,
            )
        print(f"done: {args.iterations} iterations in {time.perf_counter() - t_start:.1f} s", flush=True)
    except Exception as e:  # noqa: BLE001 - the run's one exit: say why, exit non-zero
        print(f"error: {type(e).__name__}: {_last_line(e)}", file=sys.stderr, flush=True)
        if client is not None and "ActorDied" in type(e).__name__:
            # RLlib ends an EnvRunner whose sample() raised (its error is in the runner's log,
            # streamed above as "(SingleAgentEnvRunner pid=...) ... Worker exception"); the
            # driver sees only the death. Say whether the reward server is the cause.
            time.sleep(3)  # let Ray's log monitor deliver the runner's last lines
            try:
                client.describe()
            except mpg.rllib.RewardServerError as why:
                print(f"error: an EnvRunner died; {why}", file=sys.stderr, flush=True)
        sys.exit(1)
    finally:
        if algo is not None:
            try:
                algo.stop()
            except Exception:  # noqa: BLE001 - dead runners cannot be stopped; the run has failed already
                pass
        ray.shutdown()
        stop_server(server)
        shutil.rmtree(data_dir, ignore_errors=True)


def _last_line(e):
    msg = [m for m in str(e).strip().splitlines() if m.strip()]
    return msg[-1] if msg else repr(e)


def _rewards(result):
    # The mean of the learned rewards the runners wrote this iteration (logged as sums).
    er = result["env_runners"]
    n = er.get("mpg_reward_transitions") or 0
    return [er.get("mpg_reward_sum", 0.0) / n] if n else [float("nan")]


if __name__ == "__main__":
    main()
