//! Renderer benchmarks: one 640x480 stereo pair, and the left camera's ground truth, of the
//! default corridor scenario from the default camera mount, with the mover in view; and the
//! texture pass: the plain reference (`albedo`), the per-pixel cached lookup
//! (`albedo_cached`) and the batch pass to bytes (`shade_rgb`, portable and vector), on one
//! row of floor pixels at 3 mm and one at 3 cm footprints.
//!
//! Side by side in one run: the pair with the portable texture pass and with the product's
//! (the textured look, as before looks existed); the pair in the `realistic`, `plain` and
//! `dim` looks through the frame API of a moving chair (0.6 m/s, 0.3 rad/s: noise, gain,
//! vignetting and motion blur, as the capture service renders); and the camera-effects pass
//! alone (`finish_frame`: the blur and the noise of a realistic frame, and the noise alone
//! of a standing chair).
//!
//! Run: `cargo bench -p capture --bench render`.

use std::hint::black_box;
use std::path::Path;

use capture::look::LookSpec;
use capture::render::{CameraModel, CameraMount, ChairPose, FrameInput, RenderScratch, Renderer};
use capture::scenario::{load_scenario, Scenario};
use capture::texture::{shade_rgb_with, Lookup, NoiseCache, ShadeIsa, SurfaceTexture};
use criterion::{criterion_group, criterion_main, Criterion};

/// Scenario time at which the corridor's person is crossing in front of the chair.
const T_S: f64 = 8.0;

fn setup() -> Option<(Renderer, Scenario)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/corridor.toml");
    let scenario = match load_scenario(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cannot load the benchmark scenario: {e}");
            return None;
        }
    };
    match Renderer::new(CameraModel::default(), CameraMount::default()) {
        Ok(r) => Some((r, scenario)),
        Err(e) => {
            eprintln!("cannot build the renderer: {e}");
            None
        }
    }
}

fn bench_render(c: &mut Criterion) {
    let Some((renderer, scenario)) = setup() else {
        return;
    };
    let pose = ChairPose {
        x_m: 0.5,
        y_m: 0.05,
        yaw_rad: 0.05,
    };
    let n = renderer.camera().rgb_len();
    let mut left = vec![0u8; n];
    let mut right = vec![0u8; n];
    // the product's texture pass (the best this CPU runs) and the portable one it replaced,
    // side by side in one run; both render the same bytes
    let best = ShadeIsa::detect();
    let mut group = c.benchmark_group("render_pair_640x480");
    for (name, isa) in [
        ("portable texture pass", ShadeIsa::Portable),
        ("product", best),
    ] {
        let r = renderer.clone().with_shade_isa(isa);
        group.bench_function(format!("{name} ({isa:?})"), |b| {
            b.iter(|| {
                let ok = r.render_into(&scenario, black_box(pose), T_S, &mut left, &mut right);
                black_box(ok.is_ok());
            })
        });
    }
    // the looks, through the frame API of a moving chair (the capture service's path)
    let frame = FrameInput {
        pose,
        t_s: T_S,
        speed_mps: 0.6,
        yaw_rate_radps: 0.3,
    };
    let mut scratch = RenderScratch::new(renderer.camera());
    let looked = |preset: &str| {
        let mut s = scenario.clone();
        s.look_spec = LookSpec {
            preset: Some(preset.into()),
            ..LookSpec::default()
        };
        s
    };
    for preset in ["textured", "realistic", "plain", "dim"] {
        let s = looked(preset);
        group.bench_function(format!("{preset} look, moving ({best:?})"), |b| {
            b.iter(|| {
                let ok = renderer.render_frame_into(
                    &s,
                    black_box(&frame),
                    &mut left,
                    &mut right,
                    &mut scratch,
                );
                black_box(ok.is_ok());
            })
        });
    }
    group.finish();
    // the camera-effects pass alone, on a rendered realistic pair (it works in place, so
    // each iteration blurs and noises the last one's output: the same work)
    let realistic = looked("realistic");
    let mut group = c.benchmark_group("camera_effects_pair_640x480");
    if renderer
        .render_rows_into_scratch(
            &realistic,
            &frame,
            0..480,
            &mut left,
            &mut right,
            &mut scratch,
        )
        .is_ok()
    {
        for (name, f) in [
            ("blur and noise (realistic, moving)", frame),
            (
                "noise only (realistic, standing)",
                FrameInput::standing(pose, T_S),
            ),
        ] {
            group.bench_function(name, |b| {
                b.iter(|| {
                    let ok = renderer.finish_frame(
                        &realistic,
                        black_box(&f),
                        &mut left,
                        &mut right,
                        &mut scratch,
                    );
                    black_box(ok.is_ok());
                })
            });
        }
    }
    group.finish();
    let n = renderer.camera().pixel_count();
    let mut disparity = vec![0f32; n];
    let mut depth = vec![0f32; n];
    c.bench_function("ground_truth_640x480", |b| {
        b.iter(|| {
            let r = renderer.ground_truth_into(
                &scenario,
                black_box(pose),
                T_S,
                &mut disparity,
                &mut depth,
            );
            black_box(r.is_ok());
        })
    });
}

fn bench_texture(c: &mut Criterion) {
    let tex = SurfaceTexture::new(1);
    // a row across the floor 1.5 m ahead: 640 pixels of 3 mm, and one 6 m ahead of 3 cm
    let rows: Vec<(f64, f64, f64)> = (0..640)
        .map(|u| (1.5, -0.96 + f64::from(u) * 0.003, 0.003))
        .chain((0..640).map(|u| (6.0, -9.6 + f64::from(u) * 0.03, 0.03)))
        .collect();
    let mut group = c.benchmark_group("texture_1280px");
    group.bench_function("albedo (reference)", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for &(x, y, fp) in &rows {
                sum += tex.albedo(black_box(x), y, fp)[0];
            }
            black_box(sum)
        })
    });
    group.bench_function("albedo_cached (portable pass, per pixel)", |b| {
        b.iter(|| {
            let mut cache = NoiseCache::new();
            let mut sum = 0.0;
            for &(x, y, fp) in &rows {
                sum += tex.albedo_cached(black_box(x), y, fp, 1.0, &mut cache)[0];
            }
            black_box(sum)
        })
    });
    let lookups: Vec<Lookup<'_>> = rows
        .iter()
        .map(|&(x, y, fp)| Lookup {
            tex: &tex,
            uv_m: [x, y],
            footprint_m: fp,
            gain: 230.0,
            contrast: 1.0,
            add: 0.0,
        })
        .collect();
    let mut out = vec![0u8; 3 * lookups.len()];
    for isa in [ShadeIsa::Portable, ShadeIsa::detect()] {
        group.bench_function(format!("shade_rgb {isa:?} (to bytes)"), |b| {
            b.iter(|| {
                let mut cache = NoiseCache::new();
                shade_rgb_with(isa, black_box(&lookups), &mut out, &mut cache);
                black_box(out[0])
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_render, bench_texture);
criterion_main!(benches);
