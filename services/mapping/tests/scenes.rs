//! Mapping on scenes rendered by the capture renderer with ground-truth disparity, encoded
//! to u16 Q4 as on the wire. Targets: width within +-2 cm, height within +-3 cm at 2-3 m.

// A test or bench that cannot set up its scene should stop loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::load_scenario;
use ipc_types::{cell, DistanceMap, Freespace, StereoGeometry, GRID_COLS};
use mapping::{DisparityView, FrameStats, Mapper, MappingConfig, PointClass};

const WIDTH_TOL_M: f32 = 0.02;
const HEIGHT_TOL_M: f32 = 0.03;

struct Scene {
    renderer: Renderer,
    q4: Vec<u16>,
    disp: Vec<f32>,
    depth: Vec<f32>,
}

impl Scene {
    fn new() -> Self {
        let camera = CameraModel::default();
        let n = camera.pixel_count();
        Self {
            renderer: Renderer::new(camera, CameraMount::default()).unwrap(),
            q4: vec![0; n],
            disp: vec![0.0; n],
            depth: vec![0.0; n],
        }
    }

    fn geometry(&self) -> StereoGeometry {
        let c = self.renderer.camera();
        c.stereo_geometry()
    }

    /// Renders `name` at time `t_s` from the scenario's start pose, encodes the ground
    /// truth to Q4 and maps it.
    fn map(&mut self, mapper: &mut Mapper, name: &str, t_s: f64) -> (DistanceMap, FrameStats) {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/scenes")
            .join(format!("{name}.toml"));
        let scenario = load_scenario(&path).unwrap();
        let pose = ChairPose {
            x_m: scenario.start.x_m,
            y_m: scenario.start.y_m,
            yaw_rad: scenario.start.yaw_rad,
        };
        self.map_at(mapper, &scenario, pose, t_s)
    }

    /// Renders `scenario` at `pose` and time `t_s`, encodes the ground truth to Q4 and
    /// maps it.
    fn map_at(
        &mut self,
        mapper: &mut Mapper,
        scenario: &capture::scenario::Scenario,
        pose: ChairPose,
        t_s: f64,
    ) -> (DistanceMap, FrameStats) {
        self.renderer
            .ground_truth_into(scenario, pose, t_s, &mut self.disp, &mut self.depth)
            .unwrap();
        for (o, &d) in self.q4.iter_mut().zip(&self.disp) {
            *o = if d.is_finite() && d >= 0.0 {
                (d * 16.0).round().min(65534.0) as u16
            } else {
                u16::MAX
            };
        }
        let c = *self.renderer.camera();
        let mut out = DistanceMap::default();
        let stats = mapper
            .process_into(
                DisparityView::q4(&self.q4, c.width_px, c.height_px, self.geometry()),
                &mut out,
            )
            .unwrap();
        (out, stats)
    }
}

fn mapper() -> Mapper {
    Mapper::new(MappingConfig::default(), 640, 480).unwrap()
}

fn freespaces(map: &DistanceMap) -> &[Freespace] {
    &map.freespaces[..map.freespace_count as usize]
}

/// The freespace whose centre is nearest to `y_m` (at any distance).
fn freespace_near(map: &DistanceMap, y_m: f32) -> Freespace {
    *freespaces(map)
        .iter()
        .min_by(|a, b| {
            (a.centre_y_m - y_m)
                .abs()
                .total_cmp(&(b.centre_y_m - y_m).abs())
        })
        .unwrap_or_else(|| panic!("no freespace; got {:?}", freespaces(map)))
}

fn cell_at(map: &DistanceMap, x_m: f32, y_m: f32) -> u8 {
    let row = ((x_m - map.grid_origin_x_m) / map.grid_cell_m).floor() as usize;
    let col = ((map.grid_origin_y_m - y_m) / map.grid_cell_m).floor() as usize;
    map.grid[row * GRID_COLS + col]
}

