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
    /// Render one stereo pair of a scenario in its look and its ground truth: left.png,
    /// right.png, disparity.pfm (left view, pixels, +inf where nothing) and depth.pfm
    /// (metres). With a speed or yaw rate the pair has the motion blur of the look's
    /// exposure time.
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
        /// Scenario time, seconds (moving obstacles, the look's gain drift and noise).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        t_s: f64,
        /// The chair's forward speed, m/s (motion blur).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        speed_mps: f64,
        /// The chair's yaw rate, rad/s, counter-clockwise (motion blur).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        yaw_rate_radps: f64,
    },
}

/// Where and how the chair is for `render`.
#[derive(Debug, Clone, Copy)]
struct RenderAt {
    /// x, y, yaw; each defaults to the scenario's start
    pose: [Option<f64>; 3],
    t_s: f64,
    speed_mps: f64,
    yaw_rate_radps: f64,
}

fn render_once(
    cfg: &capture::service::CaptureConfig,
    scenario_path: &std::path::Path,
    out: &std::path::Path,
    at: RenderAt,
) -> anyhow::Result<()> {
    use capture::render::{ChairPose, FrameInput, RenderScratch, Renderer};
    let scenario = capture::scenario::load_scenario(scenario_path)?;
    let renderer = Renderer::new(cfg.camera.model(), cfg.camera.mount())?;
    let pose = ChairPose {
        x_m: at.pose[0].unwrap_or(scenario.start.x_m),
        y_m: at.pose[1].unwrap_or(scenario.start.y_m),
        yaw_rad: at.pose[2].unwrap_or(scenario.start.yaw_rad),
    };
    let t_s = at.t_s;
    let frame = FrameInput {
        pose,
        t_s,
        speed_mps: at.speed_mps,
        yaw_rate_radps: at.yaw_rate_radps,
    };
    let (w, h) = (cfg.camera.width_px, cfg.camera.height_px);
    let n = w as usize * h as usize;
    let mut left = vec![0u8; n * 3];
    let mut right = vec![0u8; n * 3];
    let mut disparity = vec![0f32; n];
    let mut depth = vec![0f32; n];
    let mut scratch = RenderScratch::new(renderer.camera());
    renderer.render_frame_into(&scenario, &frame, &mut left, &mut right, &mut scratch)?;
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
            "speed_mps": at.speed_mps, "yaw_rate_radps": at.yaw_rate_radps,
            "look": scenario.look().preset.as_str(),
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
        speed_mps,
        yaw_rate_radps,
    }) = &cli.command
    {
        let at = RenderAt {
            pose: [*x_m, *y_m, *yaw_rad],
            t_s: *t_s,
            speed_mps: *speed_mps,
            yaw_rate_radps: *yaw_rate_radps,
        };
        return render_once(&cfg, scenario, out, at);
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
