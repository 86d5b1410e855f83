//! `freespace snapshot` as a user runs it: the built binary on a scenario of
//! `config/scenarios`, and on bad inputs. (The `--live` snapshot of a running system is
//! in `tests/tests/snapshot_live.rs`, beside the other tests that start a run.)

#![allow(clippy::expect_used, clippy::unwrap_used)] // a panic is how a test fails

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_owned()
}

fn freespace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_freespace"))
        .args(args)
        .current_dir(workspace())
        .env("RUST_LOG", "warn")
        .output()
        .expect("run freespace")
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

/// Decodes a PNG and returns its size.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{} is not a PNG",
        path.display()
    );
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (img.width(), img.height())
}

/// One gap 3 m ahead: `config/scenarios/exp4-1.toml` puts the partition's boxes at
/// y = 0.75..1.5 and y = -1.5..-0.15, x = 2.85..3.15: a 0.90 m gap centred at y = 0.30.
#[test]
fn one_gap_snapshot_writes_every_file_and_finds_the_gap() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("exp4-1");
    let out = freespace(&[
        "snapshot",
        "--scenario",
        "exp4-1",
        "--out",
        out_dir.to_str().expect("utf-8 path"),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("scenario exp4-1"), "{stdout}");
    assert!(stdout.contains("w1 = "), "{stdout}");
    assert!(
        stdout.contains(out_dir.to_str().expect("utf-8")),
        "{stdout}"
    );

    // the camera's own size for the images, metric pictures of a useful size, and a
    // sheet that holds them all
    assert_eq!(png_size(&out_dir.join("left.png")), (640, 480));
    assert_eq!(png_size(&out_dir.join("disparity.png")), (640, 480));
    let mut area = 0u64;
    for file in ["front.png", "side.png", "map.png"] {
        let (w, h) = png_size(&out_dir.join(file));
        assert!(
            (300..=4000).contains(&w) && (200..=4000).contains(&h),
            "{file}: {w}x{h}"
        );
        area += u64::from(w) * u64::from(h);
    }
    let (sw, sh) = png_size(&out_dir.join("sheet.png"));
    assert!(
        u64::from(sw) * u64::from(sh) > area + 2 * 640 * 480,
        "sheet {sw}x{sh} cannot hold the five panels"
    );

    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("freespaces.json")).expect("freespaces.json"),
    )
    .expect("valid JSON");
    assert_eq!(json["width_px"], 640);
    let density = json["disparity_density"].as_f64().expect("density");
    assert!(
        density > 0.3,
        "the real matcher found too little: {density}"
    );
    let gaps = json["freespaces"].as_array().expect("freespaces list");
    let gap = gaps
        .iter()
        .find(|f| (f["width_m"].as_f64().unwrap_or(0.0) - 0.90).abs() <= 0.05)
        .unwrap_or_else(|| panic!("no freespace of 0.90 +- 0.05 m in {json:#}"));
    assert!(
        (gap["centre_y_m"].as_f64().expect("centre") - 0.30).abs() < 0.10,
        "{gap}"
    );
    assert!(
        (gap["distance_m"].as_f64().expect("distance") - 2.85).abs() < 0.25,
        "{gap}"
    );
    assert_eq!(
        gap["label"], "w1",
        "the gap is the nearest freespace: {json:#}"
    );
    assert!(gap["height_m"].is_null(), "nothing is over the gap: {gap}");

    // the scan: a header, then one `angle,range` line per bin from right to left
    let csv = std::fs::read_to_string(out_dir.join("scan.csv")).expect("scan.csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("angle_rad,range_m"));
    let scan: Vec<(f64, f64)> = lines
        .map(|l| {
            let (a, r) = l.split_once(',').unwrap_or_else(|| panic!("line {l:?}"));
            (
                a.parse().unwrap_or_else(|_| panic!("angle in {l:?}")),
                r.parse().unwrap_or_else(|_| panic!("range in {l:?}")),
            )
        })
        .collect();
    assert_eq!(scan.len(), ipc_types::POLAR_BINS);
    assert!(scan.windows(2).all(|w| w[1].0 > w[0].0), "angles must grow");
    // 0.2 rad to the right the right part of the partition stands at x = 2.85 m
    let (_, r) = scan
        .iter()
        .copied()
        .min_by(|a, b| (a.0 + 0.2).abs().total_cmp(&(b.0 + 0.2).abs()))
        .expect("bins");
    let expected = 2.85 / 0.2f64.cos();
    assert!(
        (r - expected).abs() < 0.15,
        "range at -0.2 rad {r}, expected {expected:.2}"
    );
}

