"""`mpg train` writes TensorBoard event files that TensorBoard's own reader reads, with the
values of the run's curve.jsonl and curve.csv.

Uses $MPG_CLI or the repository's target/release/mpg; skipped when neither is built."""

import csv
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest
from tensorboard.backend.event_processing import event_accumulator, event_file_loader

REPO = pathlib.Path(__file__).resolve().parents[3]
CLI = os.environ.get("MPG_CLI") or str(REPO / "target" / "release" / "mpg")

# The plumbing budget of cli/tests/train.rs: small networks, 4 iterations, 3 evaluations.
SMALL = {
    "train": {
        "num_envs": 4,
        "rollout_steps": 64,
        "policy_hidden": [32, 32],
        "critic_hidden": [32, 32],
        "bc": {"pretrain_steps": 20},
        "eval": {"episodes": 4, "every_iterations": 2},
    },
    "reward": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32},
    "loop": {"pretrain_steps": 5, "warmup_steps": 256, "updates_per_iteration": 2},
}

# The diagnostics of train/src/diagnostics.rs (KEYS) that the grid run reports on its
# evaluation rows.
DIAGNOSTICS = ["prox_rank_expert", "prox_violation_share", "disc_auc_policy", "prox_lp_mae"]


def f32(x):
    return float(np.float32(x))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tb")
    out = tmp / "run"
    subprocess.run(
        [CLI, "train", "MPG-GridCorners-BottomLeft-v0", "--method", "mpg", "--steps", "1024",
         "--data", str(tmp / "data"), "--out", str(out), "--config", json.dumps(SMALL), "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    rows = [json.loads(line) for line in (out / "curve.jsonl").read_text().splitlines() if line]
    with open(out / "curve.csv", newline="") as f:
        table = list(csv.DictReader(f))
    files = sorted((out / "tb").glob("events.out.tfevents.*"))
    assert len(files) == 1, files
    return rows, table, files[0]


pytestmark = pytest.mark.skipif(
    not os.access(CLI, os.X_OK), reason=f"the Rust CLI is not built ({CLI})"
)


def test_the_file_opens_with_its_version(run):
    _, _, path = run
    events = list(event_file_loader.EventFileLoader(str(path)).Load())
    assert events[0].file_version == "brain.Event:2"
    assert all(e.wall_time > 1.6e9 for e in events)
    assert len(events) > 1


def test_tensorboard_finds_the_curve_scalars(run):
    rows, table, path = run
    acc = event_accumulator.EventAccumulator(str(path.parent), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])

    def series(tag):
        assert tag in tags, f"{tag} not in {sorted(tags)}"
        return {e.step: e.value for e in acc.Scalars(tag)}

    evals = [r for r in rows if r.get("eval")]
    assert len(evals) == 3, "before training, and after iterations 2 and 4"
    for tag, key in [
        ("eval/success_rate", "success_rate"),
        ("eval/return", "mean_return"),
        ("eval/episode_length", "mean_length"),
    ]:
        got = series(tag)
        assert got == {r["env_steps"]: f32(r["eval"][key]) for r in evals}, tag

    trained = [r for r in rows if r["iteration"] > 0]
    assert len(trained) == 4
    for tag, key in [
        ("loss/policy", "policy_loss"),
        ("loss/value", "value_loss"),
        ("loss/entropy", "entropy"),
        ("loss/bc", "bc_loss"),
        ("ppo/approx_kl", "approx_kl"),
        ("ppo/clip_fraction", "clip_fraction"),
        ("reward/mean", "reward_mean"),
        ("perf/env_steps_per_s", "env_steps_per_s"),
    ]:
        got = series(tag)
        assert got == {r["env_steps"]: f32(r[key]) for r in trained}, tag
    assert series("bc/weight") == {r["env_steps"]: f32(r["bc_weight"]) for r in rows}

    # The reward's own figures: its losses once warm, the proximity diagnostics on the
    # evaluation rows.
    for key in ["disc_loss", "prox_loss"]:
        want = {r["env_steps"]: f32(r["reward_stats"][key]) for r in trained
                if isinstance(r["reward_stats"].get(key), float)}
        assert want, key
        assert series(f"reward/{key}") == want, key
    # The reward's two components, on the evaluation rows beside the diagnostics.
    for key in ["d_term_mean", "shaping_mean"]:
        want = {r["env_steps"]: f32(r["reward_stats"][key]) for r in rows
                if key in r["reward_stats"]}
        assert want, key
        assert series(f"reward/{key}") == want, key
    for key in DIAGNOSTICS:
        want = {r["env_steps"]: f32(r["reward_stats"][key]) for r in rows
                if key in r["reward_stats"]}
        assert want, key
        assert series(f"diagnostics/{key}") == want, key

    # And the CSV's columns agree (the CSV rounds throughput to 0.1, so not that one).
    by_step = {int(t["env_steps"]): t for t in table}
    for step, v in series("eval/success_rate").items():
        assert f32(by_step[step]["success_rate"]) == v
    for step, v in series("loss/policy").items():
        assert f32(by_step[step]["policy_loss"]) == v
