//! `intention-eval`: the user-intention targets of issue 5 through the real head chain
//! (sensor simulator with the user's calibration, head processor, `input/head` message,
//! estimator); see `freespace_tests::intention` for what each trial does.
//!
//!     cargo run --release -p freespace-tests --bin intention-eval
//!
//! prints one table of deliberate tilts and one of neutral heads, for every noise level
//! and tremor amplitude asked for (`--json` prints the figures as JSON instead).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use estimation::EstimationConfig;
use freespace_tests::intention::{run_neutral, run_tilts, IntentionSim};
use user_input::HeadCalibration;

#[derive(Debug, Parser)]
#[command(
    about = "Measure the user-intention filter through the real head chain: deliberate tilts \
             (share handed over within the deadline) and a neutral head (false switches per 10 min)"
)]
struct Cli {
    /// Deliberate-tilt trials per head condition.
    #[arg(long, default_value_t = 1000)]
    tilt_trials: u32,
    /// Simulated minutes of neutral head per head condition.
    #[arg(long, default_value_t = 60.0)]
    neutral_minutes: f64,
    /// Sensor voltage noise levels (standard deviation, V). 0.05 V is the most a
    /// calibration accepts (`freespace calibrate`'s max_std_v).
    #[arg(long, value_delimiter = ',', default_value = "0.01,0.05")]
    noise_v: Vec<f64>,
    /// Tremor amplitudes (degrees, both axes), each run with every noise level.
    #[arg(long, value_delimiter = ',', default_value = "0,5,10")]
    tremor_deg: Vec<f64>,
    /// Tremor frequency, Hz.
    #[arg(long, default_value_t = 5.0)]
    tremor_hz: f64,
    /// Deliberate tilt, degrees.
    #[arg(long, default_value_t = 20.0)]
    tilt_deg: f64,
    /// Seed of every simulation (same seed, same figures).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The user's calibration file (TOML, as `freespace calibrate` writes it); default:
    /// the built-in calibration.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Estimation config TOML (the estimation keys); default: the built-in defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("intention-eval: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let cal = match &cli.calibration {
        Some(path) => HeadCalibration::load(path)?,
        None => HeadCalibration::default(),
    };
    let cfg = match &cli.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            EstimationConfig::from_toml_str(&text, &path.display().to_string())?
        }
        None => EstimationConfig::default(),
    };
    let mut tilts = Vec::new();
    let mut neutral = Vec::new();
    for &noise_v in &cli.noise_v {
        for &tremor_deg in &cli.tremor_deg {
            let sim = IntentionSim {
                seed: cli.seed,
                noise_v,
                tremor_deg,
                tremor_hz: cli.tremor_hz,
                tilt_deg: cli.tilt_deg,
                ..IntentionSim::default()
            };
            eprintln!("intention-eval: {} ...", sim.label());
            tilts.push(run_tilts(&sim, &cal, &cfg, cli.tilt_trials)?);
            neutral.push(run_neutral(&sim, &cal, &cfg, cli.neutral_minutes)?);
        }
    }
    if cli.json {
        let out = serde_json::json!({ "tilts": tilts, "neutral": neutral });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "Deliberate tilts of {} deg (threshold P(u_user) > {}, deadline 0.5 s):",
        cli.tilt_deg, cfg.user_threshold
    );
    println!("| head | within 0.5 s | never | early | latency median / p95 / max (s) |");
    println!("|---|---|---|---|---|");
    for t in &tilts {
        println!(
            "| {} | {:.1} % ({}/{}) | {} | {} | {:.3} / {:.3} / {:.3} |",
            t.sim.label(),
            100.0 * t.stats.within_deadline_share,
            t.stats.within_deadline,
            t.stats.trials,
            t.stats.never,
            t.stats.early,
            t.stats.median_latency_s,
            t.stats.p95_latency_s,
            t.stats.max_latency_s
        );
    }
    println!();
    println!("Neutral head:");
    println!(
        "| head | minutes | false switches | per 10 min | max P(u_user) | command-window frames |"
    );
    println!("|---|---|---|---|---|---|");
    for n in &neutral {
        println!(
            "| {} | {} | {} | {:.2} | {:.3} | {} of {} |",
            n.sim.label(),
            n.minutes,
            n.false_switches,
            n.false_switches_per_10_min,
            n.max_p_user,
            n.command_window_frames,
            n.frames
        );
    }
    Ok(())
}
