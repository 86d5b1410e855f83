//! `freespace disparity`: the matcher on one pair of PNG files, offline.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use stereo::matcher::{CostMode, MatcherConfig, StereoMatcher};

/// What `freespace disparity` was asked.
#[derive(Debug, Clone)]
pub struct DisparityArgs {
    /// left image (rectified)
    pub left: PathBuf,
    /// right image (rectified)
    pub right: PathBuf,
    /// output PFM (float32, +inf invalid)
    pub out: PathBuf,
    /// number of disparities searched
    pub num_disp: Option<u32>,
    /// smallest disparity
    pub min_disp: Option<u32>,
    /// mask size M
    pub block: Option<u32>,
    /// cost mode
    pub mode: Option<CostMode>,
    /// threads (0: all cores)
    pub threads: Option<usize>,
    /// timed repeats
    pub repeat: usize,
    /// a config file with a `[stereo.matcher]` section, or a bare matcher table
    pub config: Option<PathBuf>,
}

fn matcher_config(path: &Path) -> anyhow::Result<MatcherConfig> {
    let table = service_runtime::config::read_table(path)?;
    let value = match table.get("stereo").and_then(|s| s.get("matcher")) {
        Some(m) => m.clone(),
        None => toml::Value::Table(table),
    };
    value
        .try_into()
        .map_err(|e: toml::de::Error| anyhow::anyhow!("{}: matcher settings: {e}", path.display()))
}

fn decode(path: &Path) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    let img = image::open(path)
        .with_context(|| format!("cannot read image {}", path.display()))?
        .to_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

/// Runs the matcher `repeat` times on the pair, writes the last result, and returns the
/// JSON summary line.
pub fn run_disparity(args: &DisparityArgs) -> anyhow::Result<serde_json::Value> {
    let mut cfg = match &args.config {
        Some(p) => matcher_config(p)?,
        None => MatcherConfig::default(),
    };
    if let Some(v) = args.num_disp {
        cfg.num_disparities = v;
    }
    if let Some(v) = args.min_disp {
        cfg.min_disparity = v;
    }
    if let Some(v) = args.block {
        cfg.block_size = v;
    }
    if let Some(v) = args.mode {
        cfg.mode = v;
    }
    if let Some(v) = args.threads {
        cfg.threads = v;
    }
    let problems = cfg.validate();
    if !problems.is_empty() {
        anyhow::bail!("invalid matcher settings:\n  - {}", problems.join("\n  - "));
    }
    if args.repeat == 0 {
        anyhow::bail!("--repeat 0: at least one run is needed");
    }
    let (lw, lh, left) = decode(&args.left)?;
    let (rw, rh, right) = decode(&args.right)?;
    if (lw, lh) != (rw, rh) {
        anyhow::bail!(
            "{} is {lw}x{lh} but {} is {rw}x{rh}: a rectified pair has one size",
            args.left.display(),
            args.right.display()
        );
    }
    let mut matcher = StereoMatcher::new(cfg.clone(), lw, lh)?;
    let mut out = vec![0f32; lw as usize * lh as usize];
    let mut times_ms = Vec::with_capacity(args.repeat);
    let mut stats = matcher.compute_into(&left, &right, &mut out)?; // warm-up
    for _ in 0..args.repeat {
        let t0 = Instant::now();
        stats = matcher.compute_into(&left, &right, &mut out)?;
        times_ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    times_ms.sort_by(f64::total_cmp);
    let median_ms = times_ms[times_ms.len() / 2];
    capture::pfm::write_pfm(&args.out, &out, lw as usize, lh as usize)?;
    Ok(serde_json::json!({
        "median_ms": median_ms,
        "width": lw,
        "height": lh,
        "num_disp": cfg.num_disparities,
        "density": stats.valid_px as f64 / stats.total_px.max(1) as f64,
    }))
}
