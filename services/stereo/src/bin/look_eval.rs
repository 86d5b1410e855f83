//! `look-eval`: the matcher on rendered frames of a scenario in several looks, against the
//! renderer's ground truth.
//!
//! For each look (`--looks`, default `textured,realistic,plain,noisy,dim`: the presets of
//! `services/capture/src/look.rs`, and "noisy" = realistic with 4 DN of read noise and
//! three times its shot noise) the scenario is rendered at `--poses` poses along its start
//! heading (every `--step-m`, scenario time 0.5 s apart) with the look's light and camera
//! (noise, gain, vignetting; no motion blur: the chair stands), and each matcher
//! configuration (colour and grey, the default refinements, and `--config`'s) is scored
//! against the ground truth: density (pixels with an estimate, of the region), bad 2
//! (estimates more than 2 px off, of the estimates: what the mapping would take for a
//! surface where there is none) and bad 2 with the missing counted. The region is every
//! pixel whose ground truth lies inside the searched range, also split into its
//! low-texture part: pixels whose noise-free image has a mean horizontal gradient under
//! `--low-texture-dn` grey levels over the 9 x 9 window around them (a plain wall, a plain
//! box) and the rest.
//!
//! stdout: one JSON line per (look, configuration), then a Markdown table.
//! `--write-benchmarks FILE` also puts the table, the machine and the command between
//! `<!-- look-eval:begin -->` and `<!-- look-eval:end -->` in FILE.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use capture::look::CameraSpec;
use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::{load_scenario, Scenario};
use clap::Parser;
use stereo::matcher::{CostMode, MatcherConfig, StereoMatcher};

/// The matcher on rendered frames of a scenario in several looks, against ground truth.
#[derive(Debug, Parser)]
#[command(name = "look-eval", version)]
struct Args {
    /// The scenario whose world is rendered [default: config/scenarios/corridor.toml]
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Comma-separated looks: textured, realistic, plain, noisy, dim
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "textured,realistic,plain,noisy,dim"
    )]
    looks: Vec<String>,
    /// Poses along the start heading
    #[arg(long, default_value_t = 6)]
    poses: usize,
    /// Distance between the poses, metres
    #[arg(long, default_value_t = 0.5)]
    step_m: f64,
    /// A pixel is low-texture when its noise-free window's mean |dI/dx| is below this, DN
    #[arg(long, default_value_t = 2.0)]
    low_texture_dn: f64,
    /// TOML with a [stereo.matcher] section or a bare matcher table: one more configuration
    #[arg(long)]
    config: Option<PathBuf>,
    /// Markdown file whose look-eval section (between the markers) is replaced
    #[arg(long)]
    write_benchmarks: Option<PathBuf>,
}

/// Counts of one region.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    region: u64,
    estimated: u64,
    bad2: u64,
}

impl Counts {
    fn add(&mut self, est: f32, gt: f32) {
        self.region += 1;
        if est.is_finite() && est >= 0.0 {
            self.estimated += 1;
            self.bad2 += u64::from((est - gt).abs() > 2.0);
        }
    }

    fn pct(a: u64, b: u64) -> Option<f64> {
        (b > 0).then(|| 100.0 * a as f64 / b as f64)
    }

    fn density(&self) -> Option<f64> {
        Self::pct(self.estimated, self.region)
    }

    fn bad2(&self) -> Option<f64> {
        Self::pct(self.bad2, self.estimated)
    }

    fn bad2_missing(&self) -> Option<f64> {
        Self::pct(self.bad2 + self.region - self.estimated, self.region)
    }
}

