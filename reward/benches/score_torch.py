"""Batched MPG reward scoring: `mpg bench reward` against the same networks in PyTorch.

The PyTorch side computes what `RewardModel::score` computes, the same way a careful PyTorch
user would: the (s, a) MLP (2x256 tanh), the first head layer with the demo embeddings'
share precomputed per scored demo, tanh, the second head layer and a sigmoid averaged over
the scored demos; the proximity MLP (2x256 tanh, sigmoid) on s and s' in one pass; and
R = d + lambda * (p(s) - p(s')). Weights are random (speed does not depend on them), the
shapes come from the Rust side's own report, and both sides score the same batch size on
the same number of threads, alternating for a few rounds so that both see the same machine.

    .venv-torch/bin/python reward/benches/score_torch.py --mpg target/release/mpg \\
        --env MPG-Maze2D-v0 --batch 4096 --rounds 3

Prints one JSON line per measurement and a summary with the ratio of the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time


def torch_side(shape: dict, batch: int, seconds: float, threads: int) -> dict:
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    od, ad, h = shape["obs_dim"], shape["act_dim"], shape["hidden"]
    k = max(shape["scored_demos"], 1)
    lam = shape["lambda"]
    lin = torch.nn.Linear
    sa_mlp = torch.nn.Sequential(lin(od + ad, h), torch.nn.Tanh(), lin(h, h), torch.nn.Tanh())
    w_sa = torch.randn(h, h) / h**0.5
    consts = torch.randn(k, h)
    head2 = lin(h, 1)
    prox = torch.nn.Sequential(
        lin(od, h), torch.nn.Tanh(), lin(h, h), torch.nn.Tanh(), lin(h, 1), torch.nn.Sigmoid()
    )
    obs = torch.randn(batch, od)
    act = torch.randn(batch, ad)
    nxt = torch.randn(batch, od)

    def score():
        z = sa_mlp(torch.cat([obs, act], 1)) @ w_sa
        t = torch.tanh(z.unsqueeze(1) + consts.unsqueeze(0))
        d = torch.sigmoid(head2(t).squeeze(-1)).mean(1)
        p = prox(torch.cat([obs, nxt], 0)).squeeze(-1)
        return d + lam * (p[:batch] - p[batch:])

    with torch.inference_mode():
        score()
        calls, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            score()
            calls += 1
        dt = time.perf_counter() - t0
    return {
        "side": "pytorch",
        "torch": torch.__version__,
        "batch": batch,
        "threads": threads,
        "calls": calls,
        "seconds": dt,
        "transitions_per_sec": calls * batch / dt,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mpg", default="target/release/mpg", help="the mpg binary")
    ap.add_argument("--env", default="MPG-Maze2D-v0")
    ap.add_argument("--method", default="mpg")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--data", default="data", help="demo directory for `mpg bench reward`")
    ap.add_argument("--torch-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--shape", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.torch_only:
        # A fresh process per measurement, so its peak RSS is its own.
        print(json.dumps(torch_side(json.loads(a.shape), a.batch, a.seconds, a.threads)))
        return 0
    rust_cmd = [
        a.mpg, "bench", "reward", "--env", a.env, "--method", a.method,
        "--batch", str(a.batch), "--seconds", str(a.seconds),
        "--threads", str(a.threads), "--data", a.data, "--json",
    ]
    ours, theirs = [], []
    for _ in range(a.rounds):
        r = json.loads(subprocess.run(rust_cmd, check=True, capture_output=True, text=True).stdout)
        r["side"] = "mpg"
        print(json.dumps(r), flush=True)
        ours.append(r)
        t = json.loads(subprocess.run(
            [sys.executable, __file__, "--torch-only", "--shape", json.dumps(r["shape"]),
             "--batch", str(a.batch), "--seconds", str(a.seconds), "--threads", str(a.threads)],
            check=True, capture_output=True, text=True).stdout)
        print(json.dumps(t), flush=True)
        theirs.append(t)
    m_ours = statistics.median(r["transitions_per_sec"] for r in ours)
    m_theirs = statistics.median(t["transitions_per_sec"] for t in theirs)
    flops = ours[0]["flops_per_transition"]
    print(json.dumps({
        "summary": True,
        "env": a.env,
        "batch": a.batch,
        "threads": a.threads,
        "mpg_transitions_per_sec": m_ours,
        "pytorch_transitions_per_sec": m_theirs,
        "ratio": m_ours / m_theirs,
        "mpg_gflops": m_ours * flops / 1e9,
        "pytorch_gflops": m_theirs * flops / 1e9,
        "mpg_peak_rss_mib": max(r["peak_rss_mib"] or 0 for r in ours),
        "pytorch_peak_rss_mib": max(t["peak_rss_mib"] for t in theirs),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
