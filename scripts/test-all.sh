#!/usr/bin/env bash
# Every check CI runs: formatting, lints, the build of every binary, every test.
# Usage: ./scripts/test-all.sh        (from anywhere in the repo)
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy (all targets, all features, warnings are errors)"
cargo clippy --workspace --all-targets --all-features --locked -- -D warnings

echo "== build every binary (the process tests start them)"
cargo build --workspace --bins --all-features --locked

echo "== tests"
cargo test --workspace --all-features --locked

# The closed loop through the launcher in real time needs the release build: the test
# build does not hold 15 Hz on a 2-core machine (tests/tests/scenarios.rs).
echo "== the real-time scenarios (release build)"
cargo build --release --workspace --bins --all-features --locked
cargo test --release -p freespace-tests --all-features --locked --test scenarios -- --test-threads 1

echo "== no shared-memory file of a test run is left"
left=$(find /dev/shm "${TMPDIR:-/tmp}/iceoryx2" -name 'fst*' 2>/dev/null | head -n 20 || true)
if [ -n "$left" ]; then
  echo "shared-memory files left behind by the tests:"
  echo "$left"
  exit 1
fi
echo "all checks passed"
