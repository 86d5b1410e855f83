//! Fuzzing capture's decoders (issue 7): scenario TOML, stereo calibration files (ROS
//! `camera_info` and OpenCV YAML), the PNG folder source (file name patterns and the PNG
//! decoder).
//!
//! Properties: no input panics; a rejection is an error whose message names the origin,
//! the file or the field; the valid seeds are accepted; an accepted scenario can be asked
//! for its obstacles at any time and an accepted calibration gives a finite rectified
//! geometry and survives its own YAML. Case count: `FREESPACE_FUZZ_CASES` (default
//! [`DEFAULT_CASES`]); the long run is `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use capture::calibration::{load_ros_pair, load_stereo_calibration, StereoCalibration};
use capture::dir::{DirSource, DirSourceConfig, FilePattern};
use capture::scenario::parse_scenario;
use fuzz_kit::{bytes_input, check_message, config, no_panic, text_input, wrong_type_field};
use image::{ImageBuffer, ImageFormat, Luma, Rgb, Rgba};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Cases per property in the normal test run (the PNG target runs a quarter of these).
const DEFAULT_CASES: u32 = 400;

const SCENARIOS: &[&str] = &[
    include_str!("../../../config/scenarios/corridor.toml"),
    include_str!("../../../config/scenarios/doorway.toml"),
    include_str!("../../../config/scenarios/exp4-1.toml"),
    include_str!("../../../config/scenarios/exp4-2.toml"),
    include_str!("../../../config/scenarios/low-bar.toml"),
    include_str!("../../../config/scenarios/step-down.toml"),
];
const ROS_YAML: &str = include_str!("../../../config/calibration/example_stereo.yaml");
const OPENCV_YAML: &str = include_str!("../../../config/calibration/example_stereo_opencv.yaml");

/// A scratch folder for the file-based decoders, one per test thread.
fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn check_scenario(text: &str, t_s: f64) -> Result<(), TestCaseError> {
    match no_panic("parse_scenario", || {
        parse_scenario(text, "fuzz-scenario.toml")
    })? {
        Ok(s) => {
            prop_assert!(s.validate("again").is_ok());
            let obstacles = no_panic("obstacles_at", || s.obstacles_at(t_s))?;
            prop_assert_eq!(obstacles.len(), s.obstacle_count());
            if t_s.is_finite() {
                for b in &obstacles {
                    let aabb = b.aabb();
                    prop_assert!(
                        aabb.min_m.iter().chain(&aabb.max_m).all(|v| v.is_finite()),
                        "obstacle {b:?} at t = {t_s}"
                    );
                }
            }
            let z = no_panic("floor_z_at", || s.floor_z_at(s.start.x_m, s.start.y_m))?;
            prop_assert!(z.is_finite());
        }
        Err(e) => check_message(&e, &["fuzz-scenario.toml"])?,
    }
    Ok(())
}

/// An accepted calibration: valid, a finite rectified geometry, and its own ROS and
/// OpenCV YAML load back.
fn check_accepted_calibration(cal: &StereoCalibration, dir: &Path) -> Result<(), TestCaseError> {
    prop_assert!(cal.validate().is_ok());
    let g = no_panic("rectified_geometry", || cal.rectified_geometry())?;
    prop_assert!(
        [g.0, g.1, g.2, g.3, g.4].iter().all(|v| v.is_finite()),
        "{g:?}"
    );
    for (name, text) in [
        ("ros.yaml", cal.to_ros_yaml()),
        ("opencv.yaml", cal.to_opencv_yaml()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, &text).unwrap();
        if let Err(e) = load_stereo_calibration(&path) {
            return Err(TestCaseError::fail(format!(
                "its own {name} does not load: {e}\n{text}"
            )));
        }
    }
    Ok(())
}

fn check_calibration_file(text: &str, dir: &Path) -> Result<(), TestCaseError> {
    let path = dir.join("fuzz-calibration.yaml");
    std::fs::write(&path, text).unwrap();
    match no_panic("load_stereo_calibration", || load_stereo_calibration(&path))? {
        Ok(cal) => check_accepted_calibration(&cal, dir)?,
        Err(e) => check_message(&e, &["fuzz-calibration.yaml", "calibration"])?,
    }
    Ok(())
}

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png).unwrap();
    out.into_inner()
}

