"""Every example in examples/python/ runs, on its tiny `--quick` budget, in a fresh process
with the installed wheel. Those that need PyTorch or matplotlib run in the torch stage."""

import pathlib
import struct
import subprocess
import sys

import pytest

from conftest import need

EXAMPLES = pathlib.Path(__file__).resolve().parents[3] / "examples" / "python"


def run(script, *args, cwd):
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_gymnasium_quickstart(tmp_path):
    out = run("gymnasium_quickstart.py", cwd=tmp_path)
    assert "success: True" in out and "batch obs shape: (256," in out


def test_sb3_ppo_mpg_reward(tmp_path):
    need("stable_baselines3")
    out = run("sb3_ppo_mpg_reward.py", "--quick", cwd=tmp_path)
    assert "done: 256 steps" in out
    assert "reward updates on 256 policy transitions" in out  # the reward trained online


def test_torchrl_ppo(tmp_path):
    need("torchrl")
    out = run("torchrl_ppo.py", "--quick", cwd=tmp_path)
    assert "observation spec: BoundedContinuous (42,) torch.float32" in out
    assert "iter 1:" in out and "done: 256 frames" in out


def test_torchrl_ppo_on_the_mpg_reward(tmp_path):
    need("torchrl")
    out = run("torchrl_ppo.py", "--quick", "--mpg-reward", cwd=tmp_path)
    # The learned reward is dense: a mean reward of exactly 0 would mean the env's own.
    rewards = [float(line.split("mean reward ")[1].split(",")[0]) for line in out.splitlines() if line.startswith("iter ")]
    assert len(rewards) == 2 and all(r > 0 for r in rewards)


def test_plot_reward_components(tmp_path):
    need("matplotlib")
    out = run("plot_reward_components.py", "--quick", "--out", "rc.png", cwd=tmp_path)
    png = (tmp_path / "rc.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert (width, height) == (800, 800)
    assert "expert: mean d(s,a)" in out and "random: mean d(s,a)" in out
