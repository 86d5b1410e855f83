//! `scenario-bench`: the repeat harness. Runs every scenario (or those named) N times in
//! real time through `freespace run` (every service its own process, the release build) and
//! N times in the lockstep (simulated time, [`freespace_tests::lockstep`]) under N drawn
//! latency seeds, and writes per scenario and kind the success count, contact, the minimum
//! clearance (min and median over the runs), the median time to the goal, the longest
//! standstill no stop reason explains, and the stops by reason
//! ([`freespace_tests::bench`]). BENCHMARKS.md's scenario table is its output.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use freespace_tests::bench::{
    markdown_table, summarize, totals, RunKind, RunOutcome, RunRecord, CSV_HEADER,
};
use freespace_tests::lockstep::{
    parse_range_ms, parse_steering, run_lockstep, Latency, LockstepOptions,
};
use freespace_tests::{bin_dir, leftover_files, TestRun};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Kinds {
    /// real time and lockstep
    Both,
    /// only `freespace run` in real time
    RealTime,
    /// only the lockstep
    Lockstep,
}

#[derive(Debug, Parser)]
#[command(
    about = "Run every scenario N times in real time and under N lockstep latency seeds, and tabulate successes, clearance, time to goal and stops",
    long_about = "The repeat harness. Each scenario with criteria runs --runs times in real time \
(`freespace run --scenario NAME` with the run config, every service its own process: build \
with `cargo build --release --workspace --bins` and run target/release/scenario-bench) and \
--runs times in the lockstep (simulated time, the services' libraries in one process) under \
latency seeds 1..=N drawn from --latency-ms. The real-time runs go one at a time (two closed \
loops on one machine would test its scheduler); lockstep runs go --jobs at a time, after the \
real-time ones. Prints a line per run and the table at the end; --out writes the table \
(Markdown), --csv every run, --logs each real-time run's log. Exit code 0 when every run succeeded, 1 when any did not, 2 on \
an error before the runs."
)]
struct Cli {
    /// Runs per scenario and kind.
    #[arg(long, default_value_t = 10)]
    runs: u32,
    /// Which runs.
    #[arg(long, value_enum, default_value_t = Kinds::Both)]
    kind: Kinds,
    /// A scenario to run (its name in --scenarios-dir); repeat for more. Default: every
    /// scenario with criteria.
    #[arg(long = "scenario", value_name = "NAME")]
    scenarios: Vec<String>,
    /// The scenarios folder.
    #[arg(long, default_value = "config/scenarios")]
    scenarios_dir: PathBuf,
    /// The run config (both kinds read it; the real-time runs get a copy with a run dir of
    /// their own).
    #[arg(long, default_value = "config/freespace.toml")]
    config: PathBuf,
    /// The lockstep's pipeline latency, drawn per frame uniform between MIN and MAX ms
    /// (the real loop's end to end p50 is 47-66 ms, BENCHMARKS.md).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_range_ms, default_value = "40,65")]
    latency_ms: (f64, f64),
    /// Lockstep runs at a time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// What steers the autonomous mode in the lockstep ("law" or "planner"), instead of
    /// the run config's [estimation.estimator] steering (the real-time runs take the
    /// config's).
    #[arg(long, value_parser = parse_steering)]
    steering: Option<estimation::Steering>,
    /// Write the table (Markdown) to this file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Write every run, one CSV line each, to this file.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Keep each real-time run's log (the launcher's and its services' output, the
    /// verdict table) in this folder as NAME-RUN.log; without it the logs are discarded.
    #[arg(long, value_name = "DIR")]
    logs: Option<PathBuf>,
}

/// Start-up (first frame through the pipeline) and shutdown on top of a time limit.
const SLACK: Duration = Duration::from_secs(40);

/// A scenario to run: name, file, time limit.
struct Job {
    name: String,
    path: PathBuf,
    limit_s: f64,
}

