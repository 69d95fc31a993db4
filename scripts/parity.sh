#!/usr/bin/env bash
# Record what a build of `mpg` produces, bit for bit, so that a refactor can be checked
# against the binary from before it.
#
#   scripts/parity.sh record OUT [MPG]   run MPG (default target/release/mpg) and write OUT/
#   scripts/parity.sh check REF [MPG]    record into a temp dir and compare with REF/
#   scripts/parity.sh manifest REF       the sha256 of every file of a recording, one a line
#   scripts/parity.sh verify FILE [MPG]  record into a temp dir and compare with a manifest
#
# docs/parity/769155a.sha256 is the manifest of the binary from before the restructure of
# issue 29 (commit 769155a); every commit of that restructure verifies against it.
#
# What is recorded: every id's observations as IEEE-754 bits under the expert and random
# policies, the family defaults (`--print-config`), the preset datasets' bytes, and three
# short `mpg train` runs (Maze2D, DoorLock, the grid; seed 0): the final policy's and the
# reward checkpoint's weights, every success figure of the run, and the trained reward's
# per-step scores along a rollout. Timings are left out; nothing else is.
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:?usage: parity.sh record|check|manifest|verify DIR [MPG]}
dir=${2:?usage: parity.sh record|check DIR [MPG]}
mpg=$(realpath "${3:-target/release/mpg}")
steps=${PARITY_STEPS:-16384}

# Timings (seconds, rates) and output paths: the only fields that may differ between runs.
untimed='del(.. | objects | .files?, .wall_clock_s?, .total_s?, .env_steps_per_s?, .loop_env_steps_per_s?,
    .reward_pretrain_s?, .disc_seconds?, .prox_seconds?, .score_seconds?, .seconds?, .loop_time?,
    .rollout_s?, .reward_s?, .update_s?)'

record() {
    local out=$1 data=$1/data
    mkdir -p "$out/rollouts" "$out/configs" "$out/runs"
    "$mpg" envs --json | jq -r '.[].id' > "$out/ids.txt"
    while read -r id; do
        "$mpg" rollout "$id" --seed 3 --steps 300 --policy expert > "$out/rollouts/$id.expert"
        "$mpg" rollout "$id" --seed 5 --steps 300 --policy random > "$out/rollouts/$id.random"
    done < "$out/ids.txt"
    local runs=(MPG-Maze2D-v0 MPG-DoorLock-v0 MPG-GridCorners-BottomLeft-v0)
    for id in "${runs[@]}"; do
        "$mpg" train "$id" --print-config > "$out/configs/$id.json"
    done
    for id in "${runs[@]}"; do
        local run=$out/work/$id
        "$mpg" train "$id" --seed 0 --steps "$steps" --data "$data" --out "$run" --json > /dev/null
        # Every figure of the run and its curve, without the wall-clock ones.
        jq -S "$untimed" "$run/result.json" > "$out/runs/$id.result.json"
        jq -cS "$untimed" "$run/curve.jsonl" > "$out/runs/$id.curve.jsonl"
        sha256sum < "$run/policy.safetensors" | cut -d' ' -f1 > "$out/runs/$id.policy.sha256"
        (cd "$run/checkpoint" && find . -name '*.safetensors' -print0 | sort -z | xargs -0 sha256sum) \
            > "$out/runs/$id.checkpoint.sha256"
        "$mpg" rollout "$id" --seed 7 --steps 200 --policy "$run/policy.safetensors" \
            --reward "$run/checkpoint" --format json > "$out/runs/$id.scores.json"
    done
    (cd "$data" && find . -name '*.npz' -print0 | sort -z | xargs -0 sha256sum) > "$out/datasets.sha256"
}

manifest() {
    (cd "$1" && find . -path ./work -prune -o -path ./data -prune -o -type f -print0 \
        | sort -z | xargs -0 sha256sum)
}

case $mode in
    record) record "$dir" ;;
    manifest) manifest "$dir" ;;
    verify)
        tmp=$(mktemp -d)
        record "$tmp"
        if diff <(manifest "$tmp") "$dir"; then
            echo "parity: identical to $dir"
            rm -rf "$tmp"
        else
            echo "parity: differs from $dir (new recording kept in $tmp)" >&2
            exit 1
        fi
        ;;
    check)
        tmp=$(mktemp -d)
        record "$tmp"
        if diff -r -q -x work -x data "$dir" "$tmp"; then
            echo "parity: identical to $dir"
            rm -rf "$tmp"
        else
            echo "parity: differs from $dir (new recording kept in $tmp)" >&2
            exit 1
        fi
        ;;
    *) echo "usage: parity.sh record|check|manifest|verify DIR [MPG]" >&2; exit 2 ;;
esac
