//! Matcher benches: 640x480x64 for the colour all-on, grey all-on and plain configs; scaling
//! in W*H*D and in the mask size M; and the Middlebury pairs when `tests/data/stereo` is
//! there. Input: a rendered corridor pair from the capture renderer.

use std::path::Path;

use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use stereo::matcher::{CostMode, MatcherConfig, StereoMatcher};

fn rendered_pair(width_px: u32, height_px: u32) -> Option<(Vec<u8>, Vec<u8>)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/corridor.toml");
    let scenario = capture::scenario::load_scenario(&path).ok()?;
    let scale = f64::from(width_px) / 640.0;
    let camera = CameraModel {
        width_px,
        height_px,
        fx_px: 493.0 * scale,
        fy_px: 493.0 * scale,
        cx_px: f64::from(width_px) / 2.0,
        cy_px: f64::from(height_px) / 2.0,
        ..CameraModel::default()
    };
    let renderer = Renderer::new(camera, CameraMount::default()).ok()?;
    let pose = ChairPose {
        x_m: scenario.start.x_m,
        y_m: scenario.start.y_m,
        yaw_rad: scenario.start.yaw_rad,
    };
    let (mut l, mut r) = (vec![0; camera.rgb_len()], vec![0; camera.rgb_len()]);
    renderer
        .render_into(&scenario, pose, 0.0, &mut l, &mut r)
        .ok()?;
    Some((l, r))
}

fn all_on(mode: CostMode, num_disparities: u32, threads: usize) -> MatcherConfig {
    MatcherConfig {
        mode,
        num_disparities,
        threads,
        ..MatcherConfig::default()
    }
}

fn bench_one(
    c: &mut Criterion,
    group: &str,
    id: BenchmarkId,
    cfg: MatcherConfig,
    w: u32,
    h: u32,
    pair: &(Vec<u8>, Vec<u8>),
) {
    let Ok(mut m) = StereoMatcher::new(cfg.clone(), w, h) else {
        eprintln!("{group}: config rejected: {:?}", cfg.validate());
        return;
    };
    let mut out = vec![0f32; (w * h) as usize];
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(
        u64::from(w) * u64::from(h) * u64::from(cfg.num_disparities),
    ));
    g.bench_function(id, |b| {
        b.iter(|| m.compute_into(&pair.0, &pair.1, &mut out))
    });
    g.finish();
}

fn vga(c: &mut Criterion) {
    let Some(pair) = rendered_pair(640, 480) else {
        eprintln!("could not render the corridor pair");
        return;
    };
    for threads in [1, 2] {
        let configs = [
            ("colour-all-on", all_on(CostMode::Color, 64, threads)),
            ("grey-all-on", all_on(CostMode::Grey, 64, threads)),
            (
                "plain",
                MatcherConfig {
                    threads,
                    ..MatcherConfig::plain()
                },
            ),
        ];
        for (name, cfg) in configs {
            let id = BenchmarkId::new(name, format!("{threads}thr"));
            bench_one(c, "vga640x480x64", id, cfg, 640, 480, &pair);
        }
    }
    // every kernel this CPU runs, side by side in one run (the default is the first)
    for threads in [1, 2] {
        for kernel in StereoMatcher::available_kernels() {
            for (name, mode) in [("colour", CostMode::Color), ("grey", CostMode::Grey)] {
                let cfg = all_on(mode, 64, threads);
                let Ok(mut m) = StereoMatcher::with_kernel(cfg, 640, 480, kernel) else {
                    eprintln!("kernel {kernel}: refused");
                    continue;
                };
                let mut out = vec![0f32; 640 * 480];
                let mut g = c.benchmark_group("kernels640x480x64");
                g.throughput(Throughput::Elements(640 * 480 * 64));
                let id =
                    BenchmarkId::new(format!("{name}-all-on-{kernel}"), format!("{threads}thr"));
                g.bench_function(id, |b| {
                    b.iter(|| m.compute_into(&pair.0, &pair.1, &mut out))
                });
                g.finish();
            }
        }
    }
}

fn scaling_whd(c: &mut Criterion) {
    for (w, h) in [(320, 240), (640, 480)] {
        let Some(pair) = rendered_pair(w, h) else {
            return;
        };
        for d in [32, 64, 128] {
            let id = BenchmarkId::new("colour-all-on-2thr", format!("{w}x{h}x{d}"));
            bench_one(
                c,
                "scaling-whd",
                id,
                all_on(CostMode::Color, d, 2),
                w,
                h,
                &pair,
            );
        }
    }
}

fn scaling_m(c: &mut Criterion) {
    let Some(pair) = rendered_pair(640, 480) else {
        return;
    };
    for mode in [CostMode::Color, CostMode::Grey] {
        for m in [3, 5, 9, 15, 21] {
            let cfg = MatcherConfig {
                block_size: m,
                ..all_on(mode, 64, 1)
            };
            let id = BenchmarkId::new(format!("{mode:?}-all-on-1thr"), format!("M{m}"));
            bench_one(c, "scaling-m", id, cfg, 640, 480, &pair);
        }
    }
}

fn middlebury(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/stereo");
    let pairs = [
        (
            "teddy",
            "middlebury2001_2003/teddy/imL.png",
            "middlebury2001_2003/teddy/imR.png",
        ),
        (
            "cones",
            "middlebury2001_2003/cones/imL.png",
            "middlebury2001_2003/cones/imR.png",
        ),
        (
            "motorcycle_q",
            "middlebury2014_skimage/motorcycle/motorcycle_left.png",
            "middlebury2014_skimage/motorcycle/motorcycle_right.png",
        ),
    ];
    for (name, l, r) in pairs {
        let (Ok(li), Ok(ri)) = (image::open(dir.join(l)), image::open(dir.join(r))) else {
            eprintln!("{name}: not in {} (skipped)", dir.display());
            continue;
        };
        let (li, ri) = (li.to_rgb8(), ri.to_rgb8());
        let (w, h) = li.dimensions();
        let pair = (li.into_raw(), ri.into_raw());
        for threads in [1, 2] {
            for (label, cfg) in [
                ("colour-all-on", all_on(CostMode::Color, 64, threads)),
                ("grey-all-on", all_on(CostMode::Grey, 64, threads)),
            ] {
                let id = BenchmarkId::new(label, format!("{name}-{threads}thr"));
                bench_one(c, "middlebury", id, cfg, w, h, &pair);
            }
        }
    }
}

criterion_group!(benches, vga, scaling_whd, scaling_m, middlebury);
criterion_main!(benches);
