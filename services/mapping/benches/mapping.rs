//! Mapping time per 640x480 frame on one core (target <= 3 ms), on the rendered
//! ground-truth disparity of the test scenes, Q4-encoded as on the wire. `points=off` is
//! the mapping service's own setting ([`Mapper::set_keep_points`]); `points=on` also
//! writes every point for pictures, as the snapshot does.

// A test or bench that cannot set up its scene should stop loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::PathBuf;

use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::load_scenario;
use criterion::{criterion_group, criterion_main, Criterion};
use ipc_types::{DistanceMap, StereoGeometry};
use mapping::{DisparityView, Mapper, MappingConfig};

fn q4_frame(name: &str) -> Vec<u16> {
    let camera = CameraModel::default();
    let renderer = Renderer::new(camera, CameraMount::default()).expect("renderer");
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenes")
        .join(format!("{name}.toml"));
    let scenario = load_scenario(&path).expect("scenario");
    let n = camera.pixel_count();
    let (mut disp, mut depth) = (vec![0.0f32; n], vec![0.0f32; n]);
    renderer
        .ground_truth_into(&scenario, ChairPose::default(), 0.0, &mut disp, &mut depth)
        .expect("ground truth");
    disp.iter()
        .map(|&d| {
            if d.is_finite() && d >= 0.0 {
                (d * 16.0).round().min(65534.0) as u16
            } else {
                u16::MAX
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let geometry = StereoGeometry {
        fx_px: 493.0,
        fy_px: 493.0,
        cx_px: 320.0,
        cy_px: 240.0,
        baseline_m: 0.12,
        reserved: 0,
    };
    let mut group = c.benchmark_group("mapping_640x480");
    for (name, fit, keep_points) in [
        ("bar-120", true, false),
        ("bar-120", true, true),
        ("two-gaps-110-070", true, false),
        ("two-gaps-110-070", false, false),
    ] {
        let q4 = q4_frame(name);
        let cfg = MappingConfig {
            ground_plane_fit: fit,
            ..MappingConfig::default()
        };
        let mut mapper = Mapper::new(cfg, 640, 480).expect("mapper");
        mapper.set_keep_points(keep_points);
        let mut out = Box::new(DistanceMap::default());
        let points = if keep_points { "on" } else { "off" };
        let label = format!("{name}/fit={fit}/points={points}");
        group.bench_function(label, |b| {
            b.iter(|| {
                let view = DisparityView::q4(black_box(&q4), 640, 480, geometry);
                black_box(mapper.process_into(view, &mut out).expect("mapped"))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
