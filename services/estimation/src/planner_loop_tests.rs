//! Closed-loop tests of the estimator with `steering = "planner"`: synthetic distance maps
//! drawn from a world of axis-aligned boxes (floor seen from 1.7 m in a 66-degree view,
//! what a box hides unknown), a unicycle with the actuator's ramps, and the exact
//! rectangle's clearance to the boxes.

use ipc_types::{
    cell, DistanceMap, DriveMode, DriveReason, HeadCommand, HeadQuality, HeadWindow, Header,
    GRID_COLS, GRID_ROWS, POLAR_BINS,
};

use crate::config::{EstimationConfig, Steering};
use crate::estimator::{Estimator, Goal};
use crate::eval::{chair_at, open_map};

type Box2 = (f64, f64, f64, f64);

fn inside(boxes: &[Box2], x: f64, y: f64) -> bool {
    boxes
        .iter()
        .any(|&(x0, y0, x1, y1)| x >= x0 && x < x1 && y >= y0 && y < y1)
}

/// The distance map seen from `pose` among `boxes`.
fn frame(pose: (f64, f64, f64), boxes: &[Box2], seq: u64, stamp_ns: u64) -> DistanceMap {
    let mut m = open_map();
    m.header = Header::new(seq, stamp_ns, stamp_ns);
    m.grid_cell_m = 0.05;
    m.grid_origin_x_m = 0.0;
    m.grid_origin_y_m = 2.0;
    let half_fov = 33f64.to_radians();
    let (s, c) = pose.2.sin_cos();
    let world = |x: f64, y: f64| (pose.0 + c * x - s * y, pose.1 + s * x + c * y);
    // the camera, 0.3 m ahead of the base: is the floor at (x, y) in base hidden by a box?
    let hidden = |x: f64, y: f64| {
        let n = ((x - 0.3).hypot(y) / 0.04) as usize;
        (1..n).any(|i| {
            let t = i as f64 / n as f64;
            let (wx, wy) = world(0.3 + (x - 0.3) * t, y * t);
            inside(boxes, wx, wy)
        })
    };
    for r in 0..GRID_ROWS {
        for k in 0..GRID_COLS {
            let x = (f64::from(r as u32) + 0.5) * 0.05;
            let y = 2.0 - (f64::from(k as u32) + 0.5) * 0.05;
            let (wx, wy) = world(x, y);
            let in_fov = y.atan2(x - 0.3).abs() < half_fov;
            // (the boxes are tall: the camera sees them in the floor's blind zone too)
            m.grid[r * GRID_COLS + k] = if !in_fov {
                cell::OUT_OF_VIEW
            } else if inside(boxes, wx, wy) {
                if hidden(x, y) {
                    cell::UNKNOWN
                } else {
                    cell::OBSTACLE
                }
            } else if x.hypot(y) < 1.7 {
                cell::OUT_OF_VIEW
            } else if hidden(x, y) {
                cell::UNKNOWN
            } else {
                cell::FREE
            };
        }
    }
    for b in 0..POLAR_BINS {
        let a = f64::from(crate::path::bin_angle_rad(&m, b));
        if a.abs() >= half_fov {
            continue;
        }
        m.polar_view_m[b] = 1.7;
        m.polar_floor_m[b] = 4.0;
        let (sa, ca) = a.sin_cos();
        for i in 1..240 {
            let d = f64::from(i) * 0.025;
            let (wx, wy) = world(d * ca, d * sa);
            if inside(boxes, wx, wy) {
                m.polar_range_m[b] = d as f32;
                break;
            }
        }
    }
    m
}

/// The smallest distance of the chair's rectangle at `pose` to the boxes.
fn clearance(pose: (f64, f64, f64), boxes: &[Box2]) -> f64 {
    crate::planner::tests::exact_clearance(pose, boxes)
}

struct Run {
    poses: Vec<(f64, f64, f64)>,
    reasons: Vec<(DriveReason, f32, f32)>,
}

