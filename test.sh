#!/usr/bin/env bash
# Every test of the project, from a fresh machine with only the Rust toolchain, gcc and
# Python 3.11. CI (.ci/run) calls exactly this.
set -euo pipefail
cd "$(dirname "$0")"

# Each stage's start is stamped with the seconds since the script began, so a CI log
# shows where the time goes (CI must stay well under 30 minutes on 2 cores).
T0=$SECONDS
step() { printf '\n== [%4ds] %s\n' "$((SECONDS - T0))" "$*"; }

step "format"
cargo fmt --all --check

step "clippy (warnings denied)"
cargo clippy --all-targets --locked -- -D warnings

# One release build serves the unit tests, the physics-heavy tests (gated on
# debug_assertions) and the CLI acceptance checks: debug physics is far too slow.
step "cargo test --release"
cargo test --release --locked

step "C ABI: header up to date, C/C++ tests under valgrind, C/CLI parity"
./scripts/gen_header.sh --check
# The library on its own, as docs/ABI.md's commands build it (with mpg-cli in the same build,
# features unify differently and the doc check would rebuild it). target/release/mpg, which
# the parity checks below and the later stages run, is the one `cargo test` built for the CLI's
# integration tests: building it again with `-p mpg-cli` would resolve other features (no
# dev-dependencies) and recompile the physics and maths crates for nothing (~3.5 min on CI).
cargo build --release --locked -q -p mpg-ffi
tests/c/run.sh
tests/c/doc_commands.sh

# The wheel reuses the release build above (same target dir and profile).
step "Python package: maturin wheel in .venv, pytest (check_env on every id, parity, errors)"
CARGO_TARGET_DIR="$PWD/target" bindings/python/run_tests.sh

# A client the project did not write, with its defaults (binary tensors included).
step "Open Inference Protocol: NVIDIA tritonclient (JSON and binary tensors) against mpg serve"
.venv/bin/python -m pip install -q --disable-pip-version-check "tritonclient[http]==2.75.0"
MPG_BIN="$PWD/target/release/mpg" .venv/bin/python -m pytest -q -p no:cacheprovider \
    server/tests/python/test_tritonclient.py

# The dashboard in a real browser: Debian's chromium (installed by the script if missing),
# `mpg serve --runs` beside a short `mpg train`, the page checked over the DevTools protocol.
step "dashboard: headless Chromium against mpg serve --runs while a run trains"
SHOT="${TMPDIR:-/tmp}/mpg-dashboard.png" tests/browser/run.sh

# Opt-in (PyTorch is ~2.8 GB from PyPI): SB3 check_env, torchrl, examples, Minari, imitation.
if [ "${MPG_TEST_TORCH:-}" = 1 ]; then
    step "Python torch stage: .venv-torch with torch, SB3, torchrl, minari, imitation"
    CARGO_TARGET_DIR="$PWD/target" bindings/python/run_tests.sh --torch
fi

# Opt-in (ray[rllib] 2.61 + PyTorch, ~3 GB from PyPI): RLlib PPO with 2 EnvRunners on the served MPG reward.
if [ "${MPG_TEST_RAY:-}" = 1 ]; then
    step "Python Ray stage: .venv-ray with ray[rllib] and torch; RLlib PPO on mpg serve's reward"
    CARGO_TARGET_DIR="$PWD/target" bindings/python/run_ray_tests.sh
fi

# Opt-in (nightly Rust, cargo-fuzz): every fuzz target for MPG_FUZZ_SECONDS (default 60) each.
if [ "${MPG_FUZZ:-}" = 1 ]; then
    step "fuzz: cargo +nightly fuzz run, each target for ${MPG_FUZZ_SECONDS:-60} s"
    fuzz/run.sh
fi

# Opt-in (python3; pip fetches schemathesis the first time): schemathesis against the served OpenAPI document.
if [ "${MPG_SCHEMATHESIS:-}" = 1 ]; then
    step "schemathesis: every operation, --checks all, ${MPG_ST_MAX_EXAMPLES:-20} examples each"
    server/tests/schemathesis/run.sh
fi

# --examples too: examples need the dev-dependencies, so the dependencies resolve the same
# features as clippy's --all-targets check above and its metadata is reused (documenting
# only --lib --bins would check every dependency again, ~2 min on CI).
step "docs build without warnings"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --locked --quiet --lib --bins --examples

echo
echo "all tests passed in $((SECONDS - T0)) s"