/// The run config for a real-time run: `config` with the scenarios folder by its absolute
/// path (the copy lives elsewhere) and a run dir of its own.
fn real_time_config(config: &Path, scenarios_dir: &Path, run_dir: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(config)
        .map_err(|e| format!("cannot read the run config {}: {e}", config.display()))?;
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e| format!("the run config {} is not TOML: {e}", config.display()))?;
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let section = |doc: &mut toml::Table, name: &str| -> Result<toml::Table, String> {
        match doc.remove(name) {
            None => Ok(toml::Table::new()),
            Some(toml::Value::Table(t)) => Ok(t),
            Some(_) => Err(format!("[{name}] in {} is not a table", config.display())),
        }
    };
    let mut launcher = section(&mut doc, "launcher")?;
    launcher.insert(
        "run_dir".into(),
        toml::Value::String(run_dir.display().to_string()),
    );
    doc.insert("launcher".into(), toml::Value::Table(launcher));
    let mut capture = section(&mut doc, "capture")?;
    let mut sim = match capture.remove("sim") {
        None => toml::Table::new(),
        Some(toml::Value::Table(t)) => t,
        Some(_) => {
            return Err(format!(
                "[capture.sim] in {} is not a table",
                config.display()
            ))
        }
    };
    sim.insert(
        "scenarios_dir".into(),
        toml::Value::String(abs(scenarios_dir).display().to_string()),
    );
    capture.insert("sim".into(), toml::Value::Table(sim));
    doc.insert("capture".into(), toml::Value::Table(capture));
    Ok(doc.to_string())
}

/// One real-time run of `job` through `freespace run`.
fn real_time_run(
    job: &Job,
    run: u32,
    config: &Path,
    scenarios_dir: &Path,
    logs: Option<&Path>,
) -> RunRecord {
    let fail = |why: String| RunRecord::error(&job.name, RunKind::RealTime, run, why);
    let Ok(run_dir) = tempfile::tempdir() else {
        return fail("cannot create a temporary run dir".into());
    };
    let text = match real_time_config(config, scenarios_dir, run_dir.path()) {
        Ok(t) => t,
        Err(e) => return fail(e),
    };
    let json = run_dir.path().join("verdict.json");
    let scenario = job.path.display().to_string();
    let log = logs.map_or_else(
        || run_dir.path().join("run.log"),
        |dir| dir.join(format!("{}-{run}.log", job.name)),
    );
    let mut launched = TestRun::start_logged(
        "bench",
        &text,
        &[
            "--scenario",
            &scenario,
            "--json",
            &json.display().to_string(),
        ],
        Some(&log),
    );
    let deadline = Duration::from_secs_f64(job.limit_s) + SLACK;
    let code = match launched.wait_exit(deadline) {
        Some(code) => Some(code),
        None => launched.stop(Duration::from_secs(15)),
    };
    let left = leftover_files(&launched.prefix);
    drop(launched);
    let verdict = std::fs::read_to_string(&json)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    let record = RunRecord::from_verdict_json(&job.name, run, &verdict, code);
    if left.is_empty() {
        record
    } else {
        record.with_error(format!(
            "{} shared-memory file(s) left behind: {left:?}",
            left.len()
        ))
    }
}

