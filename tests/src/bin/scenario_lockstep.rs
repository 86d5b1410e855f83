//! `scenario-lockstep`: one scenario's closed loop in one process, in simulated time: each
//! frame the sim renders the pair from the chair's pose, the matcher (or, with `--truth`,
//! the renderer's ground-truth disparity) and the mapper build the distance map, the head
//! script goes through the head processor, the estimator decides, and a unicycle with the
//! actuator's ramps moves the chair for one frame period. The same libraries as the
//! services, without processes, IPC or a clock: a loaded machine makes it slower, not
//! different, which is what judging the decisions needs. The real closed loop is
//! `freespace run --scenario NAME` (tests/tests/scenarios.rs).
//!
//! Prints a line every half second (pose, decision) and a summary with the smallest
//! footprint clearance to anything the chair could touch (2D, obstacles lower than the
//! chair's 1.35 m and every drop-off).

use std::path::PathBuf;

use anyhow::Context as _;
use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::{load_scenario, OrientedBox};
use clap::Parser;
use estimation::{EstimationConfig, Estimator, Goal};
use ipc_types::{ChairState, DistanceMap, Header};
use mapping::{DisparityView, Mapper, MappingConfig};
use stereo::matcher::{MatcherConfig, StereoMatcher};
use user_input::{HeadCalibration, HeadProcessor, HeadScript, HeadSimulator, QualityConfig};

#[derive(Debug, Parser)]
#[command(about = "Run one scenario's closed loop frame by frame in simulated time")]
struct Cli {
    /// The scenario file.
    #[arg(long)]
    scenario: PathBuf,
    /// Simulated seconds.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Frames per second.
    #[arg(long, default_value_t = 15.0)]
    fps: f64,
    /// Map the renderer's ground-truth disparity instead of the matcher's.
    #[arg(long)]
    truth: bool,
    /// Print the scan points nearer than 1.5 m whenever the chair stops for an obstacle.
    #[arg(long)]
    debug: bool,
}

const FRONT_M: f64 = 0.85;
const REAR_M: f64 = 0.25;
const HALF_WIDTH_M: f64 = 0.32;
const CHAIR_HEIGHT_M: f64 = 1.35;

fn corners(centre: [f64; 2], yaw: f64, fwd: f64, back: f64, half: f64) -> [[f64; 2]; 4] {
    let (s, c) = yaw.sin_cos();
    let p = |a: f64, b: f64| [centre[0] + c * a - s * b, centre[1] + s * a + c * b];
    [p(fwd, half), p(fwd, -half), p(-back, -half), p(-back, half)]
}

fn seg_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

fn inside(p: [f64; 2], poly: &[[f64; 2]; 4]) -> bool {
    let mut sign = 0.0f64;
    for i in 0..4 {
        let (a, b) = (poly[i], poly[(i + 1) % 4]);
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        if sign == 0.0 {
            sign = cross.signum();
        } else if cross.signum() != sign && cross != 0.0 {
            return false;
        }
    }
    true
}

