//! Rectification of raw, distorted stereo pairs (thesis 3.2.2-3.2.3): the simulator renders
//! what an uncalibrated rig sees (barrel lenses, the right camera slightly rolled and
//! pitched), the calibration it reports is written to and read back from both file
//! formats, and the rectified pair has no vertical disparity left.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use capture::calibration::{
    load_ros_pair, load_stereo_calibration, CalibrationError, ProblemKind, StereoCalibration,
};
use capture::rectify::{RectifyError, StereoRectifier};
use capture::render::{CameraModel, CameraMount, ChairPose, LensModel, RawOptics, Renderer};
use capture::scenario::{load_scenario, Scenario};

const W: usize = 640;
const H: usize = 480;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn corridor() -> Scenario {
    load_scenario(&repo().join("config/scenarios/corridor.toml")).unwrap()
}

/// The test rig: barrel lenses (k1 = -0.25), the right camera rolled 0.5 deg and pitched
/// 0.3 deg about its own axes, a little tangential distortion on the right.
fn rig_optics() -> RawOptics {
    RawOptics {
        left_lens: LensModel {
            k1: -0.25,
            ..LensModel::default()
        },
        right_lens: LensModel {
            k1: -0.25,
            k2: 0.02,
            p1: 0.0005,
            p2: -0.0003,
            k3: 0.0,
        },
        right_rotation_rad: [0.3f64.to_radians(), 0.0, 0.5f64.to_radians()],
    }
}

/// A level camera (no pitch), so the corridor's side wall is fronto-parallel.
fn level_mount() -> CameraMount {
    CameraMount {
        pitch_down_rad: 0.0,
        ..CameraMount::default()
    }
}

fn renderer(optics: RawOptics) -> Renderer {
    Renderer::new(CameraModel::default(), level_mount())
        .unwrap()
        .with_raw_optics(optics)
        .unwrap()
}

/// The chair at x = 8 m facing the corridor's left wall (y = 1.0 m): the camera is 1.4 m
/// from it and sees nothing else.
fn wall_pose() -> ChairPose {
    ChairPose {
        x_m: 8.0,
        y_m: -0.7,
        yaw_rad: std::f64::consts::FRAC_PI_2,
    }
}
const WALL_DEPTH_M: f64 = 1.4;

fn render(r: &Renderer, s: &Scenario) -> (Vec<u8>, Vec<u8>) {
    let n = r.camera().rgb_len();
    let mut left = vec![0; n];
    let mut right = vec![0; n];
    r.render_into(s, wall_pose(), 0.0, &mut left, &mut right)
        .unwrap();
    (left, right)
}

fn grey(rgb: &[u8]) -> Vec<f32> {
    rgb.chunks_exact(3)
        .map(|p| (f32::from(p[0]) + f32::from(p[1]) + f32::from(p[2])) / 3.0)
        .collect()
}

/// A match of a left patch in the right image: (dx, dy) so that left (u, v) is at right
/// (u - dx, v + dy), with parabola subpixel refinement in x and y.
fn match_patch(l: &[f32], r: &[f32], u: usize, v: usize) -> Option<(f64, f64)> {
    const HALF: i64 = 7;
    const DX: std::ops::Range<i64> = 0..72;
    const DY: i64 = 6;
    let at = |img: &[f32], x: i64, y: i64| img[y as usize * W + x as usize];
    let (u, v) = (u as i64, v as i64);
    let cost = |dx: i64, dy: i64| -> f64 {
        let mut s = 0.0f64;
        for j in -HALF..=HALF {
            for i in -HALF..=HALF {
                let a = at(l, u + i, v + j);
                let b = at(r, u + i - dx, v + j + dy);
                s += f64::from(a - b).powi(2);
            }
        }
        s
    };
    let mut best = (f64::INFINITY, 0, 0);
    for dy in -DY..=DY {
        for dx in DX {
            let c = cost(dx, dy);
            if c < best.0 {
                best = (c, dx, dy);
            }
        }
    }
    let (c0, dx, dy) = best;
    if dx <= DX.start || dx >= DX.end - 1 || dy.abs() >= DY {
        return None;
    }
    let sub = |cm: f64, cp: f64| {
        let den = cm - 2.0 * c0 + cp;
        if den > 0.0 {
            0.5 * (cm - cp) / den
        } else {
            0.0
        }
    };
    let fx = sub(cost(dx - 1, dy), cost(dx + 1, dy));
    let fy = sub(cost(dx, dy - 1), cost(dx, dy + 1));
    Some((dx as f64 + fx, dy as f64 + fy))
}

