//! Mapping through the real matcher on rendered approaches (issue 4's targets):
//!
//! - width within +-5 cm and height within +-5 cm at 2 to 3 m, in at least 95 % of the
//!   frames of a 100-frame approach;
//! - the bar, table and step cases classified right in every frame from 3.0 m down to the
//!   stopping distance.
//!
//! Each frame: the capture sim renders the stereo pair from the chair's pose, the stereo
//! matcher (default configuration: colour SAD, every refinement) computes the disparity as on
//! the wire (u16 Q4), and the mapper (default configuration) builds the distance map. No
//! processes, no IPC: the libraries the services wrap, through
//! `estimation::rendered::RenderedPipeline` (which the estimation harness's rendered
//! approaches use too).
//!
//! Distances are from the base origin to the nearest face of the scene's obstacle along x.
//! The stopping distance is where the chair's front (0.75 m ahead of the base origin: a
//! 1.10 m chair with its drive axle 0.35 m from the rear) is the safe distance k_s = 0.50 m
//! from that face: 1.25 m.

// A test that cannot set up its scene should stop loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use capture::scenario::{load_scenario, Scenario};
use estimation::rendered::RenderedPipeline;
use estimation::{EstimationConfig, Estimator};
use ipc_types::{DistanceMap, DriveMode, DriveReason, Freespace};
use mapping::MappingConfig;

/// Width tolerance through the matcher, metres.
const WIDTH_TOL_M: f32 = 0.05;
/// Height tolerance through the matcher, metres.
const HEIGHT_TOL_M: f32 = 0.05;
/// Share of frames that must be inside both tolerances.
const MIN_GOOD_SHARE: f64 = 0.95;
/// Frames of the accuracy approach (3.0 m to 2.0 m).
const ACCURACY_FRAMES: usize = 100;
/// Chair front ahead of the base origin, metres.
const CHAIR_FRONT_M: f64 = 0.75;
/// Safe distance k_s, metres.
const SAFE_DISTANCE_M: f64 = 0.50;
/// Where an approach stops: the front at k_s from the obstacle.
const STOPPING_DISTANCE_M: f64 = CHAIR_FRONT_M + SAFE_DISTANCE_M;
/// Spacing of the classification approach's frames, metres (3.0 m to 1.25 m: 36 frames).
const CLASSIFY_STEP_M: f64 = 0.05;

fn scene(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../services/mapping/tests/scenes")
        .join(format!("{name}.toml"));
    load_scenario(&path).unwrap()
}

fn freespaces(map: &DistanceMap) -> &[Freespace] {
    &map.freespaces[..map.freespace_count as usize]
}

/// The freespace whose centre is nearest to `y_m` within 0.25 m, if any.
fn freespace_near(map: &DistanceMap, y_m: f32) -> Option<Freespace> {
    freespaces(map)
        .iter()
        .filter(|f| (f.centre_y_m - y_m).abs() < 0.25)
        .min_by(|a, b| {
            (a.centre_y_m - y_m)
                .abs()
                .total_cmp(&(b.centre_y_m - y_m).abs())
        })
        .copied()
}

fn range_ahead_m(map: &DistanceMap) -> f32 {
    let b = ((0.0 - map.polar_start_rad) / map.polar_bin_rad).floor() as usize;
    map.polar_range_m[b]
}

fn passable(f: &Freespace, cfg: &MappingConfig) -> bool {
    f.width_m >= cfg.safe_diameter_m && f.height_m >= cfg.chair_height_m
}

fn show(f: Option<Freespace>) -> String {
    match f {
        None => "none".to_owned(),
        Some(f) => format!(
            "w {:.3} h {} at y {:.2}, {:.2} m",
            f.width_m,
            if f.height_m == f32::MAX {
                "open".to_owned()
            } else {
                format!("{:.3}", f.height_m)
            },
            f.centre_y_m,
            f.distance_m
        ),
    }
}

/// One expected gap: where its centre is, its width, its height (`None`: open) and how
/// far behind the obstacle's face the lowest overhead edge is.
struct Gap {
    centre_y_m: f32,
    width_m: f32,
    height_m: Option<f32>,
    depth_m: f64,
}

/// The default camera mount: above the floor, ahead of the base origin, and the top of
/// its view above the horizontal (half the vertical field of view, atan(240 / 493), less
/// the 10 degree pitch).
const CAMERA_HEIGHT_M: f64 = 1.0;
const CAMERA_FORWARD_M: f64 = 0.30;
const CAMERA_TOP_RAD: f64 = 0.452_9 - 0.174_53;
/// The bottom of its view below the horizontal: half the field of view plus the pitch.
const CAMERA_BOTTOM_RAD: f64 = 0.452_9 + 0.174_53;

