#!/usr/bin/env bash
# Run every fuzz target for a bounded time: fuzz/run.sh [SECONDS_PER_TARGET] [TARGET...]
# (default MPG_FUZZ_SECONDS or 60 s, every target of `cargo fuzz list`). Each target starts
# from its committed seeds (fuzz/seeds/<target>, read-only) in a scratch corpus, so the tree
# stays clean; a crash leaves its input in fuzz/artifacts/<target>/ and fails the run. Needs a
# nightly toolchain; installs cargo-fuzz if it is missing. Prints each target's executions.
set -euo pipefail
cd "$(dirname "$0")"
SECS=${1:-${MPG_FUZZ_SECONDS:-60}}
shift || true
if ! cargo fuzz --version > /dev/null 2>&1; then
    cargo install cargo-fuzz --locked
fi
TARGETS=("$@")
if [ ${#TARGETS[@]} -eq 0 ]; then
    mapfile -t TARGETS < <(cargo +nightly fuzz list)
fi
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
for t in "${TARGETS[@]}"; do
    mkdir -p "$WORK/$t"
    seeds=()
    [ -d "seeds/$t" ] && seeds=("seeds/$t")
    echo "-- fuzz $t for ${SECS} s"
    # -timeout: an input that takes 10 s is a hang worth reporting; -rss_limit_mb bounds memory
    # so an input that allocates without bound is a crash, not a swapped machine.
    if ! cargo +nightly fuzz run "$t" "$WORK/$t" "${seeds[@]}" -- \
        -max_total_time="$SECS" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        > "$WORK/$t.log" 2>&1; then
        tail -40 "$WORK/$t.log" >&2
        echo "fuzz target $t failed (input in fuzz/artifacts/$t/)" >&2
        exit 1
    fi
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$WORK/$t.log" | tail -1)
    echo "   $t: ${execs:-?} executions, 0 crashes, corpus $(ls "$WORK/$t" | wc -l) inputs"
done