/// Feature points of the left image: a grid, keeping the points whose patch has strong
/// gradients in both directions (smallest structure-tensor eigenvalue).
fn features(l: &[f32]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for v in (40..H - 40).step_by(20) {
        for u in (100..W - 40).step_by(20) {
            let (mut sxx, mut syy, mut sxy) = (0.0f64, 0.0f64, 0.0f64);
            for y in v - 7..=v + 7 {
                for x in u - 7..=u + 7 {
                    let gx = f64::from(l[y * W + x + 1] - l[y * W + x - 1]);
                    let gy = f64::from(l[(y + 1) * W + x] - l[(y - 1) * W + x]);
                    sxx += gx * gx;
                    syy += gy * gy;
                    sxy += gx * gy;
                }
            }
            let tr = sxx + syy;
            let det = sxx * syy - sxy * sxy;
            let min_eig = 0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt());
            if min_eig > 225.0 * 20.0 {
                out.push((u, v));
            }
        }
    }
    out
}

fn percentile(mut x: Vec<f64>, q: f64) -> f64 {
    x.sort_by(f64::total_cmp);
    x[((x.len() - 1) as f64 * q).round() as usize]
}

/// (|dy| values, dx values) of every feature matched between the two images.
fn disparities(left: &[u8], right: &[u8]) -> (Vec<f64>, Vec<f64>) {
    let (l, r) = (grey(left), grey(right));
    let mut dys = Vec::new();
    let mut dxs = Vec::new();
    for (u, v) in features(&l) {
        if let Some((dx, dy)) = match_patch(&l, &r, u, v) {
            dys.push(dy.abs());
            dxs.push(dx);
        }
    }
    (dys, dxs)
}

#[test]
fn rectified_pair_has_no_vertical_disparity() {
    let s = corridor();
    let r = renderer(rig_optics());
    let (raw_l, raw_r) = render(&r, &s);
    let cal = r.calibration();
    let rect = StereoRectifier::new(&cal).unwrap();
    let mut out_l = vec![0u8; rect.rgb_len()];
    let mut out_r = vec![0u8; rect.rgb_len()];
    rect.rectify_into(&raw_l, &raw_r, &mut out_l, &mut out_r)
        .unwrap();
    // every rectified pixel has a source: a barrel lens's image covers the pinhole's
    assert_eq!(rect.left().covered_pixels(), W * H);
    assert_eq!(rect.right().covered_pixels(), W * H);

    let (raw_dy, _) = disparities(&raw_l, &raw_r);
    let (rect_dy, rect_dx) = disparities(&out_l, &out_r);
    assert!(raw_dy.len() > 200, "raw: {} matches", raw_dy.len());
    assert!(rect_dy.len() > 200, "rectified: {} matches", rect_dy.len());
    let raw_med = percentile(raw_dy.clone(), 0.5);
    let raw_p95 = percentile(raw_dy.clone(), 0.95);
    let med = percentile(rect_dy.clone(), 0.5);
    let p95 = percentile(rect_dy.clone(), 0.95);
    println!(
        "vertical disparity |dy| px: raw median {raw_med:.3} p95 {raw_p95:.3} ({} points); \
         rectified median {med:.3} p95 {p95:.3} max {:.3} ({} points)",
        raw_dy.len(),
        percentile(rect_dy.clone(), 1.0),
        rect_dy.len()
    );
    assert!(med < 0.5 && p95 < 0.5, "rectified: median {med}, p95 {p95}");
    // the raw pair shows the fault the rectification removes: the test can fail
    assert!(raw_med > 1.0, "raw median {raw_med}");
    assert!(raw_med > 5.0 * med);
    // and the horizontal disparity is the wall's, f B / Z
    let (fx, _, _, _, b) = cal.rectified_geometry();
    let want = fx * b / WALL_DEPTH_M;
    let dx_med = percentile(rect_dx.clone(), 0.5);
    println!("horizontal disparity: median {dx_med:.3} px, f B / Z = {want:.3} px");
    assert!((dx_med - want).abs() < 0.5, "{dx_med} vs {want}");
}