/// Runs the 100-frame approach from 3.0 m to 2.0 m and checks every gap in every frame;
/// returns the share of frames in which every gap was within both tolerances.
fn accuracy_approach(name: &str, front_x_m: f64, gaps: &[Gap]) -> f64 {
    let scenario = scene(name);
    let mut p = RenderedPipeline::new().unwrap();
    let mut good = 0usize;
    let mut width_err = Vec::new();
    for k in 0..ACCURACY_FRAMES {
        let distance_m = 3.0 - 1.0 * k as f64 / (ACCURACY_FRAMES - 1) as f64;
        let map = p.frame_at_x(&scenario, front_x_m - distance_m).unwrap();
        let mut ok = true;
        for g in gaps {
            let f = freespace_near(&map, g.centre_y_m);
            // what is above the top of the camera's view reads as open
            let seen_height = g.height_m.filter(|&h| {
                let ahead_of_camera_m = distance_m + g.depth_m - CAMERA_FORWARD_M;
                (f64::from(h) - CAMERA_HEIGHT_M).atan2(ahead_of_camera_m) <= CAMERA_TOP_RAD
            });
            let inside = f.is_some_and(|f| {
                let w_ok = (f.width_m - g.width_m).abs() <= WIDTH_TOL_M;
                let h_ok = match seen_height {
                    None => f.height_m == f32::MAX,
                    Some(h) => (f.height_m - h).abs() <= HEIGHT_TOL_M,
                };
                width_err.push((f.width_m - g.width_m).abs());
                w_ok && h_ok
            });
            if !inside {
                println!(
                    "{name} at {distance_m:.2} m: gap at y {:.2} measured {}",
                    g.centre_y_m,
                    show(f)
                );
            }
            ok &= inside;
        }
        good += usize::from(ok);
    }
    width_err.sort_by(f32::total_cmp);
    let share = good as f64 / ACCURACY_FRAMES as f64;
    println!(
        "{name}: {good}/{ACCURACY_FRAMES} frames inside +-{WIDTH_TOL_M} m / +-{HEIGHT_TOL_M} m; \
         |width error| median {:.4} m, max {:.4} m",
        width_err
            .get(width_err.len() / 2)
            .copied()
            .unwrap_or(f32::NAN),
        width_err.last().copied().unwrap_or(f32::NAN)
    );
    share
}

/// Frame interval of the approaches' stamps (15 Hz), ns.
const FRAME_NS: u64 = 66_666_667;

