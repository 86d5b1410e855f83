//! `estimation-eval`: Monte Carlo evaluation of the estimation stage (`algorithms.md`
//! section 10). See [`estimation::eval`] for the models.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use estimation::eval::{
    run_approaches, run_neutral, run_rendered_approaches, run_tilts, ApproachReport, ApproachSim,
    HeadSim, MethodScore, NeutralReport, RenderedReport, RenderedSim, TiltReport,
};
use estimation::EstimationConfig;
use serde::Serialize;

/// Monte Carlo evaluation of the freespace decision and the user-intention filter.
///
/// (a) Approaches: gaps whose true width lies within +-15 cm of d_s and whose bar height lies
/// within +-15 cm of h; the chair approaches from 3.0 m at 0.5 m/s at 15 Hz until 1.0 m from
/// the mouth; each frame's measurement has stereo error growing with range (sigma_width =
/// sigma_d Z^2 / (f B) sqrt 2, f = 493 px, B = 0.12 m, sigma_d in 0.25..0.5 px) and outliers.
/// The histogram BR, the thesis binary BR and the single-frame threshold decide on the same
/// measurements; reported: share decided correctly, unsafe passes (too narrow by more than
/// 2 cm, or too low), false refusals, frames to decide.
///
/// (c) Rendered approaches (`--rendered N`): the same gap distribution, rendered by the
/// capture sim (two pillars closing a corridor, a bar across it) and measured by the real
/// stereo matcher and mapper at every frame from 3.0 m to 1.0 m; the same three deciders
/// and scores.
///
/// "Correct": a pass of a gap whose true width is >= d_s and true height >= h, or a
/// refusal of any other; a refusal of a passable gap is a false refusal.
///
/// (b) Head intention: deliberate 20 deg tilts (share with P(u_user) > 0.8 within 0.5 s) and a
/// neutral head (false switches to user mode per 10 minutes), each with sensor noise only,
/// with tremor, and (a stress case) with slow posture wander. The head classification is modelled here (angle
/// noise, first-order 0.2 s filter, section-7 windows), not taken from the user-input crate.
#[derive(Debug, Parser)]
#[command(name = "estimation-eval", version)]
struct Args {
    /// Approaches to simulate
    #[arg(long, default_value_t = 1000)]
    trials: u32,
    /// Seed of every simulation (same seed, same figures)
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Deliberate-tilt trials
    #[arg(long, default_value_t = 1000)]
    tilt_trials: u32,
    /// Simulated minutes of neutral head (each tremor amplitude gets as many)
    #[arg(long, default_value_t = 60.0)]
    neutral_minutes: f64,
    /// Tremor amplitudes to run, degrees (at --tremor-hz; tilts are rerun with each)
    #[arg(long, value_delimiter = ',', default_value = "5,10")]
    tremor_deg: Vec<f32>,
    /// Tremor frequency, Hz
    #[arg(long, default_value_t = 5.0)]
    tremor_hz: f32,
    /// Head sensor noise per sample, degrees
    #[arg(long, default_value_t = 1.5)]
    head_noise_deg: f32,
    /// Posture wander sigma of one extra stress scenario (tilts and neutral head with noise
    /// and this wander), degrees; 0: no such scenario
    #[arg(long, default_value_t = 3.0)]
    wander_deg: f32,
    /// Distance to the mouth at which the approach decision counts, metres
    #[arg(long, default_value_t = 1.0)]
    decision_distance: f32,
    /// Outlier rate per frame (width and height each)
    #[arg(long, default_value_t = 0.03)]
    outlier_rate: f32,
    /// Estimation config TOML (the estimation keys; default: the built-in defaults)
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print one JSON document instead of the tables
    #[arg(long)]
    json: bool,
    /// Run only the approaches (no head-intention simulations)
    #[arg(long)]
    approaches_only: bool,
    /// Rendered approaches to run (c): 0 for none. Each is about 61 rendered frames through
    /// the matcher and mapper (seconds each in a release build)
    #[arg(long, default_value_t = 0)]
    rendered: u32,
    /// Skip the modelled approaches (a) (e.g. to run only rendered ones)
    #[arg(long)]
    no_modelled: bool,
}

#[derive(Debug, Serialize)]
struct Report {
    approaches: Option<ApproachReport>,
    rendered: Option<RenderedReport>,
    tilts: Vec<TiltReport>,
    neutral: Vec<NeutralReport>,
}

