#!/usr/bin/env bash
# Build the `mpg` wheel and run the Python tests, from a machine with only the Rust
# toolchain, gcc and Python 3.11 (PyPI reachable). Creates or reuses $REPO/.venv and reuses
# the cargo target dir $REPO/target-py, so a rerun only rebuilds what changed.
#
#   bindings/python/run_tests.sh [pytest args...]
set -euo pipefail

HERE="$(cd "$(dirname "$0")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv"
PYTHON="${PYTHON:-python3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$REPO/target-py}"

if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"

# Pinned test dependencies; pip is quiet and quick when they are already there.
"$PY" -m pip install -q --disable-pip-version-check \
    "maturin>=1.16,<1.17" "numpy>=2.4,<2.5" "gymnasium==1.4.0" "pytest>=8,<10"

echo "== building the wheel (release)"
WHEELS="$CARGO_TARGET_DIR/wheels"
rm -rf "$WHEELS"
"$VENV/bin/maturin" build --release --quiet --locked \
    --manifest-path "$HERE/Cargo.toml" --interpreter "$PY" --out "$WHEELS"
"$PY" -m pip install -q --disable-pip-version-check --force-reinstall --no-deps "$WHEELS"/mpg-*.whl

echo "== pytest"
# Run from the tests folder so `import mpg` is the installed wheel, not the source tree.
cd "$HERE/tests"
exec "$PY" -m pytest -q -p no:cacheprovider "$@"