#[test]
fn distortion_only_rectifies_back_to_the_ideal_image() {
    // without rotation R1 = R2 = I and P = [K | 0]: the rectified pair is the ideal render
    let s = corridor();
    let optics = RawOptics {
        right_rotation_rad: [0.0; 3],
        ..rig_optics()
    };
    let raw = renderer(optics);
    let ideal = renderer(RawOptics::default());
    let (raw_l, raw_r) = render(&raw, &s);
    let (ideal_l, ideal_r) = render(&ideal, &s);
    let rect = StereoRectifier::new(&raw.calibration()).unwrap();
    let mut out_l = vec![0u8; rect.rgb_len()];
    let mut out_r = vec![0u8; rect.rgb_len()];
    rect.rectify_into(&raw_l, &raw_r, &mut out_l, &mut out_r)
        .unwrap();
    let mad = |a: &[u8], b: &[u8]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| f64::from(x.abs_diff(*y)))
            .sum::<f64>()
            / a.len() as f64
    };
    for (name, raw_img, out, want) in [
        ("left", &raw_l, &out_l, &ideal_l),
        ("right", &raw_r, &out_r, &ideal_r),
    ] {
        let before = mad(raw_img, want);
        let after = mad(out, want);
        println!("{name}: mean |raw - ideal| {before:.2}, mean |rectified - ideal| {after:.2}");
        assert!(after < 0.4 * before, "{name}: {after} vs {before}");
    }
    // the vertical disparity of the distortion-only rig is small already; a geometric
    // check of the table: the rectified image's centre comes from the raw centre
    let (u, v) = rect.left().remap_point(320.0, 240.0).unwrap();
    assert!((u - 320.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9);
}

// ---------------------------------------------------------------------------------------
// Files.

fn rig_calibration() -> StereoCalibration {
    renderer(rig_optics()).calibration()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The 1-based line of the first line of `text` that starts (after indentation) with
/// `prefix`, searching from line `after` on.
fn line_of(text: &str, prefix: &str, after: usize) -> usize {
    text.lines()
        .enumerate()
        .skip(after.saturating_sub(1))
        .find(|(_, l)| l.trim_start().starts_with(prefix))
        .map(|(i, _)| i + 1)
        .unwrap()
}

fn problems_of(err: CalibrationError) -> Vec<capture::calibration::Problem> {
    match err {
        CalibrationError::Invalid { problems } => problems,
        other => panic!("expected Invalid, got {other}"),
    }
}

#[test]
fn both_formats_round_trip() {
    let cal = rig_calibration();
    cal.validate().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let ros = write(dir.path(), "stereo.yaml", &cal.to_ros_yaml());
    let cv = write(dir.path(), "stereo_cv.yaml", &cal.to_opencv_yaml());
    let l = write(dir.path(), "left.yaml", &cal.left.to_ros_yaml("left"));
    let r = write(dir.path(), "right.yaml", &cal.right.to_ros_yaml("right"));
    assert_eq!(load_stereo_calibration(&ros).unwrap(), cal);
    assert_eq!(load_stereo_calibration(&cv).unwrap(), cal);
    assert_eq!(load_ros_pair(&l, &r).unwrap(), cal);
    // the geometry for the frame headers
    let (fx, fy, cx, cy, b) = cal.rectified_geometry();
    assert_eq!((fx, fy, cx, cy), (493.0, 493.0, 320.0, 240.0));
    assert!((b - 0.12).abs() < 1e-12, "{b}");
}

#[test]
fn example_files_are_the_test_rig() {
    let cal = rig_calibration();
    let dir = repo().join("config/calibration");
    for name in ["example_stereo.yaml", "example_stereo_opencv.yaml"] {
        let loaded = load_stereo_calibration(&dir.join(name)).unwrap();
        let close = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
        };
        for (got, want) in [(&loaded.left, &cal.left), (&loaded.right, &cal.right)] {
            assert_eq!(
                (got.width_px, got.height_px),
                (want.width_px, want.height_px)
            );
            assert!(close(&got.d, &want.d), "{name}: D");
            let flat3 = |m: &[[f64; 3]; 3]| m.iter().flatten().copied().collect::<Vec<_>>();
            let flat4 = |m: &[[f64; 4]; 3]| m.iter().flatten().copied().collect::<Vec<_>>();
            assert!(close(&flat3(&got.k), &flat3(&want.k)), "{name}: K");
            assert!(close(&flat3(&got.r), &flat3(&want.r)), "{name}: R");
            assert!(close(&flat4(&got.p), &flat4(&want.p)), "{name}: P");
        }
    }
}

