//! A loop over one shared pair for profilers and quick timings: `cargo run --release -p
//! stereo --example match_loop -- teddy grey 1 50` (pair, `color` | `grey` | `plain`,
//! threads, frames). Prints the min / median wall time per frame and an FNV hash of the
//! output bits (so two builds can be checked bit-identical). Under callgrind, run it with
//! `--toggle-collect='*compute_into*'` to count the matcher alone.

use std::time::Instant;

use anyhow::{bail, Context, Result};
use stereo::eval::{self, Manifest};
use stereo::matcher::{CostMode, MatcherConfig, StereoMatcher};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let pair_name = args.first().map_or("teddy", String::as_str);
    let mode = args.get(1).map_or("grey", String::as_str);
    let threads: usize = args
        .get(2)
        .map_or(Ok(1), |s| s.parse())
        .context("threads")?;
    let frames: usize = args
        .get(3)
        .map_or(Ok(20), |s| s.parse())
        .context("frames")?;
    let root = eval::checkout_data_dir();
    let manifest = Manifest::load(&root)?;
    let entry = manifest.pair(pair_name, &root.join("manifest.json"))?;
    let pair = eval::load_pair(&root, entry)?;
    let base = match mode {
        "color" => MatcherConfig::default(),
        "grey" => MatcherConfig {
            mode: CostMode::Grey,
            ..MatcherConfig::default()
        },
        "plain" => MatcherConfig::plain(),
        other => bail!("mode {other}: color, grey or plain"),
    };
    let mut cfg = MatcherConfig {
        num_disparities: pair.ndisp,
        threads,
        ..base
    };
    let mut pace_ms = 0u64;
    for switch in args.iter().skip(4) {
        if let Some(ms) = switch.strip_prefix("pace-ms=") {
            pace_ms = ms.parse().with_context(|| format!("pace-ms = {ms}"))?;
            continue;
        }
        match switch.as_str() {
            "no-lr" => cfg.lr_check = false,
            "no-uniqueness" => cfg.uniqueness = false,
            "no-texture" => cfg.texture = false,
            "no-subpixel" => cfg.subpixel = false,
            "no-speckle" => cfg.speckle = false,
            other => bail!("unknown switch {other}"),
        }
    }
    let (w, h) = (
        u32::try_from(pair.width).context("image width")?,
        u32::try_from(pair.height).context("image height")?,
    );
    let mut m = StereoMatcher::new(cfg, w, h)?;
    let mut out = vec![f32::INFINITY; pair.width * pair.height];
    let mut times = Vec::with_capacity(frames);
    let cpu0 = cpu_ms();
    for _ in 0..frames {
        let t0 = Instant::now();
        m.compute_into(&pair.left_rgb, &pair.right_rgb, &mut out)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        if pace_ms > 0 {
            std::thread::sleep(std::time::Duration::from_millis(pace_ms));
        }
    }
    let cpu_per_frame = (cpu_ms() - cpu0) / frames as f64;
    let hash = out.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    });
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "{pair_name} {mode} {threads}t kernel {}: min {min:.3} ms, median {:.3} ms over {frames}, CPU {cpu_per_frame:.3} ms per frame, hash {hash:016x}",
        m.kernel_name(),
        eval::median(&times).unwrap_or(f64::NAN)
    );
    Ok(())
}

/// CPU time of this process (all threads, user + system), ms, from `/proc/self/stat`
/// (clock ticks of 10 ms: use many frames).
fn cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map_or(Vec::new(), |(_, rest)| rest.split_whitespace().collect());
    // utime and stime are fields 14 and 15, i.e. 11 and 12 after the command name
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (ticks(11) + ticks(12)) * 10.0
}
