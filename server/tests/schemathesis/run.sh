#!/usr/bin/env bash
# schemathesis against the served OpenAPI document: every operation, every check
# (server errors, status codes, response schemas and headers, content types, positive and
# negative data, missing auth, ignored auth), with the token the server requires.
#
#   server/tests/schemathesis/run.sh [MAX_EXAMPLES]       (default 20; MPG_ST_MAX_EXAMPLES)
#
# Makes .venv-st (gitignored) with the pinned schemathesis, builds target/release/mpg unless
# MPG_BIN names a binary, serves a scratch data dir on a free loopback port, and seeds it with
# a model, a dataset and an env session (seed.py) so path parameters can name things that
# exist (schemathesis.toml binds them). Per-operation exceptions live in schemathesis.toml, each with its reason (see
# docs/TESTING.md). Exits non-zero on any failure.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
cd "$root"
ST_VERSION=4.32.5
max_examples="${1:-${MPG_ST_MAX_EXAMPLES:-20}}"

venv="$root/.venv-st"
if ! "$venv/bin/schemathesis" --version 2>/dev/null | grep -q "$ST_VERSION"; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q "schemathesis==$ST_VERSION"
fi

bin="${MPG_BIN:-$root/target/release/mpg}"
if [ -z "${MPG_BIN:-}" ]; then
    cargo build --release -q -p mpg-cli
fi

data="$(mktemp -d)"
token="st-$(od -An -N8 -tx1 /dev/urandom | tr -d ' \n')"
port="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')"
log="$data/server.log"
RUST_LOG=warn "$bin" serve --addr "127.0.0.1:$port" --data-dir "$data/mpg" --token "$token" \
    >"$log" 2>&1 &
pid=$!
cleanup() {
    kill "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
    rm -rf "$data"
}
trap cleanup EXIT
base="http://127.0.0.1:$port"
for _ in $(seq 100); do
    if grep -q "listening on" "$log"; then break; fi
    if ! kill -0 "$pid" 2>/dev/null; then cat "$log"; exit 1; fi
    sleep 0.1
done

export MPG_ST_BASE="$base" MPG_ST_TOKEN="$token" MPG_ST_SESSION_FILE="$data/session"
"$venv/bin/python" "$here/seed.py"
MPG_ST_SESSION="$(cat "$data/session")"
export MPG_ST_SESSION

t0=$(date +%s)
set +e
"$venv/bin/schemathesis" \
    --config-file "$here/schemathesis.toml" \
    run "$base/openapi.json" \
    --checks all \
    --max-examples "$max_examples" \
    --header "Authorization: Bearer $token" \
    --seed "${MPG_ST_SEED:-1}" \
    --workers 1 \
    --request-timeout 60
rc=$?
set -e
echo "schemathesis $ST_VERSION: --checks all --max-examples $max_examples, $(( $(date +%s) - t0 )) s, exit $rc"
if grep -q "panicked" "$log"; then
    echo "the server panicked:" >&2
    grep -n "panicked" "$log" >&2
    exit 1
fi
exit "$rc"
