//! The fused local map's update and the planner's step, per frame (target: the two under
//! 5 ms on one core). The scene: a corridor 2 m wide with a door 0.9 m wide in a wall 3 m
//! ahead, seen as the mapping's grid (floor from 1.7 m in a 66-degree view, the walls as
//! obstacle cells), from a chair 2 m into a map built over the frames before.

// A bench that cannot set up its scene should stop loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use estimation::estimator::{footprint_of, planner_config_of};
use estimation::eval::open_map;
use estimation::local_map::LocalMap;
use estimation::planner::{Motions, Planner};
use estimation::EstimationConfig;
use ipc_types::{cell, DistanceMap, GRID_COLS, GRID_ROWS, POLAR_BINS};

/// The frame seen from `pose`: world walls at y = +-1, a wall at x = 5 with a door at
/// |y| < 0.45.
fn frame_at(pose: (f64, f64, f64)) -> DistanceMap {
    let mut m = open_map();
    m.grid_cell_m = 0.05;
    m.grid_origin_x_m = 0.0;
    m.grid_origin_y_m = 2.0;
    let half_fov = 33.0f32.to_radians();
    let (s, c) = pose.2.sin_cos();
    for r in 0..GRID_ROWS {
        for k in 0..GRID_COLS {
            let x = (r as f32 + 0.5) * 0.05;
            let y = 2.0 - (k as f32 + 0.5) * 0.05;
            let (xd, yd) = (f64::from(x), f64::from(y));
            let (wx, wy) = (pose.0 + c * xd - s * yd, pose.1 + s * xd + c * yd);
            let wall =
                wy.abs() >= 1.0 && wy.abs() < 1.1 || (5.0..5.15).contains(&wx) && wy.abs() >= 0.45;
            m.grid[r * GRID_COLS + k] = if y.atan2(x).abs() >= half_fov || x.hypot(y) < 1.7 {
                cell::OUT_OF_VIEW
            } else if wall {
                cell::OBSTACLE
            } else if wy.abs() > 1.1 || wx > 5.15 {
                cell::UNKNOWN
            } else {
                cell::FREE
            };
        }
    }
    for b in 0..POLAR_BINS {
        let a = m.polar_start_rad + (b as f32 + 0.5) * m.polar_bin_rad;
        if a.abs() < half_fov {
            m.polar_view_m[b] = 1.7;
            m.polar_floor_m[b] = 3.0;
        }
    }
    m
}

fn bench(c: &mut Criterion) {
    let cfg = EstimationConfig::default();
    let fp = footprint_of(&cfg);
    let mut map = LocalMap::new();
    for i in 0..30 {
        let pose = (f64::from(i) * 2.0 / 30.0, 0.0, 0.0);
        map.update(&frame_at(pose), pose, &fp);
    }
    let pose = (2.0, 0.0, 0.0);
    let frame = frame_at(pose);
    c.bench_function("local map update (one distance map)", |b| {
        let mut m = map.clone();
        b.iter(|| m.update(black_box(&frame), pose, &fp));
    });
    let mut planner = Planner::new(planner_config_of(&cfg));
    c.bench_function("planner distances (two chamfer transforms)", |b| {
        b.iter(|| planner.prepare_distances(black_box(&map)));
    });
    c.bench_function("planner wavefront (cost to go)", |b| {
        b.iter(|| planner.prepare_wavefront(pose, black_box((6.5, 0.0))));
    });
    c.bench_function("planner rollouts (forward + recovery plans)", |b| {
        b.iter(|| {
            let f = planner.best(pose, 0.4, 0.0, 0.0, Motions::Forward);
            let l = planner.best(pose, 0.4, 0.0, 0.0, Motions::TurnLeft);
            let r = planner.best(pose, 0.4, 0.0, 0.0, Motions::TurnRight);
            let v = planner.best(pose, 0.4, 0.0, 0.0, Motions::Reverse);
            black_box((f, l, r, v))
        });
    });
    c.bench_function(
        "planner step (distances, wavefront, forward + recovery plans)",
        |b| {
            b.iter(|| {
                planner.prepare(black_box(&map), pose, (6.5, 0.0));
                let f = planner.best(pose, 0.4, 0.0, 0.0, Motions::Forward);
                let l = planner.best(pose, 0.4, 0.0, 0.0, Motions::TurnLeft);
                let r = planner.best(pose, 0.4, 0.0, 0.0, Motions::TurnRight);
                let v = planner.best(pose, 0.4, 0.0, 0.0, Motions::Reverse);
                black_box((f, l, r, v))
            });
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