/// One (look, configuration): all pixels, the low-texture ones, the rest.
#[derive(Debug, Clone)]
struct Row {
    look: String,
    config: String,
    all: Counts,
    low: Counts,
    textured: Counts,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("look-eval: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The scenario with look `name` instead of its own.
fn with_look(base: &Scenario, name: &str) -> Result<Scenario> {
    let mut s = base.clone();
    let spec = &mut s.look_spec;
    *spec = Default::default();
    match name {
        "textured" | "realistic" | "plain" | "dim" => spec.preset = Some(name.to_owned()),
        "noisy" => {
            spec.preset = Some("realistic".to_owned());
            let realistic = capture::look::Preset::Realistic.look().camera;
            spec.camera = CameraSpec {
                read_noise_dn: Some(4.0),
                shot_noise: Some(3.0 * realistic.shot_noise),
                ..CameraSpec::default()
            };
        }
        other => bail!("--looks: {other:?} is not one of textured, realistic, plain, noisy, dim"),
    }
    s.validate(&s.info.name.clone())
        .with_context(|| format!("the scenario in the look {name}"))?;
    Ok(s)
}

/// The same scenario with every camera effect off (the noise-free image the texture
/// mask is taken from).
fn without_camera(s: &Scenario) -> Scenario {
    let mut clean = s.clone();
    clean.look_spec.camera = CameraSpec {
        read_noise_dn: Some(0.0),
        shot_noise: Some(0.0),
        gain_variation: Some(0.0),
        vignetting: Some(0.0),
        exposure_s: Some(0.0),
        right_gain_ratio: Some(1.0),
        ..CameraSpec::default()
    };
    clean
}

/// Per pixel: the mean |I(x+1) - I(x-1)| of the luminance over the 9 x 9 window (0 at the
/// border).
fn window_gradient(rgb: &[u8], w: usize, h: usize) -> Vec<f32> {
    let luma: Vec<f32> = rgb
        .chunks_exact(3)
        .map(|p| (f32::from(p[0]) + f32::from(p[1]) + f32::from(p[2])) / 3.0)
        .collect();
    let mut g = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 1..w.saturating_sub(1) {
            g[y * w + x] = (luma[y * w + x + 1] - luma[y * w + x - 1]).abs();
        }
    }
    let r = 4usize;
    let mut out = vec![0.0f32; w * h];
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let mut s = 0.0;
            for yy in y - r..=y + r {
                s += g[yy * w + x - r..=yy * w + x + r].iter().sum::<f32>();
            }
            out[y * w + x] = s / ((2 * r + 1) * (2 * r + 1)) as f32;
        }
    }
    out
}

fn run(args: &Args) -> Result<()> {
    if args.poses == 0 {
        bail!("--poses must be at least 1");
    }
    if !(args.step_m.is_finite() && args.step_m >= 0.0) {
        bail!("--step-m {}: must be a number >= 0", args.step_m);
    }
    if cfg!(debug_assertions) {
        eprintln!("look-eval: warning: debug build; this takes a while (use --release)");
    }
    let path = match &args.scenario {
        Some(p) => p.clone(),
        None => {
            let here = PathBuf::from("config/scenarios/corridor.toml");
            if here.exists() {
                here
            } else {
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/corridor.toml")
            }
        }
    };
    let base = load_scenario(&path)?;
    let camera = CameraModel::default();
    let renderer = Renderer::new(camera, CameraMount::default())?;
    let (w, h) = (camera.width_px as usize, camera.height_px as usize);
    let mut configs: Vec<(String, MatcherConfig)> = vec![
        ("colour".into(), MatcherConfig::default()),
        (
            "grey".into(),
            MatcherConfig {
                mode: CostMode::Grey,
                ..MatcherConfig::default()
            },
        ),
    ];
    if let Some(p) = &args.config {
        let name = p
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| p.display().to_string());
        configs.push((
            format!("file {name}"),
            stereo::eval::load_matcher_config(p)?,
        ));
    }
    let mut matchers = configs
        .iter()
        .map(|(n, c)| {
            StereoMatcher::new(c.clone(), camera.width_px, camera.height_px)
                .map(|m| (n.clone(), c.clone(), m))
                .with_context(|| format!("matcher {n}"))
        })
        .collect::<Result<Vec<_>>>()?;
    let (mut left, mut right) = (vec![0u8; w * h * 3], vec![0u8; w * h * 3]);
    let (mut clean_l, mut clean_r) = (vec![0u8; w * h * 3], vec![0u8; w * h * 3]);
    let (mut gt, mut depth) = (vec![0f32; w * h], vec![0f32; w * h]);
    let mut est = vec![0f32; w * h];
    let mut rows = Vec::new();
    for look in &args.looks {
        let scn = with_look(&base, look)?;
        let clean = without_camera(&scn);
        let mut acc: Vec<Row> = matchers
            .iter()
            .map(|(n, _, _)| Row {
                look: look.clone(),
                config: n.clone(),
                all: Counts::default(),
                low: Counts::default(),
                textured: Counts::default(),
            })
            .collect();
        for k in 0..args.poses {
            let (sy, cy) = base.start.yaw_rad.sin_cos();
            let along = args.step_m * k as f64;
            let pose = ChairPose {
                x_m: base.start.x_m + along * cy,
                y_m: base.start.y_m + along * sy,
                yaw_rad: base.start.yaw_rad,
            };
            let t_s = 0.5 * k as f64;
            renderer.render_into(&scn, pose, t_s, &mut left, &mut right)?;
            renderer.render_into(&clean, pose, t_s, &mut clean_l, &mut clean_r)?;
            renderer.ground_truth_into(&scn, pose, t_s, &mut gt, &mut depth)?;
            let texture = window_gradient(&clean_l, w, h);
            for ((_, cfg, m), row) in matchers.iter_mut().zip(acc.iter_mut()) {
                m.compute_into(&left, &right, &mut est)?;
                let (lo, hi) = (
                    cfg.min_disparity as f32,
                    (cfg.min_disparity + cfg.num_disparities) as f32,
                );
                for i in 0..w * h {
                    let g = gt[i];
                    if !(g.is_finite() && g >= lo && g < hi) {
                        continue;
                    }
                    row.all.add(est[i], g);
                    if f64::from(texture[i]) < args.low_texture_dn {
                        row.low.add(est[i], g);
                    } else {
                        row.textured.add(est[i], g);
                    }
                }
            }
            eprintln!("look-eval: {look}: pose {}/{}", k + 1, args.poses);
        }
        for r in acc {
            emit(&r);
            rows.push(r);
        }
    }
    let table = markdown_table(&rows, &base.info.name, args);
    println!("{table}");
    if let Some(path) = &args.write_benchmarks {
        let doc = match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let section = format!("<!-- look-eval:begin -->\n{table}\n<!-- look-eval:end -->");
        let updated = replace_section(&doc, &section);
        std::fs::write(path, updated).with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "look-eval: wrote the look-eval section of {}",
            path.display()
        );
    }
    drop(matchers.drain(..));
    Ok(())
}