/// What OpenCV's `FileStorage` writes: e-notation, `0.`, data lists over several lines,
/// `width`/`height` keys, and R T Q alongside.
#[test]
fn opencv_as_opencv_writes_it() {
    let m = |name: &str, rows: u32, cols: u32, data: &str| {
        format!("{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: {data}\n")
    };
    let k = "[ 4.9300000000000000e+02, 0., 3.2000000000000000e+02, 0.,\n       4.9300000000000000e+02, 2.4000000000000000e+02, 0., 0., 1. ]";
    let d = "[ -2.5000000000000000e-01, 0., 0., 0., 0. ]";
    let i3 = "[ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]";
    let p1 = "[ 493., 0., 320., 0., 0., 493., 240., 0., 0., 0., 1., 0. ]";
    let p2 =
        "[ 493., 0., 320., -5.9160000000000004e+01, 0., 493., 240., 0., 0.,\n       0., 1., 0. ]";
    let mut text = String::from("%YAML:1.0\n---\nwidth: 640\nheight: 480\n");
    for (i, p) in [(1, p1), (2, p2)] {
        text += &m(&format!("K{i}"), 3, 3, k);
        text += &m(&format!("D{i}"), 1, 5, d);
        text += &m(&format!("R{i}"), 3, 3, i3);
        text += &m(&format!("P{i}"), 3, 4, p);
    }
    text += &m("R", 3, 3, i3);
    text += &m("T", 3, 1, "[ -0.12, 0., 0. ]");
    let dir = tempfile::tempdir().unwrap();
    let cal = load_stereo_calibration(&write(dir.path(), "cv.yml", &text)).unwrap();
    assert_eq!(cal.left.k[0], [493.0, 0.0, 320.0]);
    assert_eq!(cal.right.d, vec![-0.25, 0.0, 0.0, 0.0, 0.0]);
    let (_, _, _, _, b) = cal.rectified_geometry();
    assert!((b - 0.12).abs() < 1e-12);
}

// ---------------------------------------------------------------------------------------
// Every error path names the file, the line and the key.

