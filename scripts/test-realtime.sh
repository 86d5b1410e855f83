#!/usr/bin/env bash
# The real-time closed-loop tests alone: every scenario of config/scenarios, the default
# corridor included, through the launcher (tests/tests/scenarios.rs), one after another,
# with their figures printed. The full suite (scripts/test-all.sh, CI) runs them too, in
# the test build, and every scenario in simulated time (tests/tests/lockstep.rs).
# The release build, which is what `freespace run` runs: the test build keeps overflow and
# debug checks in the per-frame crates and is slower than the product.
# Usage: ./scripts/test-realtime.sh        (from anywhere in the repo; ~9 minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins --all-features --locked
cargo test --release -p freespace-tests --all-features --locked --test scenarios -- --include-ignored \
  --test-threads 1 --nocapture
