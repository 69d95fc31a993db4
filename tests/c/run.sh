#!/usr/bin/env bash
# Build and run the C and C++ tests against libmpg.so (release), under valgrind memcheck, and
# check that a C rollout equals the CLI's bit for bit. Expects `cargo build --release -p
# mpg-ffi -p mpg-cli` to have run (./test.sh does).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
PROFILE=${MPG_PROFILE:-release}
LIB=$ROOT/target/$PROFILE
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
CFLAGS=(-Wall -Wextra -Werror -pedantic -O1 -g -I"$ROOT/include" -I"$ROOT/tests/c")

echo "-- build (C99, C++17, -Wall -Wextra -Werror)"
gcc -std=c99 "${CFLAGS[@]}" "$ROOT/tests/c/test_mpg.c" -L"$LIB" -lmpg -lm -o "$OUT/test_mpg"
gcc -std=c99 "${CFLAGS[@]}" "$ROOT/tests/c/test_reward.c" -L"$LIB" -lmpg -lm -o "$OUT/test_reward"
g++ -std=c++17 "${CFLAGS[@]}" "$ROOT/tests/c/test_cpp.cpp" -L"$LIB" -lmpg -o "$OUT/test_cpp"
# The header must also compile as C++ on its own (cpp_compat guards).
printf '#include "mpg.h"\n#include "mpg.h"\nint main(void){return (int)mpg_registry_len() < 0;}\n' > "$OUT/twice.c"
gcc -std=c99 "${CFLAGS[@]}" "$OUT/twice.c" -L"$LIB" -lmpg -o "$OUT/twice_c"
g++ -std=c++17 "${CFLAGS[@]}" -x c++ "$OUT/twice.c" -L"$LIB" -lmpg -o "$OUT/twice_cpp"
for ex in "$ROOT"/examples/c/*.c; do
    [ -e "$ex" ] || continue
    gcc -std=c99 "${CFLAGS[@]}" "$ex" -L"$LIB" -lmpg -lm -o "$OUT/$(basename "$ex" .c)"
done
for ex in "$ROOT"/examples/cpp/*.cpp; do
    [ -e "$ex" ] || continue
    g++ -std=c++17 "${CFLAGS[@]}" "$ex" -L"$LIB" -lmpg -o "$OUT/$(basename "$ex" .cpp)"
done

# The binaries ask for the soname (libmpg.so.0), as an installed program would.
mkdir -p "$OUT/lib"
ln -s "$LIB/libmpg.so" "$OUT/lib/$(readelf -d "$LIB/libmpg.so" | sed -n 's/.*soname: \[\(.*\)\]/\1/p')"
export LD_LIBRARY_PATH=$OUT/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
VG=(valgrind --quiet --error-exitcode=99 --leak-check=full --show-leak-kinds=definite --errors-for-leak-kinds=definite)

echo "-- C tests under valgrind"
"${VG[@]}" "$OUT/test_mpg" "$OUT" "$OUT/parity_c.txt"
echo "-- C reward tests under valgrind"
"${VG[@]}" "$OUT/test_reward" "$OUT"
echo "-- C++ tests under valgrind"
"${VG[@]}" "$OUT/test_cpp" "$OUT"
for ex in "$ROOT"/examples/c/*.c "$ROOT"/examples/cpp/*.cpp; do
    [ -e "$ex" ] || continue
    name=$(basename "${ex%.*}")
    echo "-- example $name under valgrind"
    "${VG[@]}" "$OUT/$name" > /dev/null
done

echo "-- parity: C rollout == mpg rollout (MPG-Maze2D-v0, seed 3, expert, 200 steps)"
"$ROOT/target/$PROFILE/mpg" rollout MPG-Maze2D-v0 --seed 3 --steps 200 --policy expert > "$OUT/parity_cli.txt"
if ! cmp -s "$OUT/parity_c.txt" "$OUT/parity_cli.txt"; then
    echo "C and CLI rollouts differ" >&2
    diff "$OUT/parity_c.txt" "$OUT/parity_cli.txt" | head -5 >&2
    exit 1
fi
echo "C/C++ tests passed"