/// Distance between two convex quadrilaterals, 0 when they overlap.
fn poly_dist(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    if a.iter().any(|p| inside(*p, b)) || b.iter().any(|p| inside(*p, a)) {
        return 0.0;
    }
    let mut d = f64::INFINITY;
    for (p, q) in [(a, b), (b, a)] {
        for pt in p {
            for i in 0..4 {
                d = d.min(seg_dist(*pt, q[i], q[(i + 1) % 4]));
            }
        }
    }
    d
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let scenario = load_scenario(&cli.scenario)?;
    let head = HeadScript::from_scenario_file(&cli.scenario)?.unwrap_or_default();
    let cal = HeadCalibration::default();
    let mut head_sim = HeadSimulator::new(head, cal.sensor_model());
    let mut head_proc = HeadProcessor::new(&cal, QualityConfig::default());
    let camera = CameraModel::default();
    let (w, h) = (camera.width_px, camera.height_px);
    let n = camera.pixel_count();
    let renderer = Renderer::new(camera, CameraMount::default())?;
    let geometry = renderer.camera().stereo_geometry();
    let mut matcher = StereoMatcher::new(MatcherConfig::default(), w, h)?;
    let mut mapper = Mapper::new(MappingConfig::default(), w, h)?;
    let mut est = Estimator::new(EstimationConfig::default())?;
    if let Some(g) = scenario.goal {
        est.set_goal(Goal::PointInWorld {
            x_m: g.x_m,
            y_m: g.y_m,
        });
    }
    let (mut left, mut right, mut q4) = (vec![0u8; n * 3], vec![0u8; n * 3], vec![0u16; n]);
    let (mut disp, mut depth) = (vec![0f32; n], vec![0f32; n]);
    let mut pose = (
        scenario.start.x_m,
        scenario.start.y_m,
        scenario.start.yaw_rad,
    );
    let (mut v, mut wz) = (0.0f64, 0.0f64);
    let dt = 1.0 / cli.fps;
    let frames = (cli.seconds * cli.fps).ceil() as u64;
    let mut min_clear = (f64::INFINITY, 0.0, String::new());
    let mut reached = None;
    let mut last_print = -1.0;
    let base_ns = 1_000_000_000u64;
    let head_step_s = 0.02;
    let mut head_t = 0.0;
    for k in 0..frames {
        let t = k as f64 * dt;
        let cp = ChairPose {
            x_m: pose.0,
            y_m: pose.1,
            yaw_rad: pose.2,
        };
        if cli.truth {
            renderer.ground_truth_into(&scenario, cp, t, &mut disp, &mut depth)?;
            for (q, d) in q4.iter_mut().zip(&disp) {
                *q = if d.is_finite() && *d >= 0.0 && *d < 4000.0 {
                    (d * 16.0).round() as u16
                } else {
                    0xFFFF
                };
            }
        } else {
            renderer.render_into(&scenario, cp, t, &mut left, &mut right)?;
            matcher.compute_u16_into(&left, &right, &mut q4)?;
        }
        let mut map = DistanceMap::default();
        mapper
            .process_into(DisparityView::q4(&q4, w, h, geometry), &mut map)
            .context("mapping")?;
        let src = base_ns + (t * 1e9) as u64;
        let now = src + 40_000_000;
        map.header = Header::new(k, now - 1_000_000, src);
        while head_t <= t + 0.04 {
            let stamp = base_ns + (head_t * 1e9) as u64;
            // a dropout sends nothing; a rejected reading is the processor's to count
            if let Some(volts) = head_sim.sample(head_t) {
                let _ = head_proc.push(stamp, volts);
            }
            head_t += head_step_s;
        }
        let head_msg = user_input::service::to_message(&head_proc.output(now), k, now);
        let chair = ChairState {
            header: Header::new(k, now - 2_000_000, 0),
            x_m: pose.0,
            y_m: pose.1,
            yaw_rad: pose.2,
            ..ChairState::default()
        };
        let out = est.step(&map, &chair, Some(&head_msg), now)?;
        if cli.debug {
            let c = map.grid_cell_m;
            for r in 0..ipc_types::GRID_ROWS {
                for k in 0..ipc_types::GRID_COLS {
                    if map.grid[r * ipc_types::GRID_COLS + k] == ipc_types::cell::DROP_OFF {
                        let x = map.grid_origin_x_m + (r as f32 + 0.5) * c;
                        let y = map.grid_origin_y_m - (k as f32 + 0.5) * c;
                        println!("  t {t:.1} drop-off cell at base ({x:.2}, {y:+.2})");
                    }
                }
            }
        }
        if cli.debug
            && (matches!(out.reason, ipc_types::DriveReason::ObstacleTooClose)
                || out.speed_mps < 0.05)
        {
            for (i, &r) in map.polar_range_m.iter().enumerate() {
                if r.is_finite() && r < 2.5 {
                    let a = map.polar_start_rad + (i as f32 + 0.5) * map.polar_bin_rad;
                    println!(
                        "  t {t:.1} scan bin {i} angle {:+.1} deg range {r:.2}",
                        a.to_degrees()
                    );
                }
            }
        }
        // the actuator's ramps, one frame
        let (tv, tw) = (f64::from(out.speed_mps), f64::from(out.yaw_rate_radps));
        let dv = if tv > v { 0.8 * dt } else { 1.2 * dt };
        v += (tv - v).clamp(-dv, dv);
        wz += (tw - wz).clamp(-2.0 * dt, 2.0 * dt);
        pose.2 += wz * dt;
        pose.0 += v * dt * pose.2.cos();
        pose.1 += v * dt * pose.2.sin();
        // clearance
        let fp = corners([pose.0, pose.1], pose.2, FRONT_M, REAR_M, HALF_WIDTH_M);
        let mut check = |b: OrientedBox| {
            if b.z_bottom_m >= CHAIR_HEIGHT_M {
                return;
            }
            let poly = corners(
                b.centre_xy_m,
                b.yaw_rad,
                b.half_size_m[0],
                b.half_size_m[0],
                b.half_size_m[1],
            );
            let d = poly_dist(&fp, &poly);
            if d < min_clear.0 {
                min_clear = (d, t, format!("{:?} at {:?}", b.kind, b.centre_xy_m));
            }
        };
        scenario.for_each_obstacle_at(t, &mut check);
        for dr in &scenario.world.drops {
            let b = OrientedBox {
                centre_xy_m: [0.5 * (dr.min[0] + dr.max[0]), 0.5 * (dr.min[1] + dr.max[1])],
                yaw_rad: 0.0,
                half_size_m: [
                    0.5 * (dr.max[0] - dr.min[0]),
                    0.5 * (dr.max[1] - dr.min[1]),
                    0.0,
                ],
                z_bottom_m: 0.0,
                texture_seed: 0,
                kind: capture::scenario::ObstacleKind::Box,
                index: 0,
            };
            let poly = corners(
                b.centre_xy_m,
                0.0,
                b.half_size_m[0],
                b.half_size_m[0],
                b.half_size_m[1],
            );
            let d = poly_dist(&fp, &poly);
            if d < min_clear.0 {
                min_clear = (d, t, "drop".to_owned());
            }
        }
        if let Some(g) = scenario.goal {
            if reached.is_none() && (pose.0 - g.x_m).hypot(pose.1 - g.y_m) <= g.radius_m {
                reached = Some(t);
            }
        }
        if t - last_print >= 0.5 {
            last_print = t;
            println!(
                "{t:5.1} x {:+.2} y {:+.2} yaw {:+6.1} v {v:+.2} | mode {:?} {:?} cmd {:+.2} {:+.2} p_user {:.2} p_pass {:.2} theta {:+.1} d_f {:.2} (path {:.2} safe {:.2}) W_d {:.2}{} tracks {} chosen {}",
                pose.0,
                pose.1,
                pose.2.to_degrees(),
                out.mode,
                out.reason,
                out.speed_mps,
                out.yaw_rate_radps,
                out.p_user,
                out.p_pass,
                out.steering_rad.to_degrees(),
                out.free_distance_m,
                out.path.free_distance_m,
                out.path.safe_free_distance_m,
                out.dynamic.width_mean_m,
                if out.dynamic.passing { " passing" } else { "" },
                out.live_tracks,
                out.chosen.map_or("-".to_owned(), |e| format!(
                    "#{} ({:.2},{:+.2}) w {:.2} h {:.2} p {:.2}",
                    e.id, e.centre_x_m, e.centre_y_m, e.width_mean_m, e.height_mean_m, e.p_pass
                )),
            );
        }
    }
    println!(
        "summary: goal reached {} | min clearance {:.3} m at {:.1} s ({}) | final pose ({:.2}, {:.2}, {:.1} deg)",
        reached.map_or("no".to_owned(), |t| format!("at {t:.1} s")),
        min_clear.0,
        min_clear.1,
        min_clear.2,
        pose.0,
        pose.1,
        pose.2.to_degrees()
    );
    Ok(())
}