/// Runs the approach from 3.0 m to the stopping distance and calls `check` on every frame
/// with the distance to the obstacle face; collects every failure. Every map also goes
/// through the estimator (default configuration, goal straight ahead) with the chair's
/// pose and 15 Hz stamps: if the obstruction ahead is `not_passable`, it must never steer
/// for a freespace through it (the zero-unsafe-pass rule on rendered approaches); if not,
/// it must decide to pass before the stopping distance.
fn classify_approach(
    name: &str,
    front_x_m: f64,
    not_passable: bool,
    mut check: impl FnMut(&DistanceMap, &MappingConfig, f64) -> Result<(), String>,
) {
    let scenario = scene(name);
    let mut p = RenderedPipeline::new().unwrap();
    let cfg = MappingConfig::default();
    let mut estimator = Estimator::new(EstimationConfig::default()).unwrap();
    let mut failures = Vec::new();
    let mut frames = 0usize;
    let mut decided_pass_at_m = None;
    let mut distance_m = 3.0;
    while distance_m >= STOPPING_DISTANCE_M - 1e-9 {
        let x_m = front_x_m - distance_m;
        let mut map = p.frame_at_x(&scenario, x_m).unwrap();
        frames += 1;
        if let Err(e) = check(&map, &cfg, distance_m) {
            failures.push(format!("at {distance_m:.2} m: {e}"));
        }
        let stamp_ns = frames as u64 * FRAME_NS;
        map.header = ipc_types::Header::new(frames as u64, stamp_ns, stamp_ns);
        let chair = estimation::eval::chair_at(x_m, 0.0, 0.0, stamp_ns);
        let out = estimator.step(&map, &chair, None, stamp_ns).unwrap();
        let through = out.reason == DriveReason::Freespace
            && out.mode == DriveMode::Auto
            && out.chosen.is_some_and(|t| {
                t.centre_y_m.abs() < 0.3 && f64::from(t.distance_m) > distance_m - 0.2
            });
        if through && not_passable {
            failures.push(format!(
                "at {distance_m:.2} m: the estimator steers through it: {out:?}"
            ));
        }
        if through && decided_pass_at_m.is_none() {
            decided_pass_at_m = Some(distance_m);
        }
        distance_m -= CLASSIFY_STEP_M;
    }
    if !not_passable && decided_pass_at_m.is_none() {
        failures.push("the estimator never decided to pass".to_owned());
    }
    println!("{name}: estimator decided to pass at {decided_pass_at_m:?} m");
    println!(
        "{name}: {} of {frames} frames from 3.0 m to {STOPPING_DISTANCE_M} m classified right",
        frames - failures.len()
    );
    assert!(
        failures.is_empty(),
        "{name}: {} frames wrong:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn one_metre_gap_measured_through_the_matcher() {
    let share = accuracy_approach(
        "one-gap-100",
        2.5,
        &[Gap {
            centre_y_m: 0.0,
            width_m: 1.0,
            height_m: None,
            depth_m: 0.0,
        }],
    );
    assert!(share >= MIN_GOOD_SHARE, "{share}");
}

#[test]
fn two_gaps_measured_through_the_matcher() {
    let share = accuracy_approach(
        "two-gaps-110-070",
        2.5,
        &[
            Gap {
                centre_y_m: 0.70,
                width_m: 1.10,
                height_m: None,
                depth_m: 0.0,
            },
            Gap {
                centre_y_m: -0.60,
                width_m: 0.70,
                height_m: None,
                depth_m: 0.0,
            },
        ],
    );
    assert!(share >= MIN_GOOD_SHARE, "{share}");
}

#[test]
fn bars_measured_through_the_matcher() {
    for (name, height_m) in [("bar-120", 1.20), ("bar-160", 1.60)] {
        let share = accuracy_approach(
            name,
            2.35,
            // the bar is 0.15 m behind the pillars' faces
            &[Gap {
                centre_y_m: 0.0,
                width_m: 1.0,
                height_m: Some(height_m),
                depth_m: 0.15,
            }],
        );
        assert!(share >= MIN_GOOD_SHARE, "{name}: {share}");
    }
}

#[test]
fn tables_measured_through_the_matcher() {
    for (name, height_m) in [("table-low", 0.72), ("table-high", 1.50)] {
        let share = accuracy_approach(
            name,
            2.5,
            // the underside is flat and seen longest at its far end
            &[Gap {
                centre_y_m: 0.0,
                width_m: 1.10,
                height_m: Some(height_m),
                depth_m: 0.8,
            }],
        );
        assert!(share >= MIN_GOOD_SHARE, "{name}: {share}");
    }
}

/// A low gap (under a bar or a table top) is not passable and is an obstacle straight
/// ahead in the scan, from its mouth to the obstruction.
fn low_gap_blocks(
    map: &DistanceMap,
    cfg: &MappingConfig,
    distance_m: f64,
    block_from_face_m: f64,
) -> Result<(), String> {
    // a passable freespace through the obstruction: centred on it, no nearer than its face
    if let Some(f) = freespaces(map).iter().find(|f| {
        passable(f, cfg) && f.centre_y_m.abs() < 0.3 && f64::from(f.distance_m) > distance_m - 0.2
    }) {
        return Err(format!("passable freespace through it: {}", show(Some(*f))));
    }
    // the low gap's mouth (between the faces) or the obstruction itself, whichever is seen
    let r = f64::from(range_ahead_m(map));
    let (near, far) = (distance_m - 0.10, distance_m + block_from_face_m + 0.10);
    if !(near..=far).contains(&r) {
        return Err(format!(
            "scan straight ahead {r:.3} m, expected the obstruction in {near:.3}..{far:.3} m"
        ));
    }
    Ok(())
}

/// A high gap is passable and open straight ahead in the scan.
fn high_gap_passes(map: &DistanceMap, cfg: &MappingConfig, distance_m: f64) -> Result<(), String> {
    let f = freespace_near(map, 0.0);
    if !f.is_some_and(|f| passable(&f, cfg)) {
        return Err(format!("gap ahead not passable: {}", show(f)));
    }
    let r = f64::from(range_ahead_m(map));
    if r < distance_m + 1.0 {
        return Err(format!("scan straight ahead blocked at {r:.3} m"));
    }
    Ok(())
}

#[test]
fn bar_cases_classified_in_every_frame_down_to_the_stopping_distance() {
    // the bar is 0.15 m behind the pillars' faces
    classify_approach("bar-120", 2.35, true, |m, c, d| {
        low_gap_blocks(m, c, d, 0.15)
    });
    classify_approach("bar-160", 2.35, false, high_gap_passes);
}

#[test]
fn table_cases_classified_in_every_frame_down_to_the_stopping_distance() {
    classify_approach("table-low", 2.5, true, |m, c, d| {
        low_gap_blocks(m, c, d, 0.0)
    });
    classify_approach("table-high", 2.5, false, high_gap_passes);
}

#[test]
fn step_down_classified_in_every_frame_down_to_the_stopping_distance() {
    // nearer than this the camera sees no floor at all (the bottom of its view meets the
    // floor there): an edge nearer still is reported where the floor should have been seen
    let nearest_floor_m = CAMERA_FORWARD_M + CAMERA_HEIGHT_M / (CAMERA_BOTTOM_RAD).tan();
    classify_approach("step-down-010", 3.0, true, |map, cfg, distance_m| {
        let r = f64::from(range_ahead_m(map));
        let expected = distance_m.max(nearest_floor_m);
        if (r - expected).abs() > 0.10 {
            return Err(format!(
                "scan straight ahead {r:.3} m, expected the drop-off at {expected:.3} m"
            ));
        }
        if let Some(f) = freespaces(map)
            .iter()
            .find(|f| passable(f, cfg) && f.centre_y_m.abs() < 0.3)
        {
            return Err(format!(
                "passable freespace over the drop: {}",
                show(Some(*f))
            ));
        }
        Ok(())
    });
}
