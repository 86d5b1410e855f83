//! Fuzzing the run config (issue 7): `RunConfig::load` reads the launcher's section, the
//! `[[service]]` list and every service's section (`[capture]`, `[stereo]`, `[mapping]`,
//! `[estimation]`, `[actuation]`); `SnapshotConfig::load` reads the sections the offline
//! pictures need.
//!
//! Properties: no file panics; a rejection is a `ConfigError` whose message names the file
//! (and, for a value of the wrong type, the key and the value); the shipped config and its
//! variants are accepted. Case count: `FREESPACE_FUZZ_CASES` (default [`DEFAULT_CASES`]);
//! the long run is `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::LazyLock;

use fuzz_kit::{check_message, config, no_panic, text_input, wrong_type_field};
use launcher::config::RunConfig;
use launcher::snapshot::SnapshotConfig;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Cases per property in the normal test run.
const DEFAULT_CASES: u32 = 300;

const RUN_CONFIG: &str = include_str!("../../config/freespace.toml");
const MAPPING_SAMPLE: &str = include_str!("../../services/mapping/mapping.sample.toml");

/// The shipped config, and the same with the optional sections written out (`[capture.dir]`,
/// `[capture.rectify]`, `[mapping.map]`, `[actuation.serial]`).
static SEEDS: LazyLock<Vec<&'static str>> = LazyLock::new(|| {
    let run = RUN_CONFIG
        .replace("# [capture.dir]\n# path", "[capture.dir]\npath")
        .replace("# first_index = 0", "first_index = 0")
        .replace("# [capture.rectify]\n", "[capture.rectify]\n")
        .replace("# sim_raw = {", "sim_raw = {");
    let full = format!(
        "{run}\n[mapping.map]\n{MAPPING_SAMPLE}\n[actuation.serial]\nport = \"/dev/ttyUSB0\"\nbaud = 115200\nneutral_v = 2.5\nspan_v = 1.2\nmax_speed_mps = 1.0\nmax_yaw_rate_radps = 0.8\n"
    );
    vec![RUN_CONFIG, Box::leak(full.into_boxed_str())]
});

/// The seeds without `[user_input]`, which the user-input service reads itself (its
/// fuzzing is in services/user-input/tests/fuzz_decoders.rs).
static LAUNCHER_READ_SEEDS: LazyLock<Vec<&'static str>> = LazyLock::new(|| {
    SEEDS
        .iter()
        .map(|seed| {
            let mut out = String::new();
            let mut skip = false;
            for line in seed.lines() {
                let header = line.starts_with('[');
                if header {
                    skip = line.starts_with("[user_input");
                }
                // the header stays: the user-input service entry needs its section
                if !skip || header {
                    out.push_str(line);
                    out.push('\n');
                }
            }
            &*Box::leak(out.into_boxed_str())
        })
        .collect()
});

/// Both loads of one config text: the run config and the snapshot config.
type BothLoads = (Result<RunConfig, String>, Result<SnapshotConfig, String>);

/// Writes the text as the config file and loads it both ways.
fn load_both(text: &str, dir: &Path) -> Result<BothLoads, TestCaseError> {
    let path = dir.join("fuzz-run.toml");
    std::fs::write(&path, text).unwrap();
    let run = no_panic("RunConfig::load", || {
        RunConfig::load(&path).map_err(|e| e.to_string())
    })?;
    let snap = no_panic("SnapshotConfig::load", || {
        SnapshotConfig::load(&path).map_err(|e| e.to_string())
    })?;
    Ok((run, snap))
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    #[test]
    fn fuzz_run_config(text in text_input(&SEEDS)) {
        let dir = tempfile::tempdir().unwrap();
        let (run, snap) = load_both(&text, dir.path())?;
        for result in [run.map(|_| ()), snap.map(|_| ())] {
            if let Err(e) = result {
                check_message(&e, &["fuzz-run.toml"])?;
            }
        }
    }

    #[test]
    fn fuzz_run_config_wrong_types((text, key, value) in wrong_type_field(&LAUNCHER_READ_SEEDS)) {
        let dir = tempfile::tempdir().unwrap();
        let (run, _) = load_both(&text, dir.path())?;
        let e = run.expect_err("a number field holding another type was accepted");
        check_message(&e, &["fuzz-run.toml"])?;
        check_message(&e, &[&key])?;
        check_message(&e, &[value])?;
    }
}

#[test]
fn valid_seeds_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    for (i, seed) in SEEDS.iter().chain(LAUNCHER_READ_SEEDS.iter()).enumerate() {
        let (run, snap) = load_both(seed, dir.path()).unwrap();
        let run = run.unwrap_or_else(|e| panic!("seed {i}: {e}"));
        snap.unwrap_or_else(|e| panic!("seed {i}: {e}"));
        let capture = run
            .capture
            .unwrap_or_else(|| panic!("seed {i}: no [capture]"));
        assert_eq!(capture.dir.is_some(), i % 2 == 1, "seed {i}: [capture.dir]");
        assert_eq!(
            run.actuation.unwrap().serial.is_some(),
            i % 2 == 1,
            "seed {i}: [actuation.serial]"
        );
    }
}