/// `doc` with its look-eval section replaced by `section` (appended when there is none).
fn replace_section(doc: &str, section: &str) -> String {
    const BEGIN: &str = "<!-- look-eval:begin -->";
    const END: &str = "<!-- look-eval:end -->";
    match (doc.find(BEGIN), doc.find(END)) {
        (Some(b), Some(e)) if e > b => {
            format!("{}{section}{}", &doc[..b], &doc[e + END.len()..])
        }
        _ => format!("{doc}\n{section}\n"),
    }
}

fn fmt_pct(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_owned(), |v| format!("{v:.1}"))
}

fn emit(r: &Row) {
    let j = serde_json::json!({
        "look": r.look,
        "config": r.config,
        "density_pct": r.all.density(),
        "bad2_pct": r.all.bad2(),
        "bad2_missing_pct": r.all.bad2_missing(),
        "low_texture_px": r.low.region,
        "low_texture_density_pct": r.low.density(),
        "low_texture_bad2_pct": r.low.bad2(),
        "textured_density_pct": r.textured.density(),
        "textured_bad2_pct": r.textured.bad2(),
    });
    println!("{j}");
}

fn markdown_table(rows: &[Row], scenario: &str, args: &Args) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "Scenario `{scenario}`, {} poses {} m apart along the start heading; region: ground truth inside the searched range; low texture: noise-free window gradient under {} DN. Bad 2 is of the estimates; \"with missing\" counts a pixel without an estimate as bad.\n",
        args.poses, args.step_m, args.low_texture_dn
    );
    let _ = writeln!(
        t,
        "| look | cost | density % | bad 2 % | bad 2 with missing % | low-texture share % | low-texture density % | low-texture bad 2 % | textured density % | textured bad 2 % |"
    );
    let _ = writeln!(t, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.look,
            r.config,
            fmt_pct(r.all.density()),
            fmt_pct(r.all.bad2()),
            fmt_pct(r.all.bad2_missing()),
            fmt_pct(Counts::pct(r.low.region, r.all.region)),
            fmt_pct(r.low.density()),
            fmt_pct(r.low.bad2()),
            fmt_pct(r.textured.density()),
            fmt_pct(r.textured.bad2()),
        );
    }
    t
}
