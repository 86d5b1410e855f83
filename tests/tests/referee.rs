//! The referee over real processes: a scenario whose box stands in the chair's footprint
//! at the start fails at once with a non-zero exit code. (The default closed loop driving
//! the corridor to its goal is in `scenarios.rs`, with every other scenario.)

#![allow(clippy::expect_used)] // a panic is how a test fails

use std::time::Duration;

use freespace_tests::{base_config, leftover_files, serial, TestRun};
use serde_json::Value;

fn read_json(path: &std::path::Path) -> Value {
    let text = std::fs::read_to_string(path).expect("the verdict JSON was written");
    serde_json::from_str(&text).expect("the verdict is JSON")
}

#[test]
fn a_box_in_the_start_footprint_is_a_collision_failure() {
    let _g = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let scenario = dir.path().join("blocked.toml");
    std::fs::write(
        &scenario,
        r#"
[scenario]
name = "blocked"
description = "a box where the chair stands"
[goal]
x_m = 5.0
y_m = 0.0
[[world.boxes]]
name = "crate"
centre = [0.5, 0.0]
size_m = [0.3, 0.3, 0.6]
"#,
    )
    .expect("write scenario");
    let json = dir.path().join("verdict.json");
    let mut run = TestRun::start(
        "refcol",
        &base_config("", ""),
        &[
            "--scenario",
            scenario.to_str().expect("utf-8 path"),
            "--json",
            json.to_str().expect("utf-8 path"),
        ],
    );
    let code = run.wait_exit(Duration::from_secs(60));
    assert_eq!(
        code,
        Some(2),
        "exit code of a failed verdict; events: {:?}",
        run.events
    );
    let v = read_json(&json);
    assert_eq!(v["referee"]["verdict"]["outcome"], "failure", "{v:#}");
    assert_eq!(v["collisions"], 1, "{v:#}");
    let contact = &v["referee"]["first_contact"];
    assert_eq!(contact["item"], "'crate' (world.boxes[0])", "{v:#}");
    assert!(contact["t_s"].as_f64().expect("t_s") < 5.0, "{v:#}");
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
}