#[test]
fn missing_file_names_the_path() {
    let path = Path::new("/nonexistent/calibration/stereo.yaml");
    let err = load_stereo_calibration(path).unwrap_err();
    assert!(matches!(err, CalibrationError::Io { .. }), "{err}");
    assert!(
        err.to_string()
            .contains("/nonexistent/calibration/stereo.yaml"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let ok = write(
        dir.path(),
        "l.yaml",
        &rig_calibration().left.to_ros_yaml("left"),
    );
    let err = load_ros_pair(&ok, path).unwrap_err();
    assert!(err.to_string().contains("stereo.yaml"), "{err}");
}

#[test]
fn bad_yaml_line_names_file_and_line() {
    let text = rig_calibration().to_ros_yaml();
    let line = line_of(&text, "rows:", line_of(&text, "right:", 1));
    let bad = text
        .lines()
        .enumerate()
        .map(|(i, l)| if i + 1 == line { "    rows 3" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "bad.yaml", &bad);
    let err = load_stereo_calibration(&path).unwrap_err();
    let CalibrationError::Syntax { line: l, .. } = &err else {
        panic!("expected Syntax, got {err}");
    };
    assert_eq!(*l, line);
    let msg = err.to_string();
    assert!(msg.contains(&format!("bad.yaml:{line}:")), "{msg}");
    assert!(msg.contains("rows 3"), "{msg}");

    // an unclosed list in the OpenCV format
    let cv = rig_calibration().to_opencv_yaml();
    let k2 = line_of(&cv, "K2:", 1);
    let data = line_of(&cv, "data:", k2);
    let bad = cv
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i + 1 == data {
                l.trim_end_matches(']').to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let err = load_stereo_calibration(&write(dir.path(), "cv.yaml", &bad)).unwrap_err();
    // the open list swallows the following lines until a ']' turns up
    assert!(matches!(err, CalibrationError::Syntax { .. }), "{err}");
    assert!(err.to_string().contains("cv.yaml:"), "{err}");
}

#[test]
fn missing_key_names_the_section_and_line() {
    let text = rig_calibration().to_ros_yaml();
    let right = line_of(&text, "right:", 1);
    let pm = line_of(&text, "projection_matrix:", right);
    // drop the right camera's projection matrix (4 lines) and the left's image_height
    let ih = line_of(&text, "image_height:", 1);
    let bad = text
        .lines()
        .enumerate()
        .filter(|(i, _)| !(pm..pm + 4).contains(&(i + 1)) && i + 1 != ih)
        .map(|(_, l)| l)
        .collect::<Vec<_>>()
        .join("\n");
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "missing.yaml", &bad);
    let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
    assert_eq!(problems.len(), 2, "{problems:#?}");
    let p = &problems[0];
    assert_eq!(
        (p.key.as_str(), p.kind, p.line),
        ("left.image_height", ProblemKind::MissingKey, Some(2))
    );
    let p = &problems[1];
    assert_eq!(
        (p.key.as_str(), p.kind, p.line),
        (
            "right.projection_matrix",
            ProblemKind::MissingKey,
            Some(right - 1)
        )
    );
    assert_eq!(p.path.as_deref(), Some(path.as_path()));
    let msg = CalibrationError::Invalid {
        problems: problems.clone(),
    }
    .to_string();
    assert!(
        msg.contains(&format!(
            "missing.yaml:{}: right.projection_matrix",
            right - 1
        )),
        "{msg}"
    );

    // the OpenCV format without P2 and without a size
    let cv = rig_calibration().to_opencv_yaml();
    let p2 = line_of(&cv, "P2:", 1);
    let bad: String = cv
        .lines()
        .enumerate()
        .filter(|(i, l)| !(p2..p2 + 5).contains(&(i + 1)) && !l.starts_with("image_width"))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let problems =
        problems_of(load_stereo_calibration(&write(dir.path(), "cv.yaml", &bad)).unwrap_err());
    let keys: Vec<&str> = problems.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(keys, ["image_width", "P2"], "{problems:#?}");
    assert!(problems.iter().all(|p| p.kind == ProblemKind::MissingKey));
}

#[test]
fn non_orthonormal_rotation_is_named() {
    let mut cal = rig_calibration();
    cal.right.r[0][1] += 1e-4;
    let dir = tempfile::tempdir().unwrap();
    for (name, text, key, prefix, after) in [
        (
            "ros.yaml",
            cal.to_ros_yaml(),
            "right.rectification_matrix",
            "rectification_matrix:",
            "right:",
        ),
        ("cv.yaml", cal.to_opencv_yaml(), "R2", "R2:", "%YAML"),
    ] {
        let path = write(dir.path(), name, &text);
        let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
        assert_eq!(problems.len(), 1, "{problems:#?}");
        let p = &problems[0];
        let line = line_of(&text, prefix, line_of(&text, after, 1));
        assert_eq!(
            (p.key.as_str(), p.kind, p.line),
            (key, ProblemKind::NotOrthonormal, Some(line))
        );
        assert!(
            p.to_string().contains(&format!("{name}:{line}: {key}:")),
            "{p}"
        );
    }
    // the rectifier refuses it too
    let err = StereoRectifier::new(&cal).unwrap_err();
    assert!(
        matches!(err, RectifyError::InvalidCalibration { .. }),
        "{err}"
    );
}

#[test]
fn wrong_sizes_are_named_all_at_once() {
    let text = rig_calibration().to_ros_yaml();
    let right = line_of(&text, "right:", 1);
    let width = line_of(&text, "image_width:", 1);
    let k_rows = line_of(&text, "rows:", line_of(&text, "camera_matrix:", right));
    let d_data = line_of(
        &text,
        "data:",
        line_of(&text, "distortion_coefficients:", 1),
    );
    let bad = text
        .lines()
        .enumerate()
        .map(|(i, l)| match i + 1 {
            n if n == width => "  image_width: 4".to_string(),
            n if n == k_rows => "    rows: 2".to_string(),
            n if n == d_data => "    data: [-0.25, 0.0, 0.0]".to_string(),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "sizes.yaml", &bad);
    let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
    let got: Vec<(&str, ProblemKind, Option<usize>)> = problems
        .iter()
        .map(|p| (p.key.as_str(), p.kind, p.line))
        .collect();
    // the shape errors are found while reading; the size check then needs sound values,
    // so fix the shapes and the image size is reported
    assert_eq!(
        got,
        [
            (
                "left.distortion_coefficients.data",
                ProblemKind::Shape,
                Some(d_data)
            ),
            (
                "right.camera_matrix",
                ProblemKind::Shape,
                Some(line_of(&text, "camera_matrix:", right))
            ),
        ],
        "{problems:#?}"
    );
    let only_width = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i + 1 == width {
                "  image_width: 4"
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let path = write(dir.path(), "width.yaml", &only_width);
    let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
    let got: Vec<(&str, ProblemKind, Option<usize>)> = problems
        .iter()
        .map(|p| (p.key.as_str(), p.kind, p.line))
        .collect();
    assert_eq!(
        got,
        [
            ("left.image_width", ProblemKind::ImageSize, Some(width)),
            (
                "right.image_width",
                ProblemKind::ImageSize,
                Some(line_of(&text, "image_width:", right))
            ),
        ],
        "{problems:#?}"
    );
    assert!(problems[0].message.contains("4 px"), "{}", problems[0]);
}

#[test]
fn other_errors_are_named() {
    let cal = rig_calibration();
    let dir = tempfile::tempdir().unwrap();
    // left and right swapped: the baseline is negative and the P1 column is not zero
    let swapped = StereoCalibration {
        left: cal.right.clone(),
        right: cal.left.clone(),
    };
    let path = write(dir.path(), "swapped.yaml", &swapped.to_opencv_yaml());
    let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
    let kinds: Vec<(&str, ProblemKind)> =
        problems.iter().map(|p| (p.key.as_str(), p.kind)).collect();
    assert_eq!(
        kinds,
        [
            ("P1", ProblemKind::Inconsistent),
            ("P2", ProblemKind::Baseline)
        ],
        "{problems:#?}"
    );
    // unknown keys, a non-number, NaN and a negative focal length, in one report
    let text = cal
        .to_ros_yaml()
        .replacen("camera_name: left", "camera_nme: left", 1)
        .replacen("image_height: 480", "image_height: 480.5", 1)
        .replacen("data: [493.0,", "data: [.nan,", 1)
        .replacen("data: [493.0,", "data: [-493.0,", 1);
    let path = write(dir.path(), "many.yaml", &text);
    let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
    let kinds: Vec<(&str, ProblemKind)> =
        problems.iter().map(|p| (p.key.as_str(), p.kind)).collect();
    assert_eq!(
        kinds,
        [
            ("left.camera_nme", ProblemKind::UnknownKey),
            ("left.image_height", ProblemKind::BadValue),
        ],
        "{problems:#?}"
    );
    let text = cal
        .to_ros_yaml()
        .replacen("data: [493.0,", "data: [.nan,", 1)
        .replacen("data: [493.0,", "data: [-493.0,", 1);
    let path = write(dir.path(), "values.yaml", &text);
    let problems = problems_of(load_stereo_calibration(&path).unwrap_err());
    let kinds: Vec<(&str, ProblemKind)> =
        problems.iter().map(|p| (p.key.as_str(), p.kind)).collect();
    assert_eq!(
        kinds,
        [
            ("left.camera_matrix", ProblemKind::NotFinite),
            ("left.projection_matrix", ProblemKind::FocalLength),
        ],
        "{problems:#?}"
    );
    // neither format; a single camera file
    let path = write(dir.path(), "other.yaml", "foo: 1\n");
    let err = load_stereo_calibration(&path).unwrap_err();
    assert!(
        matches!(err, CalibrationError::UnknownFormat { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("other.yaml"), "{err}");
    let path = write(dir.path(), "single.yaml", &cal.left.to_ros_yaml("left"));
    let err = load_stereo_calibration(&path).unwrap_err();
    assert!(err.to_string().contains("load_ros_pair"), "{err}");
    // a pair whose right file lacks a key names the right file
    let l = write(dir.path(), "l.yaml", &cal.left.to_ros_yaml("left"));
    let r_text = cal
        .right
        .to_ros_yaml("right")
        .replace("distortion_model: plumb_bob\n", "");
    let r = write(dir.path(), "r.yaml", &r_text);
    let problems = problems_of(load_ros_pair(&l, &r).unwrap_err());
    assert_eq!(problems.len(), 1, "{problems:#?}");
    assert_eq!(problems[0].key, "distortion_model");
    assert_eq!(problems[0].path.as_deref(), Some(r.as_path()));
    // an unsupported distortion model
    let r_text = cal
        .right
        .to_ros_yaml("right")
        .replace("plumb_bob", "equidistant");
    let r = write(dir.path(), "r2.yaml", &r_text);
    let problems = problems_of(load_ros_pair(&l, &r).unwrap_err());
    assert_eq!(problems[0].kind, ProblemKind::Distortion, "{problems:#?}");
    assert_eq!(
        problems[0].line,
        Some(line_of(&r_text, "distortion_model:", 1))
    );
}

#[test]
fn rectifier_checks_buffer_sizes() {
    let rect = StereoRectifier::new(&rig_calibration()).unwrap();
    let n = rect.rgb_len();
    let raw = vec![0u8; n];
    let mut a = vec![0u8; n];
    let mut small = vec![0u8; 10];
    let err = rect
        .rectify_into(&raw, &raw, &mut small, &mut a)
        .unwrap_err();
    assert!(
        matches!(
            err,
            RectifyError::BufferSize {
                buffer: "out_left_rgb",
                expected: 921_600,
                found: 10
            }
        ),
        "{err}"
    );
}

/// Timing note, not a test of speed: `cargo test --release -p capture --test
/// rectification -- --ignored --nocapture rectify_timing`.
#[test]
#[ignore]
fn rectify_timing() {
    let r = renderer(rig_optics());
    let rect = StereoRectifier::new(&r.calibration()).unwrap();
    let (raw_l, raw_r) = render(&r, &corridor());
    let mut out_l = vec![0u8; rect.rgb_len()];
    let mut out_r = vec![0u8; rect.rgb_len()];
    for _ in 0..10 {
        rect.rectify_into(&raw_l, &raw_r, &mut out_l, &mut out_r)
            .unwrap();
    }
    let n = 300;
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        rect.rectify_into(&raw_l, &raw_r, &mut out_l, &mut out_r)
            .unwrap();
    }
    let ms = t0.elapsed().as_secs_f64() * 1e3 / f64::from(n);
    let t1 = std::time::Instant::now();
    let _ = StereoRectifier::new(&r.calibration()).unwrap();
    println!(
        "rectify_into 640x480 pair: {ms:.3} ms per pair ({} threads); building the tables {:.1} ms",
        rayon::current_num_threads(),
        t1.elapsed().as_secs_f64() * 1e3
    );
}
