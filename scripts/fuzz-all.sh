#!/usr/bin/env bash
# The long fuzz run of issue 7: every decoder's fuzz target with FREESPACE_FUZZ_CASES cases
# per property (default 1,000,000), in the `fuzz` profile (release optimisation with the
# overflow checks and debug assertions of the test build, see Cargo.toml). The normal
# `cargo test` runs a few hundred cases per property; this is the separate, long command.
# Results go in RELIABILITY.md, section "Fuzzing".
#
# Usage: ./scripts/fuzz-all.sh [TARGET...]     (targets: the names below; default all)
#        FREESPACE_FUZZ_CASES=20000 ./scripts/fuzz-all.sh png
set -euo pipefail
cd "$(dirname "$0")/.."

export FREESPACE_FUZZ_CASES="${FREESPACE_FUZZ_CASES:-1000000}"
export RUST_BACKTRACE="${RUST_BACKTRACE:-0}"

# name   package      test binary          test-name filter
targets=(
  "messages   ipc-types   fuzz_messages     fuzz_"
  "head       user-input  fuzz_decoders     fuzz_"
  "joystick   freespace-tests fuzz_joystick fuzz_"
  "scenario   capture     fuzz_decoders     fuzz_scenario"
  "calibration capture    fuzz_decoders     fuzz_stereo_calibration"
  "camerainfo capture     fuzz_decoders     fuzz_ros_camera_info"
  "patterns   capture     fuzz_decoders     fuzz_file_patterns"
  "png        capture     fuzz_decoders     fuzz_png_pair"
  "pfm        stereo      fuzz_pfm_matcher  fuzz_pfm"
  "matcher    stereo      fuzz_pfm_matcher  fuzz_matcher"
  "mapping    mapping     fuzz_disparity    fuzz_"
  "config     launcher    fuzz_config       fuzz_"
)

wanted=("$@")
for t in "${targets[@]}"; do
  read -r name package test filter <<<"$t"
  if [ ${#wanted[@]} -gt 0 ] && [[ ! " ${wanted[*]} " == *" $name "* ]]; then
    continue
  fi
  echo "== $name: $FREESPACE_FUZZ_CASES cases per property ($package, tests/$test.rs, $filter*)"
  start=$(date +%s)
  cargo test --profile fuzz --locked -p "$package" --test "$test" -- "$filter" --test-threads=2
  echo "== $name: done in $(( $(date +%s) - start )) s"
done