fn run(args: &Args) -> Result<Report> {
    let cfg = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            EstimationConfig::from_toml_str(&text, &path.display().to_string())?
        }
        None => EstimationConfig::default(),
    };
    let sim = ApproachSim {
        trials: args.trials,
        seed: args.seed,
        outlier_rate: args.outlier_rate,
        decision_distance_m: args.decision_distance,
        ..ApproachSim::default()
    };
    let approaches = if args.no_modelled {
        None
    } else {
        Some(run_approaches(&sim, &cfg).context("approach simulation")?)
    };
    let rendered = if args.rendered > 0 {
        let rsim = RenderedSim {
            trials: args.rendered,
            seed: args.seed,
            decision_distance_m: args.decision_distance,
            ..RenderedSim::default()
        };
        Some(
            run_rendered_approaches(&rsim, &cfg, |i, g| {
                eprintln!(
                    "rendered {}/{}: width {:.3} m, height {:.3} m, y {:.2} m: pass (histogram, binary, single) {:?}, drives through {:?}, track {:?}",
                    i + 1,
                    rsim.trials,
                    g.width_m,
                    g.height_m,
                    g.centre_y_m,
                    g.decisions,
                    g.drives_through,
                    g.track_width_height_m
                );
            })
            .context("rendered approaches")?,
        )
    } else {
        None
    };
    let head = HeadSim {
        seed: args.seed,
        noise_deg: args.head_noise_deg,
        tremor_hz: args.tremor_hz,
        ..HeadSim::default()
    };
    let mut heads = if args.approaches_only {
        Vec::new()
    } else {
        vec![head.clone()]
    };
    heads.extend(
        args.tremor_deg
            .iter()
            .filter(|_| !args.approaches_only)
            .map(|&a| HeadSim {
                tremor_amplitude_deg: a,
                ..head.clone()
            }),
    );
    if args.wander_deg > 0.0 && !args.approaches_only {
        heads.push(HeadSim {
            wander_sigma_deg: args.wander_deg,
            ..head.clone()
        });
    }
    let mut tilts = Vec::new();
    let mut neutral = Vec::new();
    for h in &heads {
        tilts.push(run_tilts(h, args.tilt_trials, &cfg).context("tilt simulation")?);
        neutral.push(run_neutral(h, args.neutral_minutes, &cfg).context("neutral simulation")?);
    }
    Ok(Report {
        approaches,
        rendered,
        tilts,
        neutral,
    })
}

fn scenario(h: &HeadSim) -> String {
    let mut s = format!("noise {} deg", h.noise_deg);
    if h.tremor_amplitude_deg > 0.0 {
        s += &format!(
            ", tremor {} deg at {} Hz",
            h.tremor_amplitude_deg, h.tremor_hz
        );
    }
    if h.wander_sigma_deg > 0.0 {
        s += &format!(", wander {} deg", h.wander_sigma_deg);
    }
    s
}

fn print_methods(methods: &[MethodScore]) {
    println!(
        "| method | correct | unsafe passes (narrow / low) | marginal passes | false refusals | decision cost | frames to decide (mean / p95) | wrong by margin <0.5 / <1 / <2 / <5 / >=5 cm (width-limited) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for m in methods {
        println!(
            "| {} | {:.1} % ({}) | {} ({} / {}) | {} | {} | {:.0} | {:.1} / {} | {} ({}) |",
            m.method,
            100.0 * m.correct_share,
            m.correct,
            m.unsafe_passes,
            m.passes_too_narrow,
            m.passes_too_low,
            m.marginal_passes,
            m.false_refusals,
            m.decision_cost,
            m.mean_frames_to_decide,
            m.p95_frames_to_decide,
            m.wrong_by_margin
                .iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(" / "),
            m.wrong_width_limited
        );
    }
}

fn print_tables(r: &Report) {
    if let Some(a) = &r.approaches {
        println!(
            "Modelled approaches: {} ({} passable), {} frames each from {} m to {} m, seed {}",
            a.sim.trials,
            a.passable_trials,
            a.frames_per_approach,
            a.sim.start_distance_m,
            a.sim.decision_distance_m,
            a.sim.seed
        );
        print_methods(&a.methods);
        println!();
    }
    if let Some(a) = &r.rendered {
        println!(
            "Rendered approaches: {} ({} passable), {} frames each from {} m to {} m, seed {}",
            a.sim.trials,
            a.passable_trials,
            a.frames_per_approach,
            a.sim.start_distance_m,
            a.sim.decision_distance_m,
            a.sim.seed
        );
        println!("The freespace decision (the track on the gap):");
        print_methods(&a.methods);
        println!();
        println!("The whole estimator steering by each decider (drives through the gap):");
        print_methods(&a.drive_methods);
        println!();
    }
    if r.tilts.is_empty() {
        return;
    }
    println!(
        "Deliberate tilts of {} deg:",
        r.tilts.first().map_or(0.0, |t| t.sim.tilt_deg)
    );
    println!("| head | within 0.5 s | never | early | latency mean / median / p95 / max (s) |");
    println!("|---|---|---|---|---|");
    for t in &r.tilts {
        println!(
            "| {} | {:.1} % ({}/{}) | {} | {} | {:.3} / {:.3} / {:.3} / {:.3} |",
            scenario(&t.sim),
            100.0 * t.stats.within_deadline_share,
            t.stats.within_deadline,
            t.stats.trials,
            t.stats.never,
            t.stats.early,
            t.stats.mean_latency_s,
            t.stats.median_latency_s,
            t.stats.p95_latency_s,
            t.stats.max_latency_s
        );
    }
    println!();
    println!("Neutral head:");
    println!("| head | minutes | false switches | per 10 min | user-mode share | command-window frames |");
    println!("|---|---|---|---|---|---|");
    for n in &r.neutral {
        println!(
            "| {} | {} | {} | {:.2} | {:.5} | {} of {} |",
            scenario(&n.sim),
            n.minutes,
            n.false_switches,
            n.false_switches_per_10_min,
            n.user_mode_share,
            n.command_frames,
            n.frames
        );
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(report) => {
            if args.json {
                match serde_json::to_string_pretty(&report) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("estimation-eval: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            } else {
                print_tables(&report);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("estimation-eval: {e:#}");
            ExitCode::FAILURE
        }
    }
}