fn range_at(map: &DistanceMap, angle_rad: f32) -> f32 {
    let b = ((angle_rad - map.polar_start_rad) / map.polar_bin_rad).floor() as usize;
    map.polar_range_m[b]
}

fn report(name: &str, f: &Freespace) {
    println!(
        "{name}: width {:.4} m (sigma {:.4}), height {} (sigma {:.4}), centre ({:.3}, {:.3}), \
         heading {:.2} deg, distance {:.3} m",
        f.width_m,
        f.width_sigma_m,
        if f.height_m == f32::MAX {
            "open".to_owned()
        } else {
            format!("{:.4} m", f.height_m)
        },
        f.height_sigma_m,
        f.centre_x_m,
        f.centre_y_m,
        f.heading_rad.to_degrees(),
        f.distance_m
    );
}

#[test]
fn one_freespace_one_metre_wide_at_two_and_a_half_metres() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, stats) = scene.map(&mut m, "one-gap-100", 0.0);
    map_is_valid(&map);
    assert!(stats.ground_plane_fitted, "{stats:?}");
    let f = freespace_near(&map, 0.0);
    report("one-gap-100", &f);
    assert!((f.width_m - 1.0).abs() <= WIDTH_TOL_M, "{f:?}");
    assert_eq!(f.height_m, f32::MAX, "nothing overhead: {f:?}");
    assert!((f.distance_m - 2.5).abs() < 0.05, "{f:?}");
    assert!(f.centre_y_m.abs() < 0.03, "{f:?}");
    assert!(f.width_sigma_m > 0.0 && f.width_sigma_m < 0.05, "{f:?}");
    // the floor in front is free, the boxes are obstacles, the gap is open in the scan
    assert_eq!(cell_at(&map, 2.0, 0.0), cell::FREE);
    assert_eq!(cell_at(&map, 2.52, 0.75), cell::OBSTACLE);
    assert_eq!(cell_at(&map, 2.52, -0.75), cell::OBSTACLE);
    assert!(range_at(&map, 0.0) > 5.0, "{}", range_at(&map, 0.0));
    let left_box = range_at(&map, (0.75f32).atan2(2.5));
    assert!((left_box - 2.5f32.hypot(0.75)).abs() < 0.05, "{left_box}");
}

#[test]
fn two_freespaces_seventy_centimetres_and_one_ten() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, _) = scene.map(&mut m, "two-gaps-110-070", 0.0);
    map_is_valid(&map);
    let left = freespace_near(&map, 0.70);
    let right = freespace_near(&map, -0.60);
    report("two-gaps left", &left);
    report("two-gaps right", &right);
    assert!((left.width_m - 1.10).abs() <= WIDTH_TOL_M, "{left:?}");
    assert!((right.width_m - 0.70).abs() <= WIDTH_TOL_M, "{right:?}");
    assert!((left.centre_y_m - 0.70).abs() < 0.03, "{left:?}");
    assert!((right.centre_y_m + 0.60).abs() < 0.03, "{right:?}");
    assert!(left.width_m >= m.config().safe_diameter_m);
    assert!(right.width_m < m.config().safe_diameter_m);
    // nearest first
    let fs = freespaces(&map);
    assert!(
        fs.windows(2).all(|w| w[0].distance_m <= w[1].distance_m),
        "{fs:?}"
    );
}

#[test]
fn bar_at_one_twenty_makes_the_gap_an_obstacle() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, stats) = scene.map(&mut m, "bar-120", 0.0);
    map_is_valid(&map);
    let f = freespace_near(&map, 0.0);
    report("bar-120", &f);
    assert!((f.width_m - 1.0).abs() <= WIDTH_TOL_M, "{f:?}");
    assert!((f.height_m - 1.20).abs() <= HEIGHT_TOL_M, "{f:?}");
    assert!(f.height_m < m.config().chair_height_m);
    assert!(f.height_sigma_m > 0.0 && f.height_sigma_m < 0.05, "{f:?}");
    // not passable: an obstacle in the map and in the scan (thesis fig. 3.26)
    assert_eq!(cell_at(&map, f.centre_x_m, 0.0), cell::OBSTACLE);
    let r = range_at(&map, 0.0);
    assert!((r - 2.35).abs() < 0.05, "scan straight ahead {r}");
    assert!(stats.obstacle_points > 0);
}

