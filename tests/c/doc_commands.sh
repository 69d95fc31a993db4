#!/usr/bin/env bash
# Run docs/ABI.md's shell blocks verbatim, so the commands the page gives a new user work as
# written: its first ```c block becomes example.c, then every ```sh block runs, in order, in
# one bash, from a scratch directory that looks like the repository root (inside target/, so
# cargo finds the workspace and nothing in the tree is written). Expects the release build.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
DOC=$ROOT/docs/ABI.md
WORK=$ROOT/target/abi-doc
rm -rf "$WORK"
mkdir -p "$WORK"
trap 'rm -rf "$WORK"' EXIT
for d in include scripts examples target; do ln -s "$ROOT/$d" "$WORK/$d"; done

# The fenced blocks of one language, in order, separated by nothing.
blocks() { awk -v lang="$1" '/^```/ { if (on) { on = 0; next } if ($0 == "```" lang) { on = 1; n++; next } } on && (want == 0 || n == want)' want="${2:-0}" "$DOC"; }
blocks c 1 > "$WORK/example.c"
blocks sh > "$WORK/commands.sh"
[ -s "$WORK/example.c" ] && [ -s "$WORK/commands.sh" ] || { echo "no c/sh blocks in $DOC" >&2; exit 1; }
echo "-- docs/ABI.md's commands, verbatim:"
sed 's/^/   $ /' "$WORK/commands.sh"
# A clean environment for what the page says to set (a caller's LD_LIBRARY_PATH would hide
# a missing soname link).
(cd "$WORK" && env -u LD_LIBRARY_PATH -u PKG_CONFIG_PATH bash -euo pipefail commands.sh) > "$WORK/out.txt" 2>&1 || {
    cat "$WORK/out.txt" >&2
    echo "docs/ABI.md's commands failed" >&2
    exit 1
}
# The example's own output: the expert solves the maze; the loop reports its iterations.
grep -qx "success: 1" "$WORK/out.txt" || { cat "$WORK/out.txt" >&2; echo "example.c did not print 'success: 1'" >&2; exit 1; }
grep -q "^iteration 2:" "$WORK/out.txt" || { cat "$WORK/out.txt" >&2; echo "reward_loop did not finish" >&2; exit 1; }
echo "docs/ABI.md's commands work as written"