/// Drives the planner for `seconds` at 15 Hz toward `goal` among `boxes`.
fn drive(boxes: &[Box2], goal: (f64, f64), seconds: f64) -> Run {
    let cfg = EstimationConfig {
        steering: Steering::Planner,
        ..EstimationConfig::default()
    };
    let mut est = Estimator::new(cfg).expect("the default configuration is valid");
    est.set_goal(Goal::PointInWorld {
        x_m: goal.0,
        y_m: goal.1,
    });
    let (mut pose, mut v, mut w) = ((0.0f64, 0.0f64, 0.0f64), 0.0f32, 0.0f32);
    let dt = 1.0 / 15.0;
    let mut run = Run {
        poses: vec![pose],
        reasons: Vec::new(),
    };
    for k in 1..=(seconds / dt) as u64 {
        let now = k * 66_666_667;
        let map = frame(pose, boxes, k, now - 20_000_000);
        let mut chair = chair_at(pose.0, pose.1, pose.2, now - 1_000_000);
        chair.applied_speed_mps = v;
        chair.applied_yaw_rate_radps = w;
        let head = HeadCommand {
            header: Header::new(k, now - 1_000_000, 0),
            window: HeadWindow::Neutral as u32,
            quality: HeadQuality::Good as u32,
            raw_voltage_v: [2.5, 2.5],
            ..HeadCommand::default()
        };
        let out = est
            .step(&map, &chair, Some(&head), now)
            .expect("the synthetic inputs are valid");
        let (cv, cw) = if out.mode == DriveMode::Stop {
            (0.0, 0.0)
        } else {
            (out.speed_mps, out.yaw_rate_radps)
        };
        run.reasons
            .push((out.reason, out.speed_mps, out.yaw_rate_radps));
        let (dv, dw) = (0.8 * dt as f32, 2.0 * dt as f32);
        v += (cv - v).clamp(-dv, dv);
        w += (cw - w).clamp(-dw, dw);
        let mid = pose.2 + 0.5 * f64::from(w) * dt;
        pose = (
            pose.0 + f64::from(v) * dt * mid.cos(),
            pose.1 + f64::from(v) * dt * mid.sin(),
            pose.2 + f64::from(w) * dt,
        );
        run.poses.push(pose);
    }
    run
}

/// The longest run of frames standing still in the autonomous mode with no named reason
/// (`freespace`: the plan asked to drive), seconds.
fn longest_silent_standstill_s(run: &Run) -> f64 {
    let (mut longest, mut current) = (0usize, 0usize);
    for &(reason, v, w) in &run.reasons {
        if reason == DriveReason::Freespace && v.abs() < 0.02 && w.abs() < 0.05 {
            current += 1;
            longest = longest.max(current);
        } else {
            current = 0;
        }
    }
    longest as f64 / 15.0
}

/// Side walls of a 2.4 m wide room from x = -1 to 8.
fn room() -> Vec<Box2> {
    vec![(-1.0, 1.2, 8.0, 1.3), (-1.0, -1.3, 8.0, -1.2)]
}

#[test]
fn the_planner_passes_a_door_off_the_line() {
    // a wall 3 m ahead with a 1.0 m door centred 0.4 m to the left
    let mut boxes = room();
    boxes.push((3.0, -1.2, 3.15, -0.1));
    boxes.push((3.0, 0.9, 3.15, 1.2));
    let run = drive(&boxes, (6.0, 0.4), 40.0);
    let min = run
        .poses
        .iter()
        .map(|&p| clearance(p, &boxes))
        .fold(f64::MAX, f64::min);
    let end = run.poses[run.poses.len() - 1];
    assert!(min >= 0.03, "clearance {min:.3} m");
    assert!(end.0 > 4.5, "not through the door: {end:?}");
    assert!(longest_silent_standstill_s(&run) <= 3.0);
}

#[test]
fn the_planner_hands_over_in_a_dead_end_and_never_stands_silent() {
    // the room closed by a wall 3.5 m ahead
    let mut boxes = room();
    boxes.push((3.5, -1.2, 3.65, 1.2));
    let run = drive(&boxes, (6.0, 0.0), 40.0);
    let min = run
        .poses
        .iter()
        .map(|&p| clearance(p, &boxes))
        .fold(f64::MAX, f64::min);
    assert!(min >= 0.03, "clearance {min:.3} m");
    assert!(
        run.reasons
            .iter()
            .any(|&(r, _, _)| r == DriveReason::NoWayFound),
        "never handed over: {:?}",
        run.reasons.last()
    );
    assert!(longest_silent_standstill_s(&run) <= 3.0);
}