fn describe(r: &RunRecord) -> String {
    let outcome = match &r.outcome {
        RunOutcome::Success => "success".to_owned(),
        RunOutcome::Failure(w) => format!("failure ({})", w.join("; ")),
        RunOutcome::Undecided => "undecided".to_owned(),
        RunOutcome::Error(w) => format!("error ({w})"),
    };
    let num = |x: Option<f64>, unit: &str| x.map_or("-".to_owned(), |x| format!("{x:.3}{unit}"));
    format!(
        "{outcome} | clearance {} | time to goal {} | unexplained standstill {} | {} stop(s){}",
        num(r.min_clearance_m, " m"),
        num(r.time_to_goal_s, " s"),
        num(r.unexplained_standstill_s, " s"),
        r.stops.len(),
        if r.restarts > 0 {
            format!(" | {} restart(s)", r.restarts)
        } else {
            String::new()
        }
    )
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(all_ok) => {
            if all_ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("scenario-bench: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: &Cli) -> Result<bool, String> {
    if cli.runs == 0 {
        return Err("--runs 0: nothing to run".into());
    }
    if cli.jobs == 0 {
        return Err("--jobs 0: no lockstep run could go".into());
    }
    let real_time = matches!(cli.kind, Kinds::Both | Kinds::RealTime);
    let lockstep = matches!(cli.kind, Kinds::Both | Kinds::Lockstep);
    if real_time {
        if cfg!(debug_assertions) {
            return Err("the real-time runs need the release build (the test build does not hold 15 Hz): \
                 cargo build --release --workspace --bins && target/release/scenario-bench, or --kind lockstep"
                .into());
        }
        let launcher = bin_dir().join("freespace");
        if !launcher.is_file() {
            return Err(format!(
                "{} is missing: build it with cargo build --release --workspace --bins",
                launcher.display()
            ));
        }
    }
    if let Some(dir) = &cli.logs {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create the logs folder {}: {e}", dir.display()))?;
    }
    let list = capture::scenario::list_scenarios(&cli.scenarios_dir)
        .map_err(|e| format!("cannot list the scenarios: {e}"))?;
    let mut jobs = Vec::new();
    for wanted in &cli.scenarios {
        if !list.iter().any(|(name, _, _)| name == wanted) {
            let names: Vec<&str> = list.iter().map(|(n, _, _)| n.as_str()).collect();
            return Err(format!(
                "no scenario '{wanted}' in {} (there are: {})",
                cli.scenarios_dir.display(),
                names.join(", ")
            ));
        }
    }
    for (name, _, path) in list {
        if !cli.scenarios.is_empty() && !cli.scenarios.contains(&name) {
            continue;
        }
        let scenario = capture::scenario::load_scenario(&path).map_err(|e| e.to_string())?;
        match scenario.criteria() {
            Some(c) => jobs.push(Job {
                name,
                path,
                limit_s: c.time_limit_s,
            }),
            None => println!("{name}: skipped (no criteria: nothing to count as a success)"),
        }
    }
    if jobs.is_empty() {
        return Err("no scenario with criteria to run".into());
    }
    let total = jobs.len() * cli.runs as usize * (usize::from(real_time) + usize::from(lockstep));
    println!(
        "scenario-bench: {} scenario(s) x {} run(s) x {} kind(s) = {total} runs",
        jobs.len(),
        cli.runs,
        usize::from(real_time) + usize::from(lockstep)
    );
    let start = Instant::now();
    let done = Mutex::new(Vec::<RunRecord>::new());
    let progress = |r: RunRecord| {
        let mut d = done
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        println!(
            "[{}/{total} {:>5.0} s] {} {} #{}: {}",
            d.len() + 1,
            start.elapsed().as_secs_f64(),
            r.kind.as_str(),
            r.scenario,
            r.run,
            describe(&r)
        );
        let _ = std::io::stdout().flush();
        d.push(r);
    };
    if real_time {
        for job in &jobs {
            for run in 1..=cli.runs {
                progress(real_time_run(
                    job,
                    run,
                    &cli.config,
                    &cli.scenarios_dir,
                    cli.logs.as_deref(),
                ));
            }
        }
    }
    if lockstep {
        let queue: Mutex<Vec<(usize, u32)>> = Mutex::new(
            (0..jobs.len())
                .flat_map(|j| (1..=cli.runs).map(move |seed| (j, seed)))
                .rev()
                .collect(),
        );
        let next = || {
            queue
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .pop()
        };
        std::thread::scope(|s| {
            for _ in 0..cli.jobs {
                s.spawn(|| {
                    while let Some((j, seed)) = next() {
                        let job = &jobs[j];
                        let opts = LockstepOptions {
                            latency: Some(Latency {
                                seed: u64::from(seed),
                                min_ms: cli.latency_ms.0,
                                max_ms: cli.latency_ms.1,
                            }),
                            steering: cli.steering,
                            ..LockstepOptions::default()
                        };
                        let record = match run_lockstep(&cli.config, &job.path, &opts, |_| {}) {
                            Ok(r) => RunRecord::from_lockstep(&r, seed),
                            Err(e) => {
                                RunRecord::error(&job.name, RunKind::Lockstep, seed, e.to_string())
                            }
                        };
                        progress(record);
                    }
                });
            }
        });
    }
    let mut records = done
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    // the table in the scenarios' order, real time before lockstep
    records.sort_by(|a, b| {
        let pos = |r: &RunRecord| jobs.iter().position(|j| j.name == r.scenario);
        pos(a)
            .cmp(&pos(b))
            .then(a.kind.cmp(&b.kind))
            .then(a.run.cmp(&b.run))
    });
    let rows = summarize(&records);
    let table = markdown_table(&rows);
    let sums = totals(&rows);
    let latency = format!(
        "lockstep latency {}-{} ms, seeds 1..={}; steering {}; {:.0} s in all",
        cli.latency_ms.0,
        cli.latency_ms.1,
        cli.runs,
        cli.steering.map_or("from the config", |s| match s {
            estimation::Steering::Law => "law",
            estimation::Steering::Planner => "planner",
        }),
        start.elapsed().as_secs_f64()
    );
    println!("\n{table}\n{sums}{latency}");
    if let Some(path) = &cli.out {
        std::fs::write(path, format!("{table}\n{sums}{latency}\n"))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    if let Some(path) = &cli.csv {
        let mut text = format!("{CSV_HEADER}\n");
        for r in &records {
            text.push_str(&r.csv_line());
            text.push('\n');
        }
        std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(rows.iter().all(|r| r.successes == r.runs))
}
