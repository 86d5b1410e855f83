//! `stereo-eval`: the SAD matcher against the public stereo pairs with ground truth, side by
//! side with OpenCV StereoBM measured in the same run.
//!
//! For every pair of `tests/data/stereo/manifest.json` it runs the matcher in each
//! configuration (colour all-on = `MatcherConfig::default()`, grey all-on, `MatcherConfig::plain()`,
//! and the `--config` file's matcher if given), with `num_disparities` = the pair's `ndisp`,
//! timing the median of `--repeat` `compute_into` calls after `--warmup` calls per thread
//! count (decoding and scoring are not timed), and scores the output with
//! [`stereo::eval::metrics`]. With `--opencv-python` it runs `scripts/opencv_baseline.py` with
//! that interpreter for the same pair right before (accuracy, and BM9's own times). Our
//! timed calls then alternate with StereoBM's in blocks of `--interleave` calls (the script
//! in `--serve` mode), and the speed against BM9 is taken from the BM9 calls of the same
//! window: a busy moment on the shared machine slows both, not one of them.
//!
//! stdout: one JSON line per (pair, configuration) as it finishes, then a Markdown table.
//! stderr: progress. `--write-benchmarks FILE` also puts the table, the machine, the date and
//! the command between `<!-- stereo-eval:begin -->` and `<!-- stereo-eval:end -->` in FILE.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use serde::Deserialize;
use stereo::eval::{self, Manifest, Metrics, StereoPair};
use stereo::matcher::{CostMode, MatcherConfig, StereoMatcher};

/// The SAD matcher against public stereo pairs with ground truth, beside OpenCV StereoBM.
#[derive(Debug, Parser)]
#[command(name = "stereo-eval", version)]
struct Args {
    /// Data folder with manifest.json [default: tests/data/stereo, else this checkout's]
    #[arg(long)]
    data: Option<PathBuf>,
    /// Comma-separated thread counts, each >= 1
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Timed compute calls per (pair, configuration, thread count); the median is reported
    #[arg(long, default_value_t = 20)]
    repeat: usize,
    /// Untimed calls before the timed ones
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Only these pairs (comma-separated names) [default: all]
    #[arg(long, value_delimiter = ',')]
    pairs: Vec<String>,
    /// Python with cv2 and numpy (scripts/setup-opencv-venv.sh prints one): runs the OpenCV
    /// baseline in this run
    #[arg(long)]
    opencv_python: Option<PathBuf>,
    /// The baseline script [default: scripts/opencv_baseline.py, else this checkout's]
    #[arg(long)]
    opencv_script: Option<PathBuf>,
    /// Also run the baseline's numpy SAD9 oracle (needs --opencv-python; slow)
    #[arg(long)]
    numpy_sad: bool,
    /// TOML with a [stereo.matcher] section or a bare matcher table: evaluated as one more
    /// configuration (num_disparities and threads are set per pair and run)
    #[arg(long)]
    config: Option<PathBuf>,
    /// With --opencv-python: time in blocks of this many calls, alternating with as many
    /// StereoBM calls, and compare with those; 0 = each on its own, one after the other
    #[arg(long, default_value_t = 5)]
    interleave: usize,
    /// Markdown file whose stereo-eval section (between the markers) is replaced by the results
    #[arg(long)]
    write_benchmarks: Option<PathBuf>,
}

/// One measured method on one pair.
#[derive(Debug, Clone)]
struct Row {
    pair: String,
    width: usize,
    height: usize,
    ndisp: u32,
    /// "freespace" or "opencv"
    source: &'static str,
    method: String,
    /// median ms by thread count; `None` where the method was not run with that count
    ms: Vec<(usize, Option<f64>)>,
    /// median ms of the StereoBM calls interleaved with this row's timed calls, by thread
    /// count (empty when not interleaved)
    bm_paired_ms: Vec<(usize, Option<f64>)>,
    metrics: Metrics,
    threads_agree: bool,
}

/// The baseline script's JSON (only the fields used here).
#[derive(Debug, Deserialize)]
struct OcvDoc {
    machine: OcvMachine,
    results: Vec<OcvRow>,
}

