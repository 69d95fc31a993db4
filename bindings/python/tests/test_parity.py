"""Python episodes are bit-identical to the Rust CLI's (`mpg rollout`) for the same seed.

Uses $MPG_CLI or the repository's target/release/mpg; skipped when neither is built."""

import os
import pathlib
import subprocess

import gymnasium as gym
import numpy as np
import pytest

import mpg  # noqa: F401

REPO = pathlib.Path(__file__).resolve().parents[3]
CLI = os.environ.get("MPG_CLI") or str(REPO / "target" / "release" / "mpg")


def cli_rollout(env_id, seed, steps):
    out = subprocess.run(
        [CLI, "rollout", env_id, "--seed", str(seed), "--steps", str(steps), "--format", "bits"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    rows = [[int(h, 16) for h in line.split()] for line in out.splitlines() if line.strip()]
    return np.array(rows, dtype=np.uint32).view(np.float32)


def py_rollout(env_id, seed, steps):
    env = gym.make(env_id)
    policy = env.unwrapped.expert()
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    out = [obs]
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(policy(obs))
        out.append(obs)
        if term or trunc:
            break
    return np.stack(out)


@pytest.mark.skipif(not os.access(CLI, os.X_OK), reason=f"the Rust CLI is not built ({CLI})")
@pytest.mark.parametrize("env_id,seed", [("MPG-Maze2D-v0", 3), ("MPG-GridCorners-BottomLeft-v0", 5)])
def test_same_episode_as_the_rust_cli(env_id, seed):
    rust = cli_rollout(env_id, seed, 200)
    py = py_rollout(env_id, seed, 200)
    assert rust.shape == py.shape, (rust.shape, py.shape)
    assert np.array_equal(rust.view(np.uint32), py.view(np.uint32))
