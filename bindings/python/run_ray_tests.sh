#!/usr/bin/env bash
# The optional Ray RLlib stage (not in ./test.sh unless MPG_TEST_RAY=1): its own venv
# $REPO/.venv-ray with ray[rllib] and PyTorch (requirements-ray.txt; ~3 GB from PyPI the first
# time), the `mpg` wheel built with maturin, the release `mpg` binary (the reward server the
# example starts), and pytest on tests/test_rllib.py: RLlib's PPO with 2 EnvRunners on the MPG
# reward served by `mpg serve` (examples/python/rllib_ppo_mpg.py --quick), checked against
# in-process scores, and a server that goes away mid-run failing the run. With
# MPG_TEST_RAY=1 (set here) a missing package fails the tests instead of skipping them.
#
#   CARGO_TARGET_DIR=target bindings/python/run_ray_tests.sh [pytest args...]
set -euo pipefail

HERE="$(cd "$(dirname "$0")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/.venv-ray"
PYTHON="${PYTHON:-python3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$REPO/target-py}"
export MPG_TEST_RAY=1
export MPG_TEST_TORCH=0

if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating $VENV"
    "$PYTHON" -m venv "$VENV"
    echo '*' >"$VENV/.gitignore"
fi
PY="$VENV/bin/python"

# gymnasium is left to ray's own pin (1.2.2); mpg accepts any 1.x.
echo "== ray stage: installing $HERE/requirements-ray.txt (first time: ~3 GB download)"
"$PY" -m pip install -q --disable-pip-version-check \
    "maturin>=1.16,<1.17" "numpy>=2.4,<2.5" "pytest>=8,<10" -r "$HERE/requirements-ray.txt"

echo "== building the mpg binary (release) for the reward server"
(cd "$REPO" && cargo build --release --locked --quiet -p mpg-cli --bin mpg)
export MPG_BIN="${MPG_BIN:-$CARGO_TARGET_DIR/release/mpg}"

echo "== building the wheel (release)"
WHEELS="$CARGO_TARGET_DIR/wheels-ray"
rm -rf "$WHEELS"
"$VENV/bin/maturin" build --release --quiet --locked \
    --manifest-path "$HERE/Cargo.toml" --interpreter "$PY" --out "$WHEELS"
"$PY" -m pip install -q --disable-pip-version-check --force-reinstall --no-deps "$WHEELS"/mpg-*.whl

echo "== pytest (ray stage)"
cd "$HERE/tests"
exec "$PY" -m pytest -q -p no:cacheprovider test_rllib.py "$@"