#[derive(Debug, Clone, Deserialize)]
struct OcvMachine {
    opencv: String,
    numpy: String,
    python: String,
}

#[derive(Debug, Deserialize)]
struct OcvRow {
    pair: String,
    method: String,
    ms: BTreeMap<String, f64>,
    bad1_pct: Option<f64>,
    bad2_pct: Option<f64>,
    invalid_pct: f64,
    bad2_inv_bad_pct: f64,
    mae_px: Option<f64>,
    eval_px: usize,
    est_px: usize,
    threads_agree: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("stereo-eval: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<()> {
    if args.threads.is_empty() || args.threads.contains(&0) {
        bail!("--threads {:?}: need thread counts >= 1", args.threads);
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if args.numpy_sad && args.opencv_python.is_none() {
        bail!("--numpy-sad needs --opencv-python");
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "stereo-eval: warning: debug build; timings are not representative (use --release)"
        );
    }
    let data = resolve(
        args.data.as_deref(),
        eval::DATA_DIR_FROM_REPO_ROOT,
        eval::checkout_data_dir(),
    )?;
    let manifest = Manifest::load(&data)?;
    let manifest_path = data.join("manifest.json");
    let entries = if args.pairs.is_empty() {
        manifest.pairs.iter().collect::<Vec<_>>()
    } else {
        args.pairs
            .iter()
            .map(|n| manifest.pair(n, &manifest_path))
            .collect::<Result<Vec<_>, _>>()?
    };
    let script = match &args.opencv_python {
        Some(_) => Some(resolve(
            args.opencv_script.as_deref(),
            "scripts/opencv_baseline.py",
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/opencv_baseline.py"),
        )?),
        None => None,
    };

    let mut configs: Vec<(String, MatcherConfig)> = vec![
        ("colour all-on".into(), MatcherConfig::default()),
        (
            "grey all-on".into(),
            MatcherConfig {
                mode: CostMode::Grey,
                ..MatcherConfig::default()
            },
        ),
        ("plain".into(), MatcherConfig::plain()),
    ];
    if let Some(path) = &args.config {
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        configs.push((format!("file {name}"), eval::load_matcher_config(path)?));
    }

    let mut rows = Vec::new();
    let mut ocv_machine = None;
    let mut kernel = None;
    for (i, entry) in entries.iter().enumerate() {
        let pair = eval::load_pair(&data, entry)?;
        eprintln!(
            "[{}/{}] {} {}x{}x{} ({} region px, {})",
            i + 1,
            entries.len(),
            pair.name,
            pair.width,
            pair.height,
            pair.ndisp,
            pair.eval_px(),
            pair.region
        );
        if let (Some(python), Some(script)) = (&args.opencv_python, &script) {
            let (machine, ocv_rows) = run_opencv(python, script, &data, &pair, args)?;
            for r in ocv_rows {
                emit(&r)?;
                rows.push(r);
            }
            ocv_machine = Some(machine);
        }
        let mut server = match (&args.opencv_python, &script) {
            (Some(python), Some(script)) if args.interleave > 0 => {
                Some(BmServer::start(python, script, &data, &pair.name)?)
            }
            _ => None,
        };
        for (name, base) in &configs {
            let (row, k) = run_matcher(&pair, name, base, args, server.as_mut())?;
            kernel = Some(k);
            emit(&row)?;
            rows.push(row);
        }
    }

    let table = markdown_table(&rows, &args.threads);
    println!("{table}");
    if let Some(path) = &args.write_benchmarks {
        let section = benchmark_section(&table, args, ocv_machine.as_ref(), kernel);
        let doc = match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let updated = eval::replace_marked_section(&doc, &section)
            .with_context(|| format!("updating the stereo-eval section of {}", path.display()))?;
        std::fs::write(path, updated).with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "stereo-eval: wrote the results section of {}",
            path.display()
        );
    }
    Ok(())
}

