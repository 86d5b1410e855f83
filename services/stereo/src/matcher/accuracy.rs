//! Test helper: loads the Middlebury pairs (layout of `tests/data/stereo`, see its
//! manifest.json) and scores a disparity map as `opencv_baseline.md` does. Also an ignored
//! test that prints accuracy and timings for every pair (`cargo test --release -- --ignored
//! --nocapture eval_pairs`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{CostMode, MatcherConfig, StereoMatcher};

/// `FREESPACE_STEREO_DATA` or `<workspace>/tests/data/stereo`.
pub(crate) fn stereo_data_dir() -> PathBuf {
    match std::env::var_os("FREESPACE_STEREO_DATA") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/stereo"),
    }
}

/// One pair with its ground truth and evaluation region.
#[derive(Debug, Clone)]
pub(crate) struct Pair {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub ndisp: u32,
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    /// GT disparity, px (NaN = unknown)
    pub gt: Vec<f32>,
    /// evaluation region
    pub region: Vec<bool>,
}

fn rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let img = img.to_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

fn grey(path: &Path) -> Result<Vec<u8>, String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(img.to_luma8().into_raw())
}

/// Reads a little- or big-endian greyscale PFM (`Pf`), rows bottom-to-top.
pub(crate) fn read_pfm(path: &Path) -> Result<(usize, usize, Vec<f32>), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 && pos < bytes.len() {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).to_string());
    }
    pos += 1;
    let bad = || format!("{}: bad PFM header {fields:?}", path.display());
    if fields.len() != 4 || fields[0] != "Pf" {
        return Err(bad());
    }
    let w: usize = fields[1].parse().map_err(|_| bad())?;
    let h: usize = fields[2].parse().map_err(|_| bad())?;
    let scale: f32 = fields[3].parse().map_err(|_| bad())?;
    let data = bytes.get(pos..pos + 4 * w * h).ok_or_else(bad)?;
    let mut out = vec![0f32; w * h];
    for (i, c) in data.chunks_exact(4).enumerate() {
        let b = [c[0], c[1], c[2], c[3]];
        let v = if scale < 0.0 {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        let (x, y) = (i % w, i / w);
        out[(h - 1 - y) * w + x] = v;
    }
    Ok((w, h, out))
}

