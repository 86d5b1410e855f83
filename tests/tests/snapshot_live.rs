//! `freespace snapshot --live` against a real run of the default config: it finds the run
//! through the run file, takes the newest disparity map with its frame as a plain
//! subscriber, writes the pictures (the same as the offline snapshot of the same scene),
//! and leaves the run undisturbed and, once the run stops, no shared memory behind.

#![allow(clippy::expect_used)] // a panic is how a test fails

use std::process::Command;
use std::time::Duration;

use freespace_tests::{bin, default_config, kind, leftover_files, serial, TestRun};

const WAIT: Duration = Duration::from_secs(60);

#[test]
fn live_snapshot_of_a_running_default_run() {
    let _g = serial();
    let run_dir = tempfile::tempdir().expect("tempdir");
    // exp4-1 has nothing moving and the chair stays stopped (no drive commands in the
    // default run): every frame of the run is the scene from its start pose
    let mut run = TestRun::start(
        "snap",
        &default_config(run_dir.path()),
        &["--scenario", "exp4-1"],
    );
    for service in ["capture", "stereo", "mapping", "estimation"] {
        run.wait_event(0, WAIT, |e| {
            kind(e) == "service_started" && e["service"] == service
        });
    }
    let out_dir = tempfile::tempdir().expect("tempdir");
    // no time to wait: a clear timeout, and the run goes on
    let out = Command::new(bin("freespace"))
        .args([
            "snapshot",
            "--live",
            "--timeout-s",
            "0",
            "--prefix",
            &run.prefix,
        ])
        .arg("--config")
        .arg(&run.config_path)
        .arg("--out")
        .arg(out_dir.path())
        .output()
        .expect("run freespace snapshot");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no disparity map with its stereo frame") && err.contains(&run.prefix),
        "{err}"
    );
    // no --prefix: the run file in the config's run dir names the run
    let out = Command::new(bin("freespace"))
        .args(["snapshot", "--live", "--timeout-s", "45", "--config"])
        .arg(&run.config_path)
        .arg("--out")
        .arg(out_dir.path())
        .env("RUST_LOG", "warn")
        .output()
        .expect("run freespace snapshot");
    let said =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{said}");
    assert!(
        said.contains(&run.prefix),
        "the summary names the run: {said}"
    );
    for file in [
        "left.png",
        "disparity.png",
        "front.png",
        "side.png",
        "map.png",
        "sheet.png",
        "freespaces.json",
        "scan.csv",
    ] {
        let p = out_dir.path().join(file);
        assert!(
            std::fs::metadata(&p)
                .map(|m| m.len() > 100)
                .unwrap_or(false),
            "{} missing or empty",
            p.display()
        );
    }
    let left = image::open(out_dir.path().join("left.png")).expect("left.png decodes");
    assert_eq!((left.width(), left.height()), (640, 480));
    // estimation's fused local map (map/local), drawn: floor seen free ahead, the chair
    // outlined in the middle, unknown round about
    assert!(
        said.contains("local.png"),
        "the summary lists the local map: {said}"
    );
    let local = image::open(out_dir.path().join("local.png"))
        .expect("local.png decodes")
        .to_rgb8();
    assert_eq!((local.width(), local.height()), (480, 480));
    let count = |rgb: [u8; 3]| local.pixels().filter(|p| p.0 == rgb).count();
    let (free, chair, unknown) = (
        count(estimation::local_map::palette::FREE),
        count(estimation::local_map::palette::CHAIR),
        count(estimation::local_map::palette::UNKNOWN),
    );
    assert!(
        free > 1000 && chair > 100 && unknown > 1000,
        "free {free}, chair {chair}, unknown {unknown}"
    );
    let centre = local.get_pixel(240, 240).0;
    assert_ne!(
        centre,
        estimation::local_map::palette::UNKNOWN,
        "the chair's own cell is known"
    );
    // ahead (+x is right): floor seen free in front of the chair, up to 3 m, on the row
    // through its centre (a cell is 3 pixels)
    let free_ahead = (0..60u32)
        .filter(|k| local.get_pixel(240 + 3 * k, 240).0 == estimation::local_map::palette::FREE)
        .count();
    assert!(free_ahead >= 10, "{free_ahead} cells free in 3 m ahead");
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.path().join("freespaces.json")).expect("read"),
    )
    .expect("valid JSON");
    assert!(json["points"].as_u64().unwrap_or(0) > 1000, "{json:#}");
    assert_eq!(
        json["pose"]["x_m"], 0.0,
        "the sim's frame has its pose: {json:#}"
    );

    // the run went on undisturbed: no service ended except where the watchdog found it
    // hung (on a loaded 2-core machine a stage can miss its 150 ms heartbeat deadline;
    // that is the machine, not a subscriber more)
    run.poll_events();
    let hung: Vec<u64> = run
        .events
        .iter()
        .filter(|e| kind(e) == "service_hung")
        .filter_map(|e| e["pid"].as_u64())
        .collect();
    let ended: Vec<&serde_json::Value> = run
        .events
        .iter()
        .filter(|e| kind(e) == "service_exited")
        .filter(|e| !e["pid"].as_u64().is_some_and(|p| hung.contains(&p)))
        .collect();
    assert!(ended.is_empty(), "services ended: {ended:?}");
    let code = run.stop(Duration::from_secs(20));
    assert!(code.is_some(), "the run did not stop: {:#?}", run.events);
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");

    // the offline snapshot of the same scene with the same config sees the same
    let offline_dir = tempfile::tempdir().expect("tempdir");
    let out = Command::new(bin("freespace"))
        .args(["snapshot", "--scenario", "exp4-1", "--config"])
        .arg(&run.config_path)
        .arg("--out")
        .arg(offline_dir.path())
        .output()
        .expect("run freespace snapshot");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let offline: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(offline_dir.path().join("freespaces.json")).expect("read"),
    )
    .expect("valid JSON");
    let widths = |v: &serde_json::Value| -> Vec<f64> {
        v["freespaces"]
            .as_array()
            .map(|a| a.iter().filter_map(|f| f["width_m"].as_f64()).collect())
            .unwrap_or_default()
    };
    let (live_w, offline_w) = (widths(&json), widths(&offline));
    assert!(
        !live_w.is_empty()
            && live_w.len() == offline_w.len()
            && live_w
                .iter()
                .zip(&offline_w)
                .all(|(a, b)| (a - b).abs() < 0.01),
        "live {live_w:?} vs offline {offline_w:?}"
    );
    assert!(
        live_w.iter().any(|w| (w - 0.90).abs() <= 0.05),
        "the 0.90 m gap of exp4-1: {live_w:?}"
    );
}

#[test]
fn live_snapshot_without_a_run_says_so() {
    let _g = serial();
    let run_dir = tempfile::tempdir().expect("tempdir");
    let cfg_dir = tempfile::tempdir().expect("tempdir");
    let cfg = cfg_dir.path().join("freespace.toml");
    std::fs::write(&cfg, default_config(run_dir.path())).expect("write");
    let out = Command::new(bin("freespace"))
        .args(["snapshot", "--live", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(cfg_dir.path().join("out"))
        .output()
        .expect("run freespace snapshot");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no running launcher") && err.contains("current.json"),
        "{err}"
    );

    // a prefix with no run behind it: said at once, and nothing created in shared memory
    let prefix = freespace_tests::unique_prefix("snapnone");
    let out = Command::new(bin("freespace"))
        .args([
            "snapshot",
            "--live",
            "--timeout-s",
            "0.5",
            "--prefix",
            &prefix,
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(cfg_dir.path().join("out"))
        .output()
        .expect("run freespace snapshot");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&prefix) && err.contains("no run on prefix"),
        "{err}"
    );
    let left = leftover_files(&prefix);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
}
