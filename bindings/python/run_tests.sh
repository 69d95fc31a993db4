#!/usr/bin/env bash
# Build the `mpg` wheel and run the Python tests, from a machine with only the Rust
# toolchain, gcc and Python 3.11 (PyPI reachable). Creates or reuses $REPO/.venv and reuses
# the cargo target dir $REPO/target-py, so a rerun only rebuilds what changed.
#
#   bindings/python/run_tests.sh [pytest args...]
#   bindings/python/run_tests.sh --torch [pytest args...]
#
# --torch is the optional stage (not in ./test.sh unless MPG_TEST_TORCH=1): its own venv
# $REPO/.venv-torch with PyTorch (CPU use, but PyPI's wheel brings ~2.8 GB of CUDA libraries),
# stable-baselines3, torchrl, matplotlib, minari and imitation (requirements-torch.txt), and
# the same pytest run, in which SB3's check_env on every id, torchrl's GymEnv, the examples,
# the Minari round trip and imitation's RewardVecEnvWrapper run too, and fail, rather than
# skip, where a package is missing.
set -euo pipefail

HERE="$(cd "$(dirname "$0")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
TORCH=0
if [ "${1:-}" = "--torch" ]; then
    TORCH=1
    shift
fi
# Read by tests/conftest.py; set here either way so that a stray MPG_TEST_TORCH=1 in the
# environment cannot turn the core stage's skips into failures.
export MPG_TEST_TORCH=$TORCH
if [ $TORCH = 1 ]; then VENV="$REPO/.venv-torch"; else VENV="$REPO/.venv"; fi
PYTHON="${PYTHON:-python3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$REPO/target-py}"

if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating $VENV"
    "$PYTHON" -m venv "$VENV"
    echo '*' >"$VENV/.gitignore" # keep git status clean (only .venv is in the top .gitignore)
fi
PY="$VENV/bin/python"

# Pinned test dependencies; pip is quiet and quick when they are already there.
"$PY" -m pip install -q --disable-pip-version-check \
    "maturin>=1.16,<1.17" "numpy>=2.4,<2.5" "gymnasium==1.4.0" "pytest>=8,<10"
# TensorBoard's own event reader for test_tensorboard.py. The reader needs only protobuf and
# absl-py besides numpy; --no-deps leaves out what TensorBoard's server brings (grpcio,
# tensorboard-data-server, pillow, werkzeug, markdown: ~65 MB the reader never imports), so
# this adds ~16 MB (tensorboard 12 MB, protobuf, absl-py).
"$PY" -m pip install -q --disable-pip-version-check "protobuf==7.37.1" "absl-py==2.5.1"
"$PY" -m pip install -q --disable-pip-version-check --no-deps "tensorboard==2.21.0"
if [ $TORCH = 1 ]; then
    echo "== torch stage: installing $HERE/requirements-torch.txt (first time: ~2.8 GB download)"
    "$PY" -m pip install -q --disable-pip-version-check -r "$HERE/requirements-torch.txt"
    # imitation 1.0.1 (the newest) pins gymnasium~=0.29 and stable-baselines3~=2.2.1, which
    # would downgrade both; its reward wrapper needs only numpy, torch and SB3.
    "$PY" -m pip install -q --disable-pip-version-check --no-deps "imitation==1.0.1"
fi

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