/// Loads pair `name` from the manifest in `dir`.
pub(crate) fn load_pair(dir: &Path, name: &str) -> Result<Pair, String> {
    let manifest = dir.join("manifest.json");
    let text =
        std::fs::read_to_string(&manifest).map_err(|e| format!("{}: {e}", manifest.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let entry = json["pairs"]
        .as_array()
        .and_then(|a| a.iter().find(|p| p["name"].as_str() == Some(name)))
        .ok_or_else(|| format!("{name} not in {}", manifest.display()))?;
    let s = |k: &str| entry[k].as_str().ok_or_else(|| format!("{name}: no {k}"));
    let (width, height, left) = rgb(&dir.join(s("left")?))?;
    let (_, _, right) = rgb(&dir.join(s("right")?))?;
    let n = (width * height) as usize;
    let gt: Vec<f32> = if s("gt_format")? == "pfm" {
        let (_, _, v) = read_pfm(&dir.join(s("gt")?))?;
        v.into_iter()
            .map(|d| if d.is_finite() { d } else { f32::NAN })
            .collect()
    } else {
        let scale = entry["gt_scale"].as_f64().ok_or("gt_scale")? as f32;
        let invalid = entry["gt_invalid"].as_u64().ok_or("gt_invalid")? as u8;
        grey(&dir.join(s("gt")?))?
            .into_iter()
            .map(|v| {
                if v == invalid {
                    f32::NAN
                } else {
                    f32::from(v) / scale
                }
            })
            .collect()
    };
    let mut region: Vec<bool> = gt.iter().map(|g| g.is_finite()).collect();
    if let Some(mask_name) = entry["eval_mask"].as_str() {
        let path = entry["masks"][mask_name].as_str().ok_or("mask")?;
        for (r, m) in region.iter_mut().zip(grey(&dir.join(path))?) {
            *r &= m == 255;
        }
    }
    if gt.len() != n || right.len() != n * 3 {
        return Err(format!("{name}: sizes disagree"));
    }
    Ok(Pair {
        name: name.to_string(),
        width,
        height,
        ndisp: entry["ndisp"].as_u64().ok_or("ndisp")? as u32,
        left,
        right,
        gt,
        region,
    })
}

/// The baseline's metrics.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Score {
    pub bad2_pct: f64,
    pub bad2_all_pct: f64,
    pub invalid_pct: f64,
    pub mae_px: f64,
}

/// Scores `disp` (+inf = no estimate) over the pair's evaluation region.
pub(crate) fn score(disp: &[f32], pair: &Pair) -> Score {
    let (mut n, mut est, mut bad2, mut abs) = (0usize, 0usize, 0usize, 0f64);
    for ((&d, &g), &r) in disp.iter().zip(&pair.gt).zip(&pair.region) {
        if !r {
            continue;
        }
        n += 1;
        if d.is_finite() {
            est += 1;
            let e = (d - g).abs();
            abs += f64::from(e);
            if e > 2.0 {
                bad2 += 1;
            }
        }
    }
    let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
    Score {
        bad2_pct: pct(bad2, est),
        bad2_all_pct: pct(bad2 + n - est, n),
        invalid_pct: pct(n - est, n),
        mae_px: abs / est.max(1) as f64,
    }
}

/// Median ms of `reps` calls (after 2 warm-ups), best of `runs`.
fn time_ms(m: &mut StereoMatcher, pair: &Pair, out: &mut [f32], reps: usize, runs: usize) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..2 {
        let _ = m.compute_into(&pair.left, &pair.right, out);
    }
    for _ in 0..runs {
        let mut t: Vec<f64> = (0..reps)
            .map(|_| {
                let t0 = Instant::now();
                let _ = m.compute_into(&pair.left, &pair.right, out);
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        t.sort_by(f64::total_cmp);
        best = best.min(t[reps / 2]);
    }
    best
}

fn env_f32(name: &str) -> Option<f32> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// Prints accuracy (and with `FREESPACE_EVAL_TIME=1` timings) of the default colour, the
/// default grey and the plain configs on every pair. Threshold overrides for tuning:
/// `FREESPACE_EVAL_TEXTURE`, `FREESPACE_EVAL_UNIQ`, `FREESPACE_EVAL_SPECKLE`,
/// `FREESPACE_EVAL_CAP` (prefilter cap), `FREESPACE_EVAL_PREFILTER=none|mean`.
#[test]
#[ignore = "prints a report; needs the Middlebury data"]
fn eval_pairs() {
    let dir = stereo_data_dir();
    let timing = std::env::var("FREESPACE_EVAL_TIME").is_ok();
    let names = ["tsukuba", "venus", "teddy", "cones", "motorcycle_q"];
    for name in names {
        let pair = match load_pair(&dir, name) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        };
        let mut colour = MatcherConfig {
            num_disparities: pair.ndisp,
            ..MatcherConfig::default()
        };
        if let Some(v) = env_f32("FREESPACE_EVAL_TEXTURE") {
            colour.texture_threshold = v;
        }
        if let Some(v) = env_f32("FREESPACE_EVAL_UNIQ") {
            colour.uniqueness_ratio = v;
        }
        if let Some(v) = env_f32("FREESPACE_EVAL_SPECKLE") {
            colour.speckle_window_px = v as u32;
        }
        if let Some(v) = env_f32("FREESPACE_EVAL_CAP") {
            colour.prefilter_cap = v as u8;
        }
        match std::env::var("FREESPACE_EVAL_PREFILTER").as_deref() {
            Ok("none") => colour.prefilter = super::PrefilterKind::None,
            Ok("mean") => colour.prefilter = super::PrefilterKind::MeanNormalised,
            _ => {}
        }
        let off = std::env::var("FREESPACE_EVAL_OFF").unwrap_or_default();
        colour.lr_check &= !off.contains("lr");
        colour.speckle &= !off.contains("speckle");
        colour.texture &= !off.contains("texture");
        colour.uniqueness &= !off.contains("uniq");
        if off.contains("cut") {
            colour.border = super::BorderMode::Baseline;
        }
        let grey = MatcherConfig {
            mode: CostMode::Grey,
            ..colour.clone()
        };
        let plain = MatcherConfig {
            num_disparities: pair.ndisp,
            ..MatcherConfig::plain()
        };
        for (label, cfg) in [("colour", colour), ("grey", grey), ("plain", plain)] {
            let n = (pair.width * pair.height) as usize;
            let mut out = vec![0f32; n];
            let mut m = match StereoMatcher::new(cfg.clone(), pair.width, pair.height) {
                Ok(m) => m,
                Err(e) => panic!("{e}"),
            };
            assert!(m.compute_into(&pair.left, &pair.right, &mut out).is_ok());
            let s = score(&out, &pair);
            let mut line = format!(
                "{:13} {label:7} bad2 {:6.2} %  bad2(inv=bad) {:6.2} %  invalid {:6.2} %  MAE {:.2}",
                pair.name, s.bad2_pct, s.bad2_all_pct, s.invalid_pct, s.mae_px
            );
            if timing {
                for threads in [1, 2] {
                    let cfg_t = MatcherConfig {
                        threads,
                        ..cfg.clone()
                    };
                    let mut mt = match StereoMatcher::new(cfg_t, pair.width, pair.height) {
                        Ok(m) => m,
                        Err(e) => panic!("{e}"),
                    };
                    let ms = time_ms(&mut mt, &pair, &mut out, 20, 3);
                    line += &format!("  {threads} thr {ms:6.2} ms");
                }
                line += &format!(" [{}]", m.kernel_name());
            }
            println!("{line}");
        }
    }
}

/// Process CPU time (user + system), ms, from /proc/self/stat (10 ms ticks).
fn cpu_ms() -> f64 {
    let text = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = text.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // fields 14 and 15 of the stat line; `after` starts at field 3
    (tick(11) + tick(12)) * 10.0
}

/// CPU ms per call over `reps` calls: robust against other jobs on the machine.
fn cpu_ms_per_call(m: &mut StereoMatcher, pair: &Pair, out: &mut [f32], reps: usize) -> f64 {
    let _ = m.compute_into(&pair.left, &pair.right, out);
    let t0 = cpu_ms();
    for _ in 0..reps {
        let _ = m.compute_into(&pair.left, &pair.right, out);
    }
    (cpu_ms() - t0) / reps as f64
}

/// Prints the time of the default colour config on teddy with one refinement off at a time.
#[test]
#[ignore = "prints a report; needs the Middlebury data"]
fn profile_refinements() {
    let pair = match load_pair(&stereo_data_dir(), "teddy") {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let base = MatcherConfig {
        threads: 1,
        ..MatcherConfig::default()
    };
    let variants: [(&str, MatcherConfig); 8] = [
        ("all on", base.clone()),
        (
            "no lr",
            MatcherConfig {
                lr_check: false,
                ..base.clone()
            },
        ),
        (
            "no uniq",
            MatcherConfig {
                uniqueness: false,
                ..base.clone()
            },
        ),
        (
            "no texture",
            MatcherConfig {
                texture: false,
                ..base.clone()
            },
        ),
        (
            "no subpixel",
            MatcherConfig {
                subpixel: false,
                ..base.clone()
            },
        ),
        (
            "no speckle",
            MatcherConfig {
                speckle: false,
                ..base.clone()
            },
        ),
        (
            "no prefilter",
            MatcherConfig {
                prefilter: super::PrefilterKind::None,
                ..base.clone()
            },
        ),
        (
            "colour wta",
            MatcherConfig {
                mode: CostMode::Color,
                ..MatcherConfig::plain()
            },
        ),
    ];
    for (label, cfg) in variants {
        let mut m = match StereoMatcher::new(cfg, pair.width, pair.height) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        let mut out = vec![0f32; (pair.width * pair.height) as usize];
        let ms = time_ms(&mut m, &pair, &mut out, 20, 2);
        let cpu = cpu_ms_per_call(&mut m, &pair, &mut out, 100);
        println!("{label:14} {ms:6.2} ms wall, {cpu:6.2} ms cpu");
    }
}

/// Run time of every thread of the process, ns, from `/proc/self/task/*/schedstat` (ns
/// resolution, unlike the 10 ms ticks of /proc/self/stat).
fn cpu_ns_all_threads() -> u64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
        .filter_map(|t| {
            t.split_whitespace()
                .next()
                .and_then(|v| v.parse::<u64>().ok())
        })
        .sum()
}

/// The rendered corridor pair of the benches, 640x480 (no ground truth).
fn rendered_vga() -> Option<Pair> {
    use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/corridor.toml");
    let scenario = capture::scenario::load_scenario(&path).ok()?;
    let camera = CameraModel {
        width_px: 640,
        height_px: 480,
        fx_px: 493.0,
        fy_px: 493.0,
        cx_px: 320.0,
        cy_px: 240.0,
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
    Some(Pair {
        name: "corridor640x480".into(),
        width: 640,
        height: 480,
        ndisp: 64,
        left: l,
        right: r,
        gt: Vec::new(),
        region: Vec::new(),
    })
}

/// Prints CPU ms per call (best of 7 batches of 10 calls) and wall ms (median of 20, best
/// of 3) of the default colour config, 1 and 2 threads, on teddy, cones, motorcycle and
/// the rendered 640x480 corridor, and the colour M = 21 / M = 5 ratio on teddy.
#[test]
#[ignore = "prints a report; needs the Middlebury data"]
fn cpu_times() {
    let dir = stereo_data_dir();
    let cpu_call = |m: &mut StereoMatcher, pair: &Pair, out: &mut [f32]| -> f64 {
        let _ = m.compute_into(&pair.left, &pair.right, out);
        let mut best = f64::INFINITY;
        for _ in 0..7 {
            let t0 = cpu_ns_all_threads();
            for _ in 0..10 {
                let _ = m.compute_into(&pair.left, &pair.right, out);
            }
            best = best.min((cpu_ns_all_threads() - t0) as f64 / 10.0 / 1e6);
        }
        best
    };
    for name in ["teddy", "cones", "motorcycle_q", "corridor640x480"] {
        let pair = if name == "corridor640x480" {
            match rendered_vga() {
                Some(p) => p,
                None => continue,
            }
        } else {
            match load_pair(&dir, name) {
                Ok(p) => p,
                Err(e) => panic!("{e}"),
            }
        };
        let mut out = vec![0f32; (pair.width * pair.height) as usize];
        let mut line = format!("{name:13}");
        for threads in [1, 2] {
            let cfg = MatcherConfig {
                num_disparities: 64,
                threads,
                ..MatcherConfig::default()
            };
            let mut m = match StereoMatcher::new(cfg, pair.width, pair.height) {
                Ok(m) => m,
                Err(e) => panic!("{e}"),
            };
            let cpu = cpu_call(&mut m, &pair, &mut out);
            let wall = time_ms(&mut m, &pair, &mut out, 20, 3);
            line += &format!("  {threads} thr: cpu {cpu:6.2} ms wall {wall:6.2} ms");
        }
        println!("{line}");
        if name == "teddy" {
            let mut per_m = Vec::new();
            for block_size in [5, 21] {
                let cfg = MatcherConfig {
                    block_size,
                    threads: 1,
                    ..MatcherConfig::default()
                };
                let mut m = match StereoMatcher::new(cfg, pair.width, pair.height) {
                    Ok(m) => m,
                    Err(e) => panic!("{e}"),
                };
                per_m.push(cpu_call(&mut m, &pair, &mut out));
            }
            println!(
                "teddy colour 1 thr cpu: M=5 {:.2} ms, M=21 {:.2} ms, ratio {:.2}",
                per_m[0],
                per_m[1],
                per_m[1] / per_m[0]
            );
        }
    }
}