/// Valid PNGs of a 16 x 12 frame in several colour types, and one of another size.
fn png_seeds() -> Vec<Vec<u8>> {
    let rgb = ImageBuffer::from_fn(16, 12, |x, y| Rgb([x as u8 * 16, y as u8 * 20, 7]));
    let rgba = ImageBuffer::from_fn(16, 12, |x, y| Rgba([x as u8, y as u8, 200, 128]));
    let grey = ImageBuffer::from_fn(16, 12, |x, y| Luma([(x * y) as u8]));
    let small = ImageBuffer::from_fn(4, 3, |x, _| Rgb([x as u8, 0, 0]));
    vec![
        png(rgb.into()),
        png(rgba.into()),
        png(grey.into()),
        png(small.into()),
    ]
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    #[test]
    fn fuzz_scenario_toml(text in text_input(SCENARIOS), t_s in prop_oneof![0.0f64..600.0, any::<f64>()]) {
        check_scenario(&text, t_s)?;
    }

    #[test]
    fn fuzz_scenario_wrong_types((text, key, value) in wrong_type_field(SCENARIOS)) {
        let e = no_panic("parse_scenario", || parse_scenario(&text, "fuzz-scenario.toml"))?
            .expect_err("a number field holding another type was accepted");
        check_message(&e, &[&key])?;
        check_message(&e, &[value])?;
    }

    #[test]
    fn fuzz_stereo_calibration_yaml(text in text_input(&[ROS_YAML, OPENCV_YAML])) {
        let dir = scratch();
        check_calibration_file(&text, dir.path())?;
    }

    #[test]
    fn fuzz_stereo_calibration_wrong_types((text, key, value) in wrong_type_field(&[ROS_YAML, OPENCV_YAML])) {
        // the YAML reader takes a quoted number as the number
        prop_assume!(value != "\"12\"");
        let dir = scratch();
        let path = dir.path().join("fuzz-calibration.yaml");
        std::fs::write(&path, &text).unwrap();
        let e = no_panic("load_stereo_calibration", || load_stereo_calibration(&path))?
            .expect_err("a number field holding another type was accepted");
        check_message(&e, &[&key])?;
    }

    /// One camera per file: the mutated file as the left camera, the valid one as the right.
    #[test]
    fn fuzz_ros_camera_info_pair(text in text_input(&[ROS_YAML])) {
        let dir = scratch();
        let valid = dir.path().join("right.yaml");
        std::fs::write(&valid, single_camera(ROS_YAML, "right")).unwrap();
        let fuzzed = dir.path().join("left.yaml");
        std::fs::write(&fuzzed, single_camera(&text, "left")).unwrap();
        match no_panic("load_ros_pair", || load_ros_pair(&fuzzed, &valid))? {
            Ok(cal) => check_accepted_calibration(&cal, dir.path())?,
            Err(e) => check_message(&e, &["left.yaml", "calibration"])?,
        }
    }

    #[test]
    fn fuzz_file_patterns(pattern in prop_oneof![
        "[a-z_]{0,6}\\{index(:0?[0-9]{1,2})?\\}[a-z._]{0,6}",
        any::<String>(),
        "\\{[^}]{0,8}\\}?",
    ], index in any::<u64>()) {
        match no_panic("FilePattern::parse", || FilePattern::parse(&pattern))? {
            Ok(p) => {
                let name = no_panic("FilePattern::format", || p.format(index))?;
                prop_assert_eq!(p.match_name(&name), Some(index), "{} from {:?}", name, pattern);
            }
            Err(e) => check_message(&e, &[&format!("{pattern:?}")])?,
        }
    }
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES / 4))]

    /// The PNG folder source with a mutated (or random) right image.
    #[test]
    fn fuzz_png_pair(bytes in bytes_input(png_seeds())) {
        let dir = scratch();
        std::fs::write(dir.path().join("left_000000.png"), &png_seeds()[0]).unwrap();
        std::fs::write(dir.path().join("right_000000.png"), &bytes).unwrap();
        let mut source = DirSource::open(&DirSourceConfig::new(dir.path()))
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(source.frame_size(), (16, 12));
        let mut left = vec![0u8; source.rgb_len()];
        let mut right = vec![0u8; source.rgb_len()];
        match no_panic("DirSource::next_into", || source.next_into(&mut left, &mut right))? {
            Ok(Some(info)) => prop_assert_eq!(info.index, 0),
            Ok(None) => return Err(TestCaseError::fail("the pair was not read")),
            Err(e) => check_message(&e, &["right_000000.png"])?,
        }
        // the left image decodes as the first pair's header said
        let mut as_left = DirSource::open(&DirSourceConfig {
            left_pattern: "right_{index:06}.png".into(),
            right_pattern: "left_{index:06}.png".into(),
            ..DirSourceConfig::new(dir.path())
        });
        if let Ok(s) = &mut as_left {
            let mut l = vec![0u8; s.rgb_len()];
            let mut r = vec![0u8; s.rgb_len()];
            if let Err(e) = no_panic("DirSource::next_into", || s.next_into(&mut l, &mut r))? {
                check_message(&e, &["png"])?;
            }
        } else if let Err(e) = as_left {
            check_message(&e, &["right_000000.png"])?;
        }
    }
}

/// One camera of a stereo ROS file as a single-camera `camera_info` file: the lines of its
/// section, unindented.
fn single_camera(text: &str, side: &str) -> String {
    let mut out = String::new();
    let mut inside = false;
    for line in text.lines() {
        if !line.starts_with(' ') && !line.trim().is_empty() && !line.starts_with('#') {
            inside = line.trim_end() == format!("{side}:");
            continue;
        }
        if inside {
            out.push_str(line.strip_prefix("  ").unwrap_or(line));
            out.push('\n');
        }
    }
    out
}

#[test]
fn valid_seeds_are_accepted() {
    for (i, s) in SCENARIOS.iter().enumerate() {
        parse_scenario(s, "seed").unwrap_or_else(|e| panic!("scenario {i}: {e}"));
    }
    let dir = scratch();
    for (name, text) in [("ros.yaml", ROS_YAML), ("opencv.yaml", OPENCV_YAML)] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        load_stereo_calibration(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let (l, r) = (dir.path().join("l.yaml"), dir.path().join("r.yaml"));
    std::fs::write(&l, single_camera(ROS_YAML, "left")).unwrap();
    std::fs::write(&r, single_camera(ROS_YAML, "right")).unwrap();
    load_ros_pair(&l, &r).unwrap();
    for (i, png) in png_seeds().iter().take(3).enumerate() {
        let d = scratch();
        std::fs::write(d.path().join("left_000000.png"), &png_seeds()[0]).unwrap();
        std::fs::write(d.path().join("right_000000.png"), png).unwrap();
        let mut s = DirSource::open(&DirSourceConfig::new(d.path())).unwrap();
        let (mut a, mut b) = (vec![0u8; s.rgb_len()], vec![0u8; s.rgb_len()]);
        assert!(s.next_into(&mut a, &mut b).unwrap().is_some(), "png {i}");
    }
}
