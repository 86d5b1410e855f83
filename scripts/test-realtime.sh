#!/usr/bin/env bash
# The real-time closed-loop tests: every scenario of config/scenarios through the launcher
# (tests/tests/scenarios.rs) and the default corridor run (tests/tests/referee.rs). They
# are ignored in the default suite because a starved machine fails them for reasons that
# are not the chair's decisions; run them on an idle machine (nothing else building).
# Usage: ./scripts/test-realtime.sh        (from anywhere in the repo; ~4 minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --workspace --bins --all-features --locked
cargo test -p freespace-tests --all-features --locked --test scenarios --test referee -- \
  --ignored --test-threads 1 --nocapture
