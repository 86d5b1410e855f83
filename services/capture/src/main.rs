//! `freespace-capture`: publishes rectified stereo pairs on `stereo/frame`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use service_runtime::{exit_code, init_tracing, load_section, ServiceArgs};

/// Publishes stereo pairs at the camera rate from a sim world, a PNG folder, or a V4L2
/// side-by-side camera, written in place into shared memory.
///
/// With `render`, it instead renders one pair of a scenario with its ground truth to files
/// (for tests, evaluation, and a look at a scenario).
#[derive(Debug, Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Render one stereo pair of a scenario and its ground truth: left.png, right.png,
    /// disparity.pfm (left view, pixels, +inf where nothing) and depth.pfm (metres).
    Render {
        /// Scenario file.
        #[arg(long)]
        scenario: PathBuf,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
        /// Chair pose x, metres (default: the scenario's start).
        #[arg(long, allow_negative_numbers = true)]
        x_m: Option<f64>,
        /// Chair pose y, metres.
        #[arg(long, allow_negative_numbers = true)]
        y_m: Option<f64>,
        /// Chair heading, radians.
        #[arg(long, allow_negative_numbers = true)]
        yaw_rad: Option<f64>,
        /// Scenario time, seconds (moving obstacles).
        #[arg(long, default_value_t = 0.0)]
        t_s: f64,
    },
}

fn render_once(
    cfg: &capture::service::CaptureConfig,
    scenario_path: &std::path::Path,
    out: &std::path::Path,
    pose: [Option<f64>; 3],
    t_s: f64,
) -> anyhow::Result<()> {
    use capture::render::{ChairPose, Renderer};
    let scenario = capture::scenario::load_scenario(scenario_path)?;
    let renderer = Renderer::new(cfg.camera.model(), cfg.camera.mount())?;
    let pose = ChairPose {
        x_m: pose[0].unwrap_or(scenario.start.x_m),
        y_m: pose[1].unwrap_or(scenario.start.y_m),
        yaw_rad: pose[2].unwrap_or(scenario.start.yaw_rad),
    };
    let (w, h) = (cfg.camera.width_px, cfg.camera.height_px);
    let n = w as usize * h as usize;
    let mut left = vec![0u8; n * 3];
    let mut right = vec![0u8; n * 3];
    let mut disparity = vec![0f32; n];
    let mut depth = vec![0f32; n];
    renderer.render_into(&scenario, pose, t_s, &mut left, &mut right)?;
    renderer.ground_truth_into(&scenario, pose, t_s, &mut disparity, &mut depth)?;
    std::fs::create_dir_all(out).with_context(|| format!("create {}", out.display()))?;
    for (name, img) in [("left.png", &left), ("right.png", &right)] {
        let path = out.join(name);
        image::save_buffer(&path, img, w, h, image::ExtendedColorType::Rgb8)
            .with_context(|| format!("write {}", path.display()))?;
    }
    capture::pfm::write_pfm(
        &out.join("disparity.pfm"),
        &disparity,
        w as usize,
        h as usize,
    )?;
    capture::pfm::write_pfm(&out.join("depth.pfm"), &depth, w as usize, h as usize)?;
    println!(
        "{}",
        serde_json::json!({
            "out": out, "width": w, "height": h,
            "pose": [pose.x_m, pose.y_m, pose.yaw_rad], "t_s": t_s,
            "valid_disparity": disparity.iter().filter(|d| d.is_finite()).count(),
        })
    );
    Ok(())
}

fn render_command(cli: &Cli) -> anyhow::Result<()> {
    let cfg: capture::service::CaptureConfig = load_section(&cli.service.config, "capture")?;
    if let Some(Cmd::Render {
        scenario,
        out,
        x_m,
        y_m,
        yaw_rad,
        t_s,
    }) = &cli.command
    {
        return render_once(&cfg, scenario, out, [*x_m, *y_m, *yaw_rad], *t_s);
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    if cli.command.is_some() {
        init_tracing("capture");
        let result = render_command(&cli);
        if let Err(e) = &result {
            tracing::error!("capture render failed: {e:#}");
        }
        std::process::exit(exit_code(&result));
    }
    let config_path = cli.service.config.clone();
    service_runtime::run_service::<capture::service::CaptureConfig>(
        &cli.service,
        "capture",
        "capture",
        |ctx, cfg| capture::service::run(ctx, cfg, &config_path),
    )
}
