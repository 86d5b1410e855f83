//! Maps one rendered ground-truth frame (Q4, as on the wire) many times: a loop to profile
//! under `valgrind --tool=callgrind` (instruction counts do not depend on the machine's
//! load) or to time the fastest frame.
//!
//!     cargo build --release -p mapping --example map_loop
//!     valgrind --tool=callgrind --toggle-collect='*Mapper*process_into*' \
//!         target/release/examples/map_loop bar-120 10
//!
//! Arguments: scene name (services/mapping/tests/scenes), frames (default 100),
//! `nofit` to turn the floor fit off, `points` to keep the points as pictures need them
//! (off, as in the mapping service, by default). Prints the fastest, median and mean frame times.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::load_scenario;
use ipc_types::DistanceMap;
use mapping::{DisparityView, Mapper, MappingConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(name) = args.first() else {
        bail!("usage: map_loop SCENE [FRAMES] [nofit] [points]");
    };
    let frames: usize = match args.get(1) {
        Some(f) => f
            .parse()
            .with_context(|| format!("frames: {f:?} is not a count"))?,
        None => 100,
    };
    let fit = !args.iter().any(|a| a == "nofit");
    let keep_points = args.iter().any(|a| a == "points");
    let camera = CameraModel::default();
    let renderer = Renderer::new(camera, CameraMount::default())?;
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenes")
        .join(format!("{name}.toml"));
    let scenario = load_scenario(&path).with_context(|| format!("scene {}", path.display()))?;
    let n = camera.pixel_count();
    let (mut disp, mut depth) = (vec![0.0f32; n], vec![0.0f32; n]);
    renderer.ground_truth_into(&scenario, ChairPose::default(), 0.0, &mut disp, &mut depth)?;
    let q4: Vec<u16> = disp
        .iter()
        .map(|&d| {
            if d.is_finite() && d >= 0.0 {
                (d * 16.0).round().min(65534.0) as u16
            } else {
                u16::MAX
            }
        })
        .collect();
    let geometry = camera.stereo_geometry();
    let cfg = MappingConfig {
        ground_plane_fit: fit,
        ..MappingConfig::default()
    };
    let mut mapper = Mapper::new(cfg, camera.width_px, camera.height_px)?;
    mapper.set_keep_points(keep_points);
    let mut out = Box::new(DistanceMap::default());
    let mut times_ms = Vec::with_capacity(frames);
    for _ in 0..frames {
        let t0 = Instant::now();
        mapper.process_into(
            DisparityView::q4(&q4, camera.width_px, camera.height_px, geometry),
            &mut out,
        )?;
        times_ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let mean_ms = times_ms.iter().sum::<f64>() / frames.max(1) as f64;
    times_ms.sort_by(f64::total_cmp);
    println!(
        "{name} (fit {fit}, points {}): {frames} frames, fastest {:.3} ms, median {:.3} ms, \
         mean {mean_ms:.3} ms, {} freespaces",
        if keep_points { "kept" } else { "not kept" },
        times_ms.first().copied().unwrap_or(f64::NAN),
        times_ms.get(frames / 2).copied().unwrap_or(f64::NAN),
        out.freespace_count
    );
    Ok(())
}