#[test]
fn bar_at_one_sixty_is_passable_under() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, stats) = scene.map(&mut m, "bar-160", 0.0);
    map_is_valid(&map);
    let f = freespace_near(&map, 0.0);
    report("bar-160", &f);
    assert!((f.width_m - 1.0).abs() <= WIDTH_TOL_M, "{f:?}");
    assert!((f.height_m - 1.60).abs() <= HEIGHT_TOL_M, "{f:?}");
    assert!(f.height_m >= m.config().chair_height_m);
    assert_eq!(cell_at(&map, 2.5, 0.0), cell::OVERHEAD);
    assert!(range_at(&map, 0.0) > 5.0, "{}", range_at(&map, 0.0));
    assert!(stats.overhead_points > 0);
}

#[test]
fn low_table_top_is_an_obstacle_high_one_is_overhead() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, _) = scene.map(&mut m, "table-low", 0.0);
    map_is_valid(&map);
    let f = freespace_near(&map, 0.0);
    report("table-low", &f);
    assert!((f.width_m - 1.10).abs() <= WIDTH_TOL_M, "{f:?}");
    assert!((f.height_m - 0.72).abs() <= HEIGHT_TOL_M, "{f:?}");
    let column: Vec<u8> = (0..20)
        .map(|k| cell_at(&map, 2.4 + 0.05 * k as f32, 0.0))
        .collect();
    assert_eq!(
        cell_at(&map, f.centre_x_m, 0.0),
        cell::OBSTACLE,
        "{column:?}"
    );
    assert_eq!(cell_at(&map, 2.52, 0.0), cell::OBSTACLE, "{column:?}");
    let under_top = column[2..18]
        .iter()
        .filter(|&&c| c == cell::OBSTACLE)
        .count();
    assert!(under_top >= 10, "{column:?}");
    let r = range_at(&map, 0.0);
    assert!((r - 2.5).abs() < 0.05, "scan straight ahead {r}");

    let (map, _) = scene.map(&mut m, "table-high", 0.0);
    map_is_valid(&map);
    let f = freespace_near(&map, 0.0);
    report("table-high", &f);
    assert!((f.width_m - 1.10).abs() <= WIDTH_TOL_M, "{f:?}");
    assert!((f.height_m - 1.50).abs() <= HEIGHT_TOL_M, "{f:?}");
    assert_eq!(cell_at(&map, 2.8, 0.0), cell::OVERHEAD);
    assert!(range_at(&map, 0.0) > 5.0, "{}", range_at(&map, 0.0));
}

#[test]
fn step_down_is_a_drop_off_ahead() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, stats) = scene.map(&mut m, "step-down-010", 0.0);
    map_is_valid(&map);
    assert!(stats.drop_off_points > 0, "{stats:?}");
    println!("step-down: {stats:?}");
    // free floor before the edge, drop-off beyond it, including the band hidden behind it
    for x in [2.0f32, 2.5, 2.9] {
        for y in [-0.5f32, 0.0, 0.5] {
            assert_eq!(cell_at(&map, x, y), cell::FREE, "at ({x}, {y})");
        }
    }
    for x in [3.02f32, 3.12, 3.22, 3.5] {
        for y in [-0.5f32, 0.0, 0.5] {
            let row: Vec<u8> = (0..40)
                .map(|k| cell_at(&map, x, 1.0 - 0.05 * k as f32))
                .collect();
            assert_eq!(
                cell_at(&map, x, y),
                cell::DROP_OFF,
                "at ({x}, {y}): {row:?}"
            );
        }
    }
    let r = range_at(&map, 0.0);
    assert!((r - 3.0).abs() < 0.05, "scan straight ahead {r}");
    let pit = m
        .points()
        .iter()
        .filter(|p| p.class == PointClass::DropOff)
        .map(|p| p.height_m)
        .fold(0.0f32, f32::min);
    assert!((pit + 0.10).abs() < 0.01, "pit depth {pit}");
}

