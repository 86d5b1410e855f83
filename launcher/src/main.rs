//! `freespace`: run the wheelchair stack and talk to a running one.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Parser, Subcommand, ValueEnum};
use ipc_types::{ControlKind, FaultKind};
use launcher::config::LauncherSection;
use launcher::control;
use launcher::run::{run, RunOptions};
use service_runtime::{init_tracing, ConfigError, EXIT_CONFIG, EXIT_OK, EXIT_RUNTIME};

/// Freespace: free-space estimation and shared control for a semi-autonomous power
/// wheelchair with a stereo camera.
///
/// `freespace run` starts every service of the config as its own process, supervises them
/// (restarts a crashed or hung stage while the actuator holds the chair stopped), and with
/// the default config runs the closed-loop simulation: no camera needed.
#[derive(Debug, Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Fault {
    /// SIGKILL the service
    Crash,
    /// SIGSTOP the service (detected by its missed heartbeats)
    Hang,
    /// SIGCONT a hung service; also ends a garbage, slow or stale fault
    Resume,
    /// SIGTERM the service
    Term,
    /// the service panics inside its loop (needs a run with --fault-injection)
    Panic,
    /// the service publishes malformed samples until `resume` (needs --fault-injection)
    Garbage,
    /// every cycle of the service outlasts its heartbeat deadline (needs --fault-injection)
    Slow,
    /// the service republishes old stamps until `resume` (needs --fault-injection)
    Stale,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// colour SAD over R, G, B
    Color,
    /// SAD on luminance
    Grey,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Start every service of the config and supervise them until Ctrl-C; in the
    /// simulation, until the referee decides the scenario's outcome.
    ///
    /// Prints a status line about once a second (scenario time, mode, applied speed and
    /// yaw rate, P(pass) of the chosen freespace, P(user), disparity maps per second, end
    /// to end latency, restarts) and at the end a verdict table.
    ///
    /// Exit codes: 0 success (or no criteria and no collision, or the run was stopped on
    /// request — Ctrl-C, --duration, `freespace stop` — before the outcome was decided:
    /// the verdict table then says "undecided"); 1 a runtime error or a service that ended
    /// failed; 2 the referee's verdict is a failure (a collision, a clearance below the
    /// minimum, the time limit, the wrong way); 78 a bad config or scenario.
    Run {
        /// The run's config file.
        #[arg(long, default_value = "config/freespace.toml")]
        config: PathBuf,
        /// Scenario to simulate: a name from config/scenarios/ or a path.
        #[arg(long)]
        scenario: Option<String>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Write the events log (JSON lines, mono_ns = CLOCK_MONOTONIC ns) here.
        #[arg(long)]
        events: Option<PathBuf>,
        /// iceoryx2 prefix for this run (default: a fresh one per run).
        #[arg(long)]
        prefix: Option<String>,
        /// No status line.
        #[arg(long)]
        quiet: bool,
        /// Write the verdict (referee report, latency, frame rate) as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write snapshot pictures at key moments (start, first stop, each passage crossed,
        /// end), the time series (series.csv, series.png) and every frame's latency and its
        /// split over the stages (latency.csv) into this folder.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Let `freespace fault` inject the faults that need the service's help (panic,
        /// garbage, slow, stale), as `[launcher] fault_injection = true`. Testing only.
        #[arg(long)]
        fault_injection: bool,
    },
    /// Show the state of every service of the running launcher.
    Status {
        #[command(flatten)]
        target: Target,
    },
    /// Restart one service.
    Restart {
        /// The service.
        service: String,
        #[command(flatten)]
        target: Target,
    },
    /// Replace one service's binary while the others keep running.
    Swap {
        /// The service.
        service: String,
        /// The new binary.
        #[arg(long)]
        bin: PathBuf,
        #[command(flatten)]
        target: Target,
    },
    /// Inject a fault into one service (testing and demonstrations).
    Fault {
        /// The service.
        service: String,
        /// What to do to it.
        kind: Fault,
        #[command(flatten)]
        target: Target,
    },
    /// The fault campaign: run the scenario under `freespace run --fault-injection`, inject
    /// every fault kind into every service at random moments while the chair drives, and
    /// report per cell the time to the actuator's stop (p50, max), contact, the time to the
    /// restart and to driving again, lost and duplicated commands, and the shared-memory
    /// files left; then crash one service past its restart cap and kill the launcher itself.
    /// Writes Markdown tables (RELIABILITY.md-ready) to --report.
    Faults(FaultsCmd),
    /// Stop the run (the chair stops, every service exits).
    Stop {
        #[command(flatten)]
        target: Target,
    },
    /// Compute the disparity of one rectified pair of PNG files and write it as a
    /// Middlebury PFM (float32, +inf for invalid); prints one JSON line with the median
    /// compute time (after decoding), the size and the density.
    Disparity {
        /// Left image.
        #[arg(long)]
        left: PathBuf,
        /// Right image.
        #[arg(long)]
        right: PathBuf,
        /// Number of disparities searched.
        #[arg(long)]
        num_disp: Option<u32>,
        /// Smallest disparity.
        #[arg(long)]
        min_disp: Option<u32>,
        /// Mask size M (odd, 3..21).
        #[arg(long)]
        block: Option<u32>,
        /// Cost: colour (the thesis's colour intensity function) or grey.
        #[arg(long)]
        mode: Option<Mode>,
        /// Threads (0: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Timed repeats (the median is reported).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        /// Output PFM.
        #[arg(long)]
        out: PathBuf,
        /// A config file: its [stereo.matcher] section, or a bare matcher table.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Take one frame through the real stereo matcher and mapper and write its pictures:
    /// left.png, disparity.png (Turbo colour map: near is red, black is no estimate),
    /// front.png and side.png (the 3D point map), map.png (the 2D distance map with the
    /// freespaces labelled w1/h1 ...), sheet.png (all of them), freespaces.json (each
    /// freespace's width, height, centre and distance) and scan.csv (the polar scan in the
    /// Hokuyo URG layout, `angle_rad,range_m`); prints a short summary.
    ///
    /// The frame comes from exactly one of --scenario, --left/--right or --live.
    #[command(group(clap::ArgGroup::new("source").required(true).args(["scenario", "left", "live"])))]
    Snapshot {
        /// Render this scenario with the capture sim (camera from [capture.camera]): a name
        /// from the config's scenarios folder (config/scenarios/NAME.toml) or a path.
        #[arg(long)]
        scenario: Option<String>,
        /// A rectified left image (PNG) of the [capture.camera] size; needs --right.
        #[arg(long, requires = "right")]
        left: Option<PathBuf>,
        /// The rectified right image of the pair; needs --left.
        #[arg(long, requires = "left")]
        right: Option<PathBuf>,
        /// Snapshot of the running system: the newest stereo/disparity map of the run with
        /// the stereo/frame it came from (read as a subscriber; the run is not disturbed),
        /// and estimation's fused local map (map/local) as local.png.
        #[arg(long)]
        live: bool,
        /// With --live: the run's iceoryx2 prefix (default: the most recent run's, from
        /// the run file in the config's run_dir).
        #[arg(long, requires = "live")]
        prefix: Option<String>,
        /// With --live: how long to wait for a disparity map and its frame, seconds.
        #[arg(long, requires = "live", default_value_t = 10.0)]
        timeout_s: f64,
        /// Output folder (created if missing; files in it are overwritten).
        #[arg(long)]
        out: PathBuf,
        /// With --scenario: base x in the world, metres (default: the scenario's start).
        #[arg(long, requires = "scenario", allow_negative_numbers = true)]
        x_m: Option<f64>,
        /// With --scenario: base y in the world, metres (default: the scenario's start).
        #[arg(long, requires = "scenario", allow_negative_numbers = true)]
        y_m: Option<f64>,
        /// With --scenario: heading in the world, radians (default: the scenario's start).
        #[arg(long, requires = "scenario", allow_negative_numbers = true)]
        yaw_rad: Option<f64>,
        /// With --scenario: scenario time, seconds (where moving obstacles are).
        #[arg(long, requires = "scenario", default_value_t = 0.0)]
        t_s: f64,
        /// The run config: [capture.camera], [capture.sim] scenarios_dir,
        /// [stereo.matcher], [mapping.map] and [launcher] run_dir are read (missing
        /// sections take their defaults). Default: config/freespace.toml; with --live, the
        /// config the run was started with.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Measure the user's head-sensor calibration with the running system's live sensor:
    /// a guided procedure (rest, left, right, forward, backward) that writes the TOML file.
    Calibrate(CalibrateCmd),
    /// List the scenarios in a folder.
    Scenarios {
        /// The folder.
        #[arg(long, default_value = "config/scenarios")]
        dir: PathBuf,
    },
}

/// `freespace calibrate`.
#[derive(Debug, Clone, clap::Args)]
struct CalibrateCmd {
    /// The calibration file to write.
    #[arg(long)]
    out: PathBuf,
    /// Replace the file if it exists.
    #[arg(long)]
    force: bool,
    /// The tilt asked for in each tilt phase, degrees (20..=90).
    #[arg(long, default_value_t = 90.0)]
    tilt_deg: f64,
    /// Seconds at the start of each phase to read the instruction and move (not measured).
    #[arg(long, default_value_t = 3.0)]
    settle_s: f64,
    /// No head-sensor message, or a lost sensor stream, for this long ends the calibration, s.
    #[arg(long, default_value_t = 60.0)]
    timeout_s: f64,
    /// The user's name, written into the file.
    #[arg(long, default_value = "")]
    user: String,
    /// iceoryx2 prefix of the run (default: the most recent run on this machine).
    #[arg(long)]
    prefix: Option<String>,
}

/// `freespace faults`.
#[derive(Debug, Clone, clap::Args)]
struct FaultsCmd {
    /// The run config (its [launcher] run_dir and services are used).
    #[arg(long, default_value = "config/freespace.toml")]
    config: PathBuf,
    /// Scenario to drive (default: the config's).
    #[arg(long)]
    scenario: Option<String>,
    /// Trials per cell (service x fault kind).
    #[arg(long, default_value_t = 3)]
    trials: usize,
    /// Services to inject into, comma separated (default: every service of the config).
    #[arg(long, value_delimiter = ',')]
    services: Vec<String>,
    /// Fault kinds, comma separated (default: crash,hang,panic,term,garbage,slow,stale).
    #[arg(long, value_delimiter = ',')]
    kinds: Vec<String>,
    /// Only these cells, SERVICE:KIND, comma separated (e.g. `capture:panic,actuation:stale`);
    /// replaces --services and --kinds.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["services", "kinds"])]
    only: Vec<String>,
    /// Seed of the random injection moments.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Injections per run of the scenario before a fresh run.
    #[arg(long, default_value_t = 4)]
    injections_per_run: usize,
    /// How long garbage and stale faults last before `resume`, ms.
    #[arg(long, default_value_t = 1000)]
    fault_hold_ms: u64,
    /// Crash this service past its restart cap at the end ("none" to skip).
    #[arg(long, default_value = "capture")]
    cap_service: String,
    /// Skip killing the launcher at the end.
    #[arg(long)]
    no_launcher_death: bool,
    /// Longest wait for the chair to drive, s.
    #[arg(long, default_value_t = 60)]
    drive_timeout_s: u64,
    /// Where the runs' events logs and output go (default: a folder in the temp dir).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Write the Markdown report here (it is printed too).
    #[arg(long)]
    report: Option<PathBuf>,
}

fn faults_cmd(c: FaultsCmd) -> anyhow::Result<i32> {
    use launcher::campaign::{run_campaign, CampaignOptions};
    let kinds = c
        .kinds
        .iter()
        .map(|k| {
            FaultKind::from_name(k).ok_or_else(|| {
                anyhow::anyhow!(
                    "--kinds: unknown fault kind {k:?}; kinds: crash, hang, panic, term, garbage, slow, stale"
                )
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let only = c
        .only
        .iter()
        .map(|cell| {
            let (service, kind) = cell.split_once(':').ok_or_else(|| {
                anyhow::anyhow!("--only: {cell:?} is not SERVICE:KIND (e.g. capture:panic)")
            })?;
            let kind = FaultKind::from_name(kind).ok_or_else(|| {
                anyhow::anyhow!(
                    "--only: unknown fault kind {kind:?} in {cell:?}; kinds: crash, hang, panic, term, garbage, slow, stale"
                )
            })?;
            Ok((service.to_owned(), kind))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let work_dir = c.work_dir.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("freespace-faults-{}", std::process::id()))
    });
    let opts = CampaignOptions {
        config: c.config,
        scenario: c.scenario,
        trials: c.trials,
        services: c.services,
        kinds,
        only,
        seed: c.seed,
        injections_per_run: c.injections_per_run,
        fault_hold_ms: c.fault_hold_ms,
        cap_service: (c.cap_service != "none").then_some(c.cap_service),
        launcher_death: !c.no_launcher_death,
        freespace_bin: std::env::current_exe()?,
        work_dir: work_dir.clone(),
        drive_timeout_s: c.drive_timeout_s,
    };
    let report = run_campaign(&opts)?;
    let text = report.markdown();
    println!("{text}");
    if let Some(path) = &c.report {
        std::fs::write(path, &text)
            .map_err(|e| anyhow::anyhow!("write the report {}: {e}", path.display()))?;
    }
    eprintln!("events logs and launcher output: {}", work_dir.display());
    Ok(EXIT_OK)
}

/// Which running launcher to talk to.
#[derive(Debug, Clone, clap::Args)]
struct Target {
    /// iceoryx2 prefix of the run (default: the most recent run on this machine).
    #[arg(long)]
    prefix: Option<String>,
    /// How long to wait for the answer, ms.
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
}

fn control_cmd(
    target: &Target,
    kind: ControlKind,
    service: &str,
    fault: Option<FaultKind>,
    bin: Option<&std::path::Path>,
) -> anyhow::Result<i32> {
    let prefix = match &target.prefix {
        Some(p) => p.clone(),
        None => control::discover_prefix(&LauncherSection::default().run_dir)?,
    };
    let req = control::build_request(kind, service, fault, bin)?;
    let resp = control::send(&prefix, req, Duration::from_millis(target.timeout_ms))?;
    if kind == ControlKind::Status {
        match serde_json::from_str::<serde_json::Value>(resp.text()) {
            Ok(v) => println!("{}", format_status(&v)),
            Err(_) => println!("{}", resp.text()),
        }
    } else {
        println!("{}", resp.text());
    }
    Ok(if resp.ok == 1 { EXIT_OK } else { EXIT_RUNTIME })
}

fn format_status(v: &serde_json::Value) -> String {
    let mut out = format!(
        "run {} up {:.1} s\n{:<16} {:<11} {:>8} {:>8} {:>10} {:>8}\n",
        v["prefix"].as_str().unwrap_or("?"),
        v["uptime_s"].as_f64().unwrap_or(0.0),
        "SERVICE",
        "STATE",
        "PID",
        "RESTARTS",
        "HEARTBEAT",
        "REQUIRED"
    );
    for s in v["services"].as_array().into_iter().flatten() {
        out.push_str(&format!(
            "{:<16} {:<11} {:>8} {:>8} {:>10} {:>8}\n",
            s["name"].as_str().unwrap_or("?"),
            s["state"].as_str().unwrap_or("?"),
            s["pid"].as_u64().map_or("-".into(), |p| p.to_string()),
            s["restarts"].as_u64().unwrap_or(0),
            s["heartbeat_age_ms"]
                .as_u64()
                .map_or("-".into(), |a| format!("{a} ms")),
            if s["required"].as_bool().unwrap_or(false) {
                "yes"
            } else {
                "no"
            },
        ));
    }
    out.trim_end().to_owned()
}

fn main_inner(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Cmd::Run {
            config,
            scenario,
            duration,
            events,
            prefix,
            quiet,
            json,
            out,
            fault_injection,
        } => {
            let outcome = run(&RunOptions {
                config,
                scenario,
                duration_s: duration,
                events,
                prefix,
                quiet,
                json,
                out,
                fault_injection,
            })?;
            if let Some(v) = &outcome.verdict {
                eprint!("{}", v.table());
            }
            if !outcome.leftover_files.is_empty() {
                eprintln!(
                    "warning: {} shared-memory file(s) of the run were left behind and removed",
                    outcome.leftover_files.len()
                );
            }
            if !outcome.failed_services.is_empty() {
                eprintln!("failed services: {}", outcome.failed_services.join(", "));
                // a failed verdict says more than a failed service
                return Ok(match &outcome.verdict {
                    Some(v) if v.exit_code() != EXIT_OK => v.exit_code(),
                    _ => EXIT_RUNTIME,
                });
            }
            Ok(outcome.verdict.as_ref().map_or(EXIT_OK, |v| v.exit_code()))
        }
        Cmd::Status { target } => control_cmd(&target, ControlKind::Status, "", None, None),
        Cmd::Restart { service, target } => {
            control_cmd(&target, ControlKind::Restart, &service, None, None)
        }
        Cmd::Swap {
            service,
            bin,
            target,
        } => control_cmd(&target, ControlKind::Swap, &service, None, Some(&bin)),
        Cmd::Fault {
            service,
            kind,
            target,
        } => {
            let fault = match kind {
                Fault::Crash => FaultKind::Crash,
                Fault::Hang => FaultKind::Hang,
                Fault::Resume => FaultKind::Resume,
                Fault::Term => FaultKind::Term,
                Fault::Panic => FaultKind::Panic,
                Fault::Garbage => FaultKind::Garbage,
                Fault::Slow => FaultKind::Slow,
                Fault::Stale => FaultKind::Stale,
            };
            control_cmd(&target, ControlKind::Fault, &service, Some(fault), None)
        }
        Cmd::Stop { target } => control_cmd(&target, ControlKind::Stop, "", None, None),
        Cmd::Faults(c) => faults_cmd(c),
        Cmd::Disparity {
            left,
            right,
            num_disp,
            min_disp,
            block,
            mode,
            threads,
            repeat,
            out,
            config,
        } => {
            let summary =
                launcher::disparity::run_disparity(&launcher::disparity::DisparityArgs {
                    left,
                    right,
                    out,
                    num_disp,
                    min_disp,
                    block,
                    mode: mode.map(|m| match m {
                        Mode::Color => stereo::matcher::CostMode::Color,
                        Mode::Grey => stereo::matcher::CostMode::Grey,
                    }),
                    threads,
                    repeat,
                    config,
                })?;
            println!("{summary}");
            Ok(EXIT_OK)
        }
        Cmd::Snapshot {
            scenario,
            left,
            right,
            live,
            prefix,
            timeout_s,
            out,
            x_m,
            y_m,
            yaw_rad,
            t_s,
            config,
        } => {
            use launcher::snapshot::{run_snapshot, SnapshotArgs, SnapshotSource};
            let source = match (scenario, left, right) {
                (Some(name), _, _) => SnapshotSource::Scenario {
                    name,
                    x_m,
                    y_m,
                    yaw_rad,
                    t_s,
                },
                (None, Some(left), Some(right)) => SnapshotSource::Files { left, right },
                _ if live => SnapshotSource::Live {
                    prefix,
                    timeout: Duration::try_from_secs_f64(timeout_s).map_err(|_| {
                        anyhow::anyhow!("--timeout-s {timeout_s}: must be a number of seconds >= 0")
                    })?,
                },
                _ => anyhow::bail!("give one of --scenario, --left/--right or --live"),
            };
            let summary = run_snapshot(&SnapshotArgs {
                source,
                out,
                config,
            })?;
            println!("{summary}");
            Ok(EXIT_OK)
        }
        Cmd::Calibrate(c) => {
            let summary = launcher::calibrate::calibrate(&launcher::calibrate::CalibrateArgs {
                out: c.out,
                force: c.force,
                tilt_deg: c.tilt_deg,
                settle_s: c.settle_s,
                timeout_s: c.timeout_s,
                user: c.user,
                prefix: c.prefix,
                run_dir: LauncherSection::default().run_dir,
            })?;
            println!("{summary}");
            Ok(EXIT_OK)
        }
        Cmd::Scenarios { dir } => {
            let list = capture::scenario::list_scenarios(&dir)?;
            for (name, description, path) in list {
                let scenario = capture::scenario::load_scenario(&path)?;
                let criterion = match scenario.criteria() {
                    None => "no criteria".to_string(),
                    Some(c) => match (c.outcome, &c.through, &c.obstacle) {
                        (capture::scenario::Outcome::ReachGoal, Some(t), _) => {
                            format!("reach goal through '{t}'")
                        }
                        (capture::scenario::Outcome::ReachGoal, None, _) => "reach goal".into(),
                        (_, _, Some(o)) => format!("stop before '{o}'"),
                        (_, _, None) => "stop before ?".into(),
                    },
                };
                println!("{name:<12} {criterion:<26} {description}");
            }
            Ok(EXIT_OK)
        }
    }
}

fn main() {
    let cli = Cli::parse();
    init_tracing("freespace");
    let code = match main_inner(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            let is_config = |c: &(dyn std::error::Error + 'static)| {
                c.downcast_ref::<ConfigError>().is_some()
                    || c.downcast_ref::<capture::scenario::ScenarioError>()
                        .is_some()
                    || c.downcast_ref::<launcher::snapshot::SnapshotError>()
                        .is_some_and(launcher::snapshot::SnapshotError::is_config)
            };
            if e.chain().any(is_config) {
                EXIT_CONFIG
            } else {
                EXIT_RUNTIME
            }
        }
    };
    std::process::exit(code);
}