/// `given`, else `relative` if it exists below the working directory, else `fallback`.
fn resolve(given: Option<&Path>, relative: &str, fallback: PathBuf) -> Result<PathBuf> {
    let path = match given {
        Some(p) => p.to_path_buf(),
        None if Path::new(relative).exists() => PathBuf::from(relative),
        None => fallback,
    };
    path.canonicalize()
        .with_context(|| format!("{} does not exist", path.display()))
}

/// `scripts/opencv_baseline.py --serve` for one pair: StereoBM timed on request.
struct BmServer {
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    stdout: std::io::BufReader<std::process::ChildStdout>,
    what: String,
}

#[derive(Debug, Deserialize)]
struct ServeReply {
    ms: Option<Vec<f64>>,
    error: Option<String>,
}

impl BmServer {
    fn start(python: &Path, script: &Path, data: &Path, pair: &str) -> Result<Self> {
        let what = format!("{} {} --serve", python.display(), script.display());
        let mut child = Command::new(python)
            .arg(script)
            .arg("--data")
            .arg(data)
            .args(["--pairs", pair, "--serve", "--quiet"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {what}"))?;
        let stdin = child.stdin.take().context("the server's stdin")?;
        let stdout = std::io::BufReader::new(child.stdout.take().context("the server's stdout")?);
        Ok(Self {
            child,
            stdin,
            stdout,
            what,
        })
    }

    /// Times `n` StereoBM calls on `pair` at `threads` threads, ms each.
    fn time(&mut self, pair: &str, threads: usize, n: usize) -> Result<Vec<f64>> {
        use std::io::{BufRead as _, Write as _};
        writeln!(self.stdin, "time {pair} {threads} {n}")
            .and_then(|()| self.stdin.flush())
            .with_context(|| format!("{}: sending a request", self.what))?;
        let mut line = String::new();
        let read = self
            .stdout
            .read_line(&mut line)
            .with_context(|| format!("{}: reading its reply", self.what))?;
        if read == 0 {
            bail!("{} ended without replying", self.what);
        }
        let reply: ServeReply = serde_json::from_str(&line).with_context(|| {
            format!(
                "{}: reply {:?} is not the expected JSON",
                self.what,
                line.trim()
            )
        })?;
        match (reply.ms, reply.error) {
            (_, Some(e)) => bail!("{}: {e}", self.what),
            (Some(ms), None) if ms.len() == n => Ok(ms),
            (ms, None) => bail!(
                "{}: asked for {n} times, got {}",
                self.what,
                ms.map_or(0, |m| m.len())
            ),
        }
    }
}

impl Drop for BmServer {
    fn drop(&mut self) {
        // the script holds nothing worth a clean exit: end it now
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn run_matcher(
    pair: &StereoPair,
    name: &str,
    base: &MatcherConfig,
    args: &Args,
    mut server: Option<&mut BmServer>,
) -> Result<(Row, &'static str)> {
    let (w, h) = (
        u32::try_from(pair.width).context("image width")?,
        u32::try_from(pair.height).context("image height")?,
    );
    let mut first: Option<Vec<f32>> = None;
    let mut threads_agree = true;
    let mut ms = Vec::new();
    let mut bm_paired_ms = Vec::new();
    let mut kernel = "";
    for &t in &args.threads {
        let cfg = MatcherConfig {
            num_disparities: pair.ndisp,
            threads: t,
            ..base.clone()
        };
        let mut m = StereoMatcher::new(cfg, w, h)
            .with_context(|| format!("{name} matcher for {} with {t} threads", pair.name))?;
        kernel = m.kernel_name();
        let mut out = vec![f32::INFINITY; pair.width * pair.height];
        let mut compute = |out: &mut [f32]| {
            m.compute_into(&pair.left_rgb, &pair.right_rgb, out)
                .with_context(|| format!("{name} on {}", pair.name))
        };
        for _ in 0..args.warmup {
            compute(&mut out)?;
        }
        let mut times = Vec::with_capacity(args.repeat);
        match server.as_deref_mut() {
            Some(bm) => {
                if args.warmup > 0 {
                    bm.time(&pair.name, t, args.warmup)?;
                }
                let mut bm_times = Vec::with_capacity(args.repeat);
                while times.len() < args.repeat {
                    let n = args.interleave.min(args.repeat - times.len());
                    bm_times.extend(bm.time(&pair.name, t, n)?);
                    for _ in 0..n {
                        let t0 = Instant::now();
                        compute(&mut out)?;
                        times.push(t0.elapsed().as_secs_f64() * 1e3);
                    }
                }
                bm_paired_ms.push((t, eval::median(&bm_times)));
            }
            None => {
                for _ in 0..args.repeat {
                    let t0 = Instant::now();
                    compute(&mut out)?;
                    times.push(t0.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
        ms.push((t, eval::median(&times)));
        match &first {
            None => first = Some(out),
            Some(f) => threads_agree &= f.iter().zip(&out).all(|(a, b)| a.to_bits() == b.to_bits()),
        }
    }
    let out = first.context("no thread count given")?;
    let metrics = eval::metrics(&out, pair)?;
    let row = Row {
        pair: pair.name.clone(),
        width: pair.width,
        height: pair.height,
        ndisp: pair.ndisp,
        source: "freespace",
        method: name.to_string(),
        ms,
        bm_paired_ms,
        metrics,
        threads_agree,
    };
    eprintln!("  {}", progress(&row));
    if !threads_agree {
        eprintln!(
            "  warning: {name} on {}: the output differs between thread counts",
            pair.name
        );
    }
    Ok((row, kernel))
}

fn run_opencv(
    python: &Path,
    script: &Path,
    data: &Path,
    pair: &StereoPair,
    args: &Args,
) -> Result<(OcvMachine, Vec<Row>)> {
    let threads = args
        .threads
        .iter()
        .map(|t| t.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let mut cmd = Command::new(python);
    cmd.arg(script)
        .arg("--data")
        .arg(data)
        .args(["--pairs", &pair.name, "--threads", &threads])
        .args(["--repeats", &args.repeat.to_string()])
        .args(["--warmup", &args.warmup.to_string()])
        .arg("--quiet");
    if args.numpy_sad {
        cmd.arg("--numpy-sad");
    }
    let what = format!("{} {}", python.display(), script.display());
    let out = cmd
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("starting {what}"))?;
    if !out.status.success() {
        bail!("{what} failed ({}) on {}", out.status, pair.name);
    }
    let doc: OcvDoc = serde_json::from_slice(&out.stdout)
        .with_context(|| format!("{what}: its output is not the expected JSON"))?;
    let mut rows = Vec::new();
    for r in doc.results {
        if r.pair != pair.name {
            bail!("{what}: asked for {}, got a row for {}", pair.name, r.pair);
        }
        if r.eval_px != pair.eval_px() {
            bail!(
                "{what}: {} has {} region px in the script, {} here: the two define the region differently",
                pair.name,
                r.eval_px,
                pair.eval_px()
            );
        }
        let ms = args
            .threads
            .iter()
            .map(|t| (*t, r.ms.get(&t.to_string()).copied()))
            .collect();
        let row = Row {
            pair: r.pair,
            width: pair.width,
            height: pair.height,
            ndisp: pair.ndisp,
            source: "opencv",
            method: if r.method == "BM9" {
                "OpenCV BM9".to_string()
            } else {
                r.method
            },
            ms,
            bm_paired_ms: Vec::new(),
            metrics: Metrics {
                bad1_pct: r.bad1_pct.unwrap_or(f64::NAN),
                bad2_pct: r.bad2_pct.unwrap_or(f64::NAN),
                invalid_pct: r.invalid_pct,
                bad2_inv_bad_pct: r.bad2_inv_bad_pct,
                mae_px: r.mae_px.unwrap_or(f64::NAN),
                eval_px: r.eval_px,
                est_px: r.est_px,
            },
            threads_agree: r.threads_agree,
        };
        eprintln!("  {}", progress(&row));
        rows.push(row);
    }
    Ok((doc.machine, rows))
}

fn progress(r: &Row) -> String {
    let times =
        r.ms.iter()
            .filter_map(|(t, ms)| ms.map(|v| format!("{t} thr {v:7.2} ms")))
            .collect::<Vec<_>>()
            .join("  ");
    format!(
        "{:<22} {times}  bad2 {:6.2} %  invalid {:5.1} %  bad2 inv=bad {:6.2} %",
        r.method, r.metrics.bad2_pct, r.metrics.invalid_pct, r.metrics.bad2_inv_bad_pct
    )
}

/// Prints one JSON line for a row.
fn emit(r: &Row) -> Result<()> {
    let evaluations = (r.width * r.height) as f64 * f64::from(r.ndisp);
    let mut ms = serde_json::Map::new();
    let mut mdes = serde_json::Map::new();
    for (t, v) in &r.ms {
        if let Some(v) = v {
            ms.insert(t.to_string(), (*v).into());
            mdes.insert(t.to_string(), (evaluations / v / 1e3).into());
        }
    }
    let line = serde_json::json!({
        "pair": r.pair,
        "width": r.width,
        "height": r.height,
        "ndisp": r.ndisp,
        "source": r.source,
        "config": r.method,
        "ms_by_threads": ms,
        "mdes_by_threads": mdes,
        "bm9_interleaved_ms_by_threads": r
            .bm_paired_ms
            .iter()
            .filter_map(|(t, v)| v.map(|v| (t.to_string(), serde_json::Value::from(v))))
            .collect::<serde_json::Map<_, _>>(),
        "metrics": r.metrics,
        "threads_agree": r.threads_agree,
    });
    println!("{}", serde_json::to_string(&line)?);
    Ok(())
}

fn fmt_num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.decimals$}"),
        _ => "n/a".to_string(),
    }
}

fn markdown_table(rows: &[Row], threads: &[usize]) -> String {
    let mut s = String::new();
    let mut head = "| pair (W×H×D) | method |".to_string();
    let mut rule = "|---|---|".to_string();
    for t in threads {
        let _ = write!(head, " ms {t} thr |");
        rule.push_str("---|");
    }
    for t in threads {
        let _ = write!(head, " MDE/s {t} thr |");
        rule.push_str("---|");
    }
    let ratio_head = threads
        .iter()
        .map(|t| t.to_string())
        .collect::<Vec<_>>()
        .join(" / ");
    let _ = write!(
        head,
        " speed vs BM9 ({ratio_head} thr) | bad1 % | bad2 % | invalid % | bad2, inv=bad % | MAE px |"
    );
    rule.push_str("---|---|---|---|---|---|");
    let _ = writeln!(s, "{head}\n{rule}");
    let mut last_pair = "";
    for r in rows {
        let label = if r.pair == last_pair {
            String::new()
        } else {
            format!("{} ({}×{}×{})", r.pair, r.width, r.height, r.ndisp)
        };
        last_pair = &r.pair;
        let evaluations = (r.width * r.height) as f64 * f64::from(r.ndisp);
        let bm = rows
            .iter()
            .find(|b| b.pair == r.pair && b.source == "opencv" && b.method == "OpenCV BM9");
        let _ = write!(s, "| {label} | {} |", r.method);
        for (_, ms) in &r.ms {
            let _ = write!(s, " {} |", fmt_num(*ms, 2));
        }
        for (_, ms) in &r.ms {
            let _ = write!(s, " {} |", fmt_num(ms.map(|v| evaluations / v / 1e3), 0));
        }
        let ratio = match bm {
            Some(bm) if !std::ptr::eq(bm, r) => {
                // the BM9 calls interleaved with this row's, else BM9's own run
                let theirs = if r.bm_paired_ms.is_empty() {
                    &bm.ms
                } else {
                    &r.bm_paired_ms
                };
                r.ms.iter()
                    .zip(theirs)
                    .map(|((_, ours), (_, theirs))| match (ours, theirs) {
                        (Some(o), Some(b)) => format!("{:.2}×", b / o),
                        _ => "n/a".to_string(),
                    })
                    .collect::<Vec<_>>()
                    .join(" / ")
            }
            Some(_) => "1 (reference)".to_string(),
            None => "n/a".to_string(),
        };
        let m = &r.metrics;
        let _ = writeln!(
            s,
            " {ratio} | {} | {} | {} | {} | {} |",
            fmt_num(Some(m.bad1_pct), 2),
            fmt_num(Some(m.bad2_pct), 2),
            fmt_num(Some(m.invalid_pct), 1),
            fmt_num(Some(m.bad2_inv_bad_pct), 2),
            fmt_num(Some(m.mae_px), 2)
        );
    }
    s
}

/// CPU model name and logical CPU count from /proc/cpuinfo.
fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
        .unwrap_or_else(|| "unknown CPU".to_string());
    let mut cpus = info.lines().filter(|l| l.starts_with("processor")).count();
    if cpus == 0 {
        cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    }
    format!("{model}, {cpus} logical CPUs")
}

fn shell_quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./,=:+@%".contains(c));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

fn benchmark_section(
    table: &str,
    args: &Args,
    ocv: Option<&OcvMachine>,
    kernel: Option<&str>,
) -> String {
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let command = std::env::args()
        .map(|a| shell_quote(&a))
        .collect::<Vec<_>>()
        .join(" ");
    let build = if cfg!(debug_assertions) {
        "debug build (timings not representative)"
    } else {
        "release build"
    };
    let opencv = match ocv {
        Some(m) => format!(
            "OpenCV {} (opencv-python-headless), numpy {}, Python {}, via `scripts/opencv_baseline.py` in the same run: on its own just before the matcher on each pair{}",
            m.opencv,
            m.numpy,
            m.python,
            if args.interleave > 0 {
                ", then interleaved with the matcher's timed calls"
            } else {
                ""
            }
        ),
        None => "not run (no `--opencv-python`)".to_string(),
    };
    let threads = args
        .threads
        .iter()
        .map(|t| t.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let speed = if ocv.is_some() && args.interleave > 0 {
        format!(
            "Speed vs BM9 = BM9's median time / this method's, both from the same window: the
  method's timed calls alternate with as many StereoBM calls, in blocks of {} (the baseline
  script in `--serve` mode), so a busy moment on the shared machine slows both. The BM9 row
  itself is BM9's own run, just before; > 1: faster than BM9.",
            args.interleave
        )
    } else {
        "Speed vs BM9 = BM9's time / this method's time at the same thread count (> 1: faster
  than BM9), each timed on its own, one after the other."
            .to_string()
    };
    format!(
        "## Stereo matcher vs OpenCV StereoBM on public pairs with ground truth

Written by `stereo-eval` (`services/stereo/src/bin/stereo_eval.rs`); rerun it to refresh
this section rather than editing it. Data: `tests/data/stereo/` (Middlebury 2001/2003 and the
scikit-image quarter-size 2014 Motorcycle; citations and terms in its README).

* **Date:** {date} (UTC)
* **Machine:** {machine}; matcher kernel `{kernel}`; {build}
* **Baseline:** {opencv}
* **Command:** `{command}`
* **Timing:** median of {repeat} compute calls after {warmup} warm-up call(s), per thread
  count ({threads}); decoding, conversion and scoring are not timed. MDE/s = W·H·D / time.
  {speed}
  The machine is shared: treat differences under about 10 % as noise.
* **Configurations:** colour all-on = `MatcherConfig::default()`; grey all-on = the same with
  `mode = grey`; plain = `MatcherConfig::plain()` (grey 9×9 SAD, winner-take-all, no prefilter
  or checks, the numpy-SAD9 border rule: the correctness oracle). `num_disparities` = the pair's
  `ndisp`. OpenCV BM9 = `StereoBM_create(numDisparities=ndisp, blockSize=9)`, defaults otherwise.
* **Metrics** (definitions of `scripts/opencv_baseline.py`, `stereo::eval`): over known GT in
  `nonocc.png` (motorcycle_q: all known GT, occlusions included). invalid = no estimate;
  bad1/bad2 = |d − gt| > 1/2 px among estimated pixels; inv=bad counts missing estimates as bad;
  MAE over estimated pixels.

{table}",
        date = eval::utc_date(now_s),
        machine = machine(),
        kernel = kernel.unwrap_or("n/a"),
        repeat = args.repeat,
        warmup = args.warmup,
    )
}
