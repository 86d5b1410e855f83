//! Renders the benchmark's corridor stereo pair in a loop on one rayon thread, for
//! instruction counting:
//!
//! ```text
//! cargo build --release -p capture --example render_loop
//! valgrind --tool=callgrind --toggle-collect='capture::render::Renderer::render_into' \
//!     target/release/examples/render_loop 5
//! ```
//!
//! The argument is the number of pairs (default 5); the instructions per pair are the
//! collected total divided by it. The pose and time are those of `benches/render.rs`.

use std::path::Path;
use std::process::ExitCode;

use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::load_scenario;

fn main() -> ExitCode {
    let pairs: usize = match std::env::args().nth(1).map(|a| a.parse()) {
        None => 5,
        Some(Ok(n)) => n,
        Some(Err(e)) => {
            eprintln!("the number of pairs must be a whole number: {e}");
            return ExitCode::FAILURE;
        }
    };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/corridor.toml");
    let scenario = match load_scenario(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cannot load {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    };
    let renderer = match Renderer::new(CameraModel::default(), CameraMount::default()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("cannot build the renderer: {e}");
            return ExitCode::FAILURE;
        }
    };
    // one worker, and the render called on it, so a toggle on `render_into` sees every row
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("cannot build the thread pool: {e}");
            return ExitCode::FAILURE;
        }
    };
    let pose = ChairPose {
        x_m: 0.5,
        y_m: 0.05,
        yaw_rad: 0.05,
    };
    let n = renderer.camera().rgb_len();
    let mut left = vec![0u8; n];
    let mut right = vec![0u8; n];
    let mut checksum = 0u64;
    for _ in 0..pairs {
        let r = pool.install(|| renderer.render_into(&scenario, pose, 8.0, &mut left, &mut right));
        if let Err(e) = r {
            eprintln!("render failed: {e}");
            return ExitCode::FAILURE;
        }
        checksum = left.iter().chain(&right).fold(checksum, |h, &b| {
            h.wrapping_mul(31).wrapping_add(u64::from(b))
        });
    }
    println!("{pairs} pairs, checksum {checksum:016x}");
    ExitCode::SUCCESS
}
