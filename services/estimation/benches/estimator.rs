//! One `Estimator::step` on a typical distance map: a wall with three gaps (3 freespaces in
//! the message) and 4 live tracks (one track from an earlier frame still alive), a polar
//! scan with the wall in it, and a head command (target < 1 ms per frame).

// A bench that cannot set up its scene should stop loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use estimation::eval::{chair_at, open_map};
use estimation::{EstimationConfig, Estimator};
use ipc_types::{Freespace, HeadCommand, HeadQuality, HeadWindow, Header, POLAR_BINS};

fn gap(x: f32, y: f32, width: f32, height: f32) -> Freespace {
    Freespace {
        width_m: width,
        height_m: height,
        centre_x_m: x,
        centre_y_m: y,
        heading_rad: y.atan2(x),
        distance_m: x.hypot(y),
        width_sigma_m: 0.03,
        height_sigma_m: 0.02,
    }
}

fn bench(c: &mut Criterion) {
    let mut map = open_map();
    // a wall 2.5 m ahead with three gaps
    for i in 0..POLAR_BINS {
        let a = map.polar_start_rad + (i as f32 + 0.5) * map.polar_bin_rad;
        if a.abs() < 0.6 {
            let y = 2.5 * a.tan();
            let in_gap = (y + 1.0).abs() < 0.45 || y.abs() < 0.42 || (y - 1.0).abs() < 0.35;
            if !in_gap {
                map.polar_range_m[i] = 2.5 / a.cos();
            }
        }
    }
    map.freespace_count = 3;
    map.freespaces[0] = gap(2.5, 0.0, 0.84, f32::MAX);
    map.freespaces[1] = gap(2.5, -1.0, 0.90, 1.90);
    map.freespaces[2] = gap(2.5, 1.0, 0.70, f32::MAX);
    // the fourth track is seen every 500th frame and stays live (missed) in between
    let cfg = EstimationConfig {
        max_missed_frames: 1000,
        ..EstimationConfig::default()
    };
    let mut est = Estimator::new(cfg).unwrap();
    let mut four = map;
    four.freespace_count = 4;
    four.freespaces[3] = gap(1.5, 1.8, 1.2, f32::MAX);
    let head = HeadCommand {
        window: HeadWindow::Neutral as u32,
        quality: HeadQuality::Good as u32,
        raw_voltage_v: [2.5, 2.5],
        ..HeadCommand::default()
    };
    let period_ns = 66_666_667u64;
    let mut seq = 0u64;
    let mut step = move |est: &mut Estimator| {
        seq += 1;
        let src = 1_000_000_000 + seq * period_ns;
        let mut m = if seq % 500 == 1 { four } else { map };
        m.header = Header::new(seq, src + 30_000_000, src);
        let mut h = head;
        h.header = Header::new(seq, src + 25_000_000, 0);
        let chair = chair_at(0.0, 0.0, 0.0, src + 30_000_000);
        est.step(black_box(&m), &chair, Some(&h), src + 31_000_000)
            .unwrap()
    };
    let first = step(&mut est);
    assert_eq!(first.live_tracks, 4);
    c.bench_function("estimator_step_3_freespaces_4_tracks", |b| {
        b.iter(|| black_box(step(&mut est)))
    });
    assert_eq!(est.tracks().live_count(), 4);
}

criterion_group!(benches, bench);
criterion_main!(benches);
