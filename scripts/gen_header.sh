#!/usr/bin/env bash
# Regenerate include/mpg.h with the pinned cbindgen (installed into .tools/ if missing).
# With --check, fail if the committed header differs from what the code generates.
set -euo pipefail
cd "$(dirname "$0")/.."
CBINDGEN=.tools/bin/cbindgen
if [ ! -x "$CBINDGEN" ] || ! "$CBINDGEN" --version | grep -q '0.29.4'; then
    # --debug: cbindgen only parses one crate (under a second either way), and its debug
    # build compiles in ~35 s against ~80 s for release on 2 cores.
    cargo install --locked cbindgen --version 0.29.4 --root .tools -q --debug
fi
out=include/mpg.h
if [ "${1:-}" = "--check" ]; then
    tmp=$(mktemp)
    "$CBINDGEN" --quiet --config ffi/cbindgen.toml --crate mpg-ffi --output "$tmp" ffi
    if ! diff -u "$out" "$tmp"; then
        echo "include/mpg.h is out of date: run ./scripts/gen_header.sh and commit it" >&2
        rm -f "$tmp"
        exit 1
    fi
    rm -f "$tmp"
else
    "$CBINDGEN" --quiet --config ffi/cbindgen.toml --crate mpg-ffi --output "$out" ffi
fi