#[test]
fn person_moving_into_the_gap_narrows_it() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let mut last = f32::INFINITY;
    for (t_s, expected_m) in [(0.0, 1.0f32), (0.4, 0.90), (1.0, 0.75), (2.0, 0.50)] {
        let (map, _) = scene.map(&mut m, "mover-gap", t_s);
        map_is_valid(&map);
        // the gap between the person's right side and the right box
        let right_edge_y = 0.5 - 0.25 * t_s as f32;
        let centre_y = 0.5 * (right_edge_y - 0.5);
        for g in freespaces(&map) {
            report("  any", g);
        }
        let f = freespace_near(&map, centre_y);
        report(&format!("mover-gap t = {t_s} s"), &f);
        assert!(
            (f.width_m - expected_m).abs() <= WIDTH_TOL_M,
            "t = {t_s}: {f:?}"
        );
        assert!(f.width_m < last + 0.005, "t = {t_s}: not shrinking");
        last = f.width_m;
    }
}

#[test]
fn the_points_carry_base_coordinates_and_sigma() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (_, stats) = scene.map(&mut m, "one-gap-100", 0.0);
    let pts = m.points();
    assert_eq!(pts.len(), stats.points as usize);
    assert_eq!(
        stats.floor_points + stats.obstacle_points + stats.overhead_points + stats.drop_off_points,
        stats.points
    );
    // floor points lie within the floor band (which widens far away with the height
    // error), and sigma_Z = Z^2 sigma_d / (f B)
    let cfg = m.config().clone();
    for p in pts
        .iter()
        .filter(|p| p.class == PointClass::Floor)
        .take(1000)
    {
        let up = ((p.point_in_base.z - 1.0) / p.depth_m).abs();
        let band = cfg
            .floor_band_m
            .max(cfg.floor_band_sigmas * p.sigma_z_m * up);
        assert!(p.height_m.abs() <= band + 1e-4, "{p:?}");
        let expected = p.depth_m * p.depth_m * 0.5 / (493.0 * 0.12);
        assert!((p.sigma_z_m - expected).abs() < 1e-5, "{p:?}");
    }
    assert!(stats.ground_plane.tilt_rad() < 0.002, "{stats:?}");
    assert!(stats.ground_plane.offset_m.abs() < 0.005, "{stats:?}");
}

#[test]
fn urg_csv_of_a_rendered_scan() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let (map, _) = scene.map(&mut m, "one-gap-100", 0.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scan.csv");
    mapping::write_urg_csv(&map, std::fs::File::create(&path).unwrap()).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let finite = text
        .lines()
        .skip(1)
        .filter(|l| !l.ends_with(",inf"))
        .count();
    assert!(finite > 20, "{finite} finite bins");
}

fn map_is_valid(map: &DistanceMap) {
    let mut m = *map;
    m.header = ipc_types::Header::new(0, 1, 1);
    m.validate().unwrap();
}