#[test]
fn a_pose_moves_the_view() {
    // 1 m nearer the partition (and a little to the side) the gap is 1 m nearer
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("near");
    let out = freespace(&[
        "snapshot",
        "--scenario",
        "config/scenarios/exp4-1.toml",
        "--x-m",
        "1.0",
        "--y-m",
        "-0.1",
        "--out",
        out_dir.to_str().expect("utf-8 path"),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("freespaces.json")).expect("freespaces.json"),
    )
    .expect("valid JSON");
    assert_eq!(json["pose"]["x_m"], 1.0);
    let gap = json["freespaces"]
        .as_array()
        .expect("list")
        .iter()
        .find(|f| (f["width_m"].as_f64().unwrap_or(0.0) - 0.90).abs() <= 0.05)
        .unwrap_or_else(|| panic!("no 0.90 m freespace in {json:#}"))
        .clone();
    assert!(
        (gap["distance_m"].as_f64().expect("distance") - 1.85).abs() < 0.25,
        "{gap}"
    );
    assert!(
        (gap["centre_y_m"].as_f64().expect("centre") - 0.40).abs() < 0.10,
        "{gap}"
    );
}

#[test]
fn a_missing_left_image_is_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("no-such-left.png");
    let out = freespace(&[
        "snapshot",
        "--left",
        missing.to_str().expect("utf-8"),
        "--right",
        missing.to_str().expect("utf-8"),
        "--out",
        dir.path().join("out").to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(missing.to_str().expect("utf-8")) && err.contains("does not exist"),
        "{err}"
    );
    assert!(
        !dir.path().join("out").exists(),
        "nothing is written on error"
    );
}

#[test]
fn a_pair_of_the_wrong_size_or_not_png_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let small = dir.path().join("small.png");
    image::RgbImage::new(320, 240).save(&small).expect("save");
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"these are not the pixels you are looking for").expect("write");
    let out_dir = dir.path().join("out");
    let out = freespace(&[
        "snapshot",
        "--left",
        small.to_str().expect("utf-8"),
        "--right",
        small.to_str().expect("utf-8"),
        "--out",
        out_dir.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("small.png") && err.contains("320x240") && err.contains("640x480"),
        "{err}"
    );
    let out = freespace(&[
        "snapshot",
        "--left",
        junk.to_str().expect("utf-8"),
        "--right",
        small.to_str().expect("utf-8"),
        "--out",
        out_dir.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("junk.png") && err.contains("cannot be decoded"),
        "{err}"
    );
}

#[test]
fn an_unknown_scenario_is_a_config_error_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = freespace(&[
        "snapshot",
        "--scenario",
        "no-such-room",
        "--out",
        dir.path().join("out").to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(78), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no-such-room") && err.contains("exp4-1"),
        "the error names the scenario and the known ones: {err}"
    );
}

#[test]
fn a_bad_config_value_is_a_config_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[stereo.matcher]\nblock_size = 4\n").expect("write");
    let out = freespace(&[
        "snapshot",
        "--scenario",
        "exp4-1",
        "--config",
        cfg.to_str().expect("utf-8"),
        "--out",
        dir.path().join("out").to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(78), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("block_size = 4") || err.contains("block_size"),
        "{err}"
    );
}

#[test]
fn help_explains_every_option() {
    let out = freespace(&["snapshot", "--help"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let help = String::from_utf8_lossy(&out.stdout);
    for option in [
        "--scenario",
        "--left",
        "--right",
        "--live",
        "--prefix",
        "--timeout-s",
        "--out",
        "--x-m",
        "--y-m",
        "--yaw-rad",
        "--t-s",
        "--config",
        "scan.csv",
        "freespaces.json",
    ] {
        assert!(help.contains(option), "--help lacks {option}:\n{help}");
    }
    // exactly one source
    let out = freespace(&["snapshot", "--out", "x"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
}
