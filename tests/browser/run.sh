#!/usr/bin/env bash
# Browser acceptance test of the dashboard (issue 31): `mpg serve --runs` on a temp dir on
# 127.0.0.1, a short `mpg train` writing into it, and headless Chromium (Debian's package,
# installed here if missing) checking that the run appears, that its curve grows while it
# trains, that a reward map and the episode animation render, and that the console is clean.
# Writes the screenshot to docs/dashboard.png. Bounded: three minutes.
#
# usage: tests/browser/run.sh            (after `cargo build --release -p mpg-cli`)
#        MPG=path/to/mpg tests/browser/run.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
MPG=${MPG:-target/release/mpg}
SHOT=${SHOT:-docs/dashboard.png}
STEPS=${STEPS:-24576}
[ -x "$MPG" ] || { echo "browser: no $MPG (cargo build --release -p mpg-cli first)" >&2; exit 1; }

if ! command -v chromium >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    echo "browser: installing Debian's chromium"
    apt-get install -y --no-install-recommends chromium >/dev/null 2>&1 \
      || { apt-get update >/dev/null && apt-get install -y --no-install-recommends chromium >/dev/null; }
  else
    echo "browser: SKIPPED: no chromium and no apt-get to install it"
    exit 0
  fi
fi
# The driver speaks the DevTools protocol over Chromium's --remote-debugging-pipe with
# Python's standard library alone.
PYTHON=${PYTHON:-python3}
# What the run's row must show: the commit the binary records (`–` when it knows none).
COMMIT=$("$MPG" --version | sed -n 's/.*(commit \(.*\))$/\1/p')
case "$COMMIT" in ""|unknown) COMMIT="–" ;; esac

tmp=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$tmp" 2>/dev/null || { sleep 1; rm -rf "$tmp" || true; }
}
trap cleanup EXIT
mkdir -p "$tmp/runs"

"$MPG" serve --addr 127.0.0.1:0 --runs "$tmp/runs" --data-dir "$tmp/mpg-data" >"$tmp/serve.out" 2>"$tmp/serve.err" &
pids+=($!)
url=""
for _ in $(seq 100); do
  url=$(sed -n 's/^dashboard on //p' "$tmp/serve.out")
  [ -n "$url" ] && break
  sleep 0.1
done
[ -n "$url" ] || { echo "browser: the server did not start:"; cat "$tmp/serve.err"; exit 1; }
echo "browser: $url"

# Small networks; an evaluation and a checkpoint (so a curve line) every iteration.
CONFIG='{"train": {"num_envs": 4, "rollout_steps": 64, "policy_hidden": [32, 32],
  "critic_hidden": [32, 32], "bc": {"pretrain_steps": 20}, "eval": {"episodes": 4,
  "every_iterations": 1}, "checkpoint_every": 1}, "reward": {"hidden": 32, "lstm_hidden": 16,
  "demo_len": 8, "batch_size": 32}, "loop": {"pretrain_steps": 5, "warmup_steps": 256,
  "updates_per_iteration": 2, "probe_episodes": 0}}'
"$MPG" train MPG-GridCorners-BottomLeft-v0 --method mpg --seed 0 --steps "$STEPS" \
  --data "$tmp/data" --out "$tmp/runs/mpg-s0" --config "$CONFIG" --json \
  >"$tmp/train.out" 2>"$tmp/train.err" &
pids+=($!)

mkdir -p "$(dirname "$SHOT")"
timeout 170 "$PYTHON" tests/browser/driver.py "$(command -v chromium)" "$url" mpg-s0 "$SHOT" "$tmp/profile" "$COMMIT" || {
  echo "browser: FAILED; train stderr:"; tail -5 "$tmp/train.err"; echo "serve stderr:"; tail -5 "$tmp/serve.err"; exit 1;
}
echo "browser: ok"