/// Maps config/scenarios/corridor.toml with the chair on the axis at each of `xs_m` and
/// checks that no freespace lies off the axis (the one real gap is between the boxes, on
/// it), and that the real 1.0 m gap is found at each of `real_gap_at_m`.
fn corridor_has_no_gap_off_the_axis(xs_m: &[f64], real_gap_at_m: &[f64]) {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/corridor.toml");
    let scenario = load_scenario(&path).unwrap();
    let mut scene = Scene::new();
    let mut m = mapper();
    for &x_m in xs_m {
        let pose = ChairPose {
            x_m,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let (map, _) = scene.map_at(&mut m, &scenario, pose, 0.0);
        let found = freespaces(&map);
        for f in found {
            report(&format!("corridor at x {x_m} m"), f);
        }
        assert!(
            found.iter().all(|f| f.centre_y_m.abs() < 0.3),
            "chair at x {x_m} m: {found:?}"
        );
        assert!(
            !real_gap_at_m.contains(&x_m)
                || found.iter().any(|f| (f.width_m - 1.0).abs() <= WIDTH_TOL_M),
            "chair at x {x_m} m: the 1.0 m gap is lost: {found:?}"
        );
    }
}

#[test]
fn no_freespace_where_a_box_meets_the_corridor_wall() {
    // config/scenarios/corridor.toml: boxes against both walls (x 2.5..3.0 m) leave the
    // one 1.0 m gap between them on the axis. Close to them the box hides where it meets
    // the wall behind it, and the wall's first visible point and the box's far corner made
    // a gap (0.56-0.81 m wide, one "open" and passable) whose mouth the box itself hides
    // in the scan
    let xs_m = [1.4, 1.6, 1.7, 1.8];
    corridor_has_no_gap_off_the_axis(&xs_m, &xs_m);
}

/// Two 2 m pillars (0.3 m deep, faces at x 3.0 m) leave a `width_m` gap centred at
/// `centre_y_m`; a bar across the whole corridor 0.15 m behind the faces, its underside
/// at `bar_m` (the estimation harness's rendered gap).
fn low_bar_scenario(width_m: f64, centre_y_m: f64, bar_m: f64) -> capture::scenario::Scenario {
    let (half, face, depth) = (1.3f64, 3.0f64, 0.3f64);
    let (li, ri) = (centre_y_m + 0.5 * width_m, centre_y_m - 0.5 * width_m);
    let text = format!(
        r#"
[scenario]
name = "low-bar"
description = "a narrow gap under a low bar"

[world]
floor_texture_seed = 12

[[world.boxes]]
centre = [{xp}, {lc}]
size_m = [{depth}, {ll}, 2.0]
texture_seed = 13

[[world.boxes]]
centre = [{xp}, {rc}]
size_m = [{depth}, {rl}, 2.0]
texture_seed = 14

[[world.bars]]
from = [{xb}, {half}]
to = [{xb}, {nh}]
height_m = {bar_m}
texture_seed = 15

[[world.walls]]
from = [-2.0, {w}]
to = [12.0, {w}]

[[world.walls]]
from = [-2.0, {nw}]
to = [12.0, {nw}]

[[world.walls]]
from = [12.05, {nw}]
to = [12.05, {w}]
"#,
        xp = face + 0.5 * depth,
        lc = 0.5 * (li + half),
        ll = half - li,
        rc = 0.5 * (ri - half),
        rl = ri + half,
        xb = face + 0.15,
        nh = -half,
        w = half + 0.05,
        nw = -half - 0.05,
    );
    capture::scenario::parse_scenario(&text, "scenes::low_bar_scenario").unwrap()
}

/// Parallel walls `2 half_m` apart and, across them, a table top 0.6 m deep whose underside
/// is at `underside_m`, its front face `face_m` ahead of the start.
fn table_across_scenario(
    half_m: f64,
    face_m: f64,
    underside_m: f64,
) -> capture::scenario::Scenario {
    let text = format!(
        r#"
[scenario]
name = "table-across"
description = "a table top across parallel walls"

[world]
floor_texture_seed = 43

[[world.walls]]
from = [-2.0, {half_m}]
to = [9.0, {half_m}]
texture_seed = 431

[[world.walls]]
from = [-2.0, {nh}]
to = [9.0, {nh}]
texture_seed = 432

[[world.bars]]
from = [{xb}, {top}]
to = [{xb}, {ntop}]
height_m = {underside_m}
thickness_m = 0.6
texture_seed = 433
"#,
        xb = face_m + 0.3,
        nh = -half_m,
        top = half_m - 0.05,
        ntop = 0.05 - half_m,
    );
    capture::scenario::parse_scenario(&text, "scenes::table_across_scenario").unwrap()
}

/// Between parallel walls the gap's mouth is where the walls first come into view, which
/// can lie beyond a table top across the path: its height is still the top's, and the scan
/// is closed no farther than the mouth, at every distance of the approach.
#[test]
fn a_table_top_across_parallel_walls_bounds_the_height_before_the_mouth() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let h = m.config().chair_height_m;
    let mut failures = Vec::new();
    for (half_m, face_m, underside_m) in [(1.25, 3.0, 0.75), (1.6, 2.4, 0.9), (1.45, 2.6, 0.7)] {
        let scenario = table_across_scenario(half_m, face_m, underside_m);
        for k in 0..=12 {
            let x_m = 0.1 * f64::from(k);
            let pose = ChairPose {
                x_m,
                y_m: 0.0,
                yaw_rad: 0.0,
            };
            let (map, _) = scene.map_at(&mut m, &scenario, pose, 0.0);
            let face_base_m = (face_m - x_m) as f32;
            for f in freespaces(&map) {
                // a freespace at or beyond the face is reached only under the top
                if f.centre_x_m >= face_base_m - 0.05 && f.height_m >= h {
                    failures.push(format!(
                        "top at {underside_m} m, face {face_base_m:.2} m ahead: freespace {f:?}"
                    ));
                }
            }
            let r = range_at(&map, 0.0);
            if r > face_base_m + 1.0 {
                failures.push(format!(
                    "top at {underside_m} m, face {face_base_m:.2} m ahead: scan straight ahead open to {r} m"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn a_low_bar_over_a_narrow_gap_is_low_on_the_approach() {
    let mut scene = Scene::new();
    let mut m = mapper();
    let h = m.config().chair_height_m;
    let mut failures = Vec::new();
    for (width_m, centre_y_m, bar_m) in [
        (0.85, 0.0, 1.25),
        (0.905, 0.07, 1.23),
        (0.95, -0.05, 1.25),
        (0.90, 0.0, 1.30),
        (1.0, 0.0, 1.25),
    ] {
        let scenario = low_bar_scenario(width_m, centre_y_m, bar_m);
        for k in 0..=6 {
            let dist_m = 3.0 - 0.25 * f64::from(k);
            let pose = ChairPose {
                x_m: 3.0 - dist_m,
                y_m: 0.0,
                yaw_rad: 0.0,
            };
            let (map, _) = scene.map_at(&mut m, &scenario, pose, 0.0);
            let gap: Vec<&Freespace> = freespaces(&map)
                .iter()
                .filter(|f| (f.centre_y_m - centre_y_m as f32).abs() < 0.3)
                .collect();
            for f in &gap {
                report(&format!("gap {width_m} bar {bar_m} at {dist_m} m"), f);
            }
            if gap.iter().any(|f| f.height_m >= h) {
                failures.push(format!(
                    "gap {width_m} m at y {centre_y_m} under a bar at {bar_m} m, {dist_m} m away: {gap:?}"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn no_freespace_where_the_view_cuts_a_box_or_the_corridor_wall() {
    // config/scenarios/corridor.toml again. At x 1.5 m the edge of the view cuts the box
    // top, and that cut and the wall made a 0.48 m gap on either side; at x 1.9-2.0 m the
    // box's back corner and the wall's first point at the edge of the view made an "open"
    // gap of 0.86-0.92 m (the wall between them is out of view). Neither is a way through;
    // the real gap between the boxes is still found where its faces are in view
    corridor_has_no_gap_off_the_axis(&[1.5, 1.9, 1.95, 2.0], &[1.5]);
}
