//! `stereo-rate`: the rate the real `freespace-stereo` service sustains, end to end through
//! iceoryx2, with the rest of the pipeline idle.
//!
//! The benchmark renders a few stereo pairs of a sim scenario once, up front (so rendering
//! does not compete with the service), times the matcher on them in this process (same
//! configuration and thread count, before the service starts: the matcher's own cost), then
//! starts the `freespace-stereo` binary with its own iceoryx2 prefix and a config of its
//! own, publishes the pairs cyclically on `stereo/frame` (a loaned `Static` sample, one copy
//! of the pre-rendered pair, stamped right before `send()`) and subscribes to
//! `stereo/disparity`.
//!
//! Modes: `--rate-hz R` publishes on a fixed schedule of R Hz (open loop; a service that
//! falls behind skips to the newest frame, which shows as dropped frames); `--rate-hz 0`
//! publishes the next frame as soon as the map of the previous one arrived ("as fast as
//! it takes", closed loop: the service's capacity, with no queueing).
//!
//! Reported per run: frames in and out, dropped, input and output rate, latency from the
//! source stamp to the map's publication (the service's own stamp) and to its reception
//! here (polled every `--poll-us`), and the service's CPU time per map (the sum over its
//! threads of `/proc/PID/task/*/schedstat`, cross-checked with utime + stime of
//! `/proc/PID/stat` at USER_HZ = 100). Output: one JSON line and a Markdown table row.

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use clap::Parser;
use iceoryx2::prelude::*;
use ipc_types::{
    DisparityFrameHeader, Header, StereoFrameHeader, PIXEL_FORMAT_RGB8, STEREO_DISPARITY,
    STEREO_FRAME,
};
use service_runtime::{iox2_config, monotonic_ns, open_slice_topic};
use stereo::matcher::{MatcherConfig, StereoMatcher};

/// Sustained rate, latency and CPU time of the real stereo service.
#[derive(Debug, Parser)]
#[command(name = "stereo-rate", version)]
struct Args {
    /// The service binary [default: freespace-stereo beside this one]
    #[arg(long)]
    stereo_bin: Option<PathBuf>,
    /// Publish rate, Hz; 0 = the next frame as soon as the previous map arrived
    #[arg(long, default_value_t = 30.0)]
    rate_hz: f64,
    /// Frames measured (after the warm-up)
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Frames sent after the first map and before the measured ones
    #[arg(long, default_value_t = 30)]
    warmup: usize,
    /// Image width, px
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Image height, px
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Disparities searched (`[stereo.matcher] num_disparities`)
    #[arg(long, default_value_t = 64)]
    num_disparities: u32,
    /// Matcher threads (`[stereo.matcher] threads`; 0 = all cores)
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Distinct pairs rendered up front and published in turn (poses 0.1 m apart)
    #[arg(long, default_value_t = 4)]
    distinct_frames: usize,
    /// Scenario file [default: config/scenarios/corridor.toml of this checkout]
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// In-process matcher calls timed before the service starts (0: skip)
    #[arg(long, default_value_t = 20)]
    matcher_repeat: usize,
    /// Poll period of the disparity subscriber, µs
    #[arg(long, default_value_t = 250)]
    poll_us: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("stereo-rate: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// One published frame.
#[derive(Debug, Clone, Copy)]
struct Sent {
    source_stamp_ns: u64,
    measured: bool,
}

/// One received map.
#[derive(Debug, Clone, Copy)]
struct Received {
    recv_ns: u64,
    publish_ns: u64,
    source_stamp_ns: u64,
}

/// CPU time of a process, ns: (sum of schedstat run time over its threads, utime + stime).
#[derive(Debug, Clone, Copy, Default)]
struct CpuNs {
    schedstat: u64,
    stat: u64,
}

/// What one run measured.
#[derive(Debug)]
struct Report {
    sent: usize,
    received: usize,
    window_s: f64,
    input_hz: f64,
    output_hz: f64,
    publish_latency_ms: [f64; 3],
    recv_latency_ms: [f64; 3],
    service_cpu_ms_per_map: f64,
    service_cpu_stat_ms_per_map: f64,
    service_cpu_pct: f64,
    bench_cpu_pct: f64,
}

fn run(args: &Args) -> Result<()> {
    if args.rate_hz < 0.0 || !args.rate_hz.is_finite() {
        bail!("--rate-hz {}: need a finite rate >= 0", args.rate_hz);
    }
    if args.frames < 2 || args.distinct_frames == 0 {
        bail!(
            "--frames {} must be >= 2 and --distinct-frames {} >= 1",
            args.frames,
            args.distinct_frames
        );
    }
    if cfg!(debug_assertions) {
        eprintln!("stereo-rate: warning: debug build of the benchmark (use --release)");
    }
    let stereo_bin = match &args.stereo_bin {
        Some(p) => p.clone(),
        None => freespace_tests::bin_dir().join("freespace-stereo"),
    };
    if !stereo_bin.is_file() {
        bail!(
            "{} is missing: cargo build --release -p stereo --bin freespace-stereo",
            stereo_bin.display()
        );
    }
    let load_before = load_average();
    let (camera, frames) = render_frames(args)?;
    let matcher = time_matcher(args, &camera, &frames)?;

    let prefix = service_runtime::cleanup::fresh_prefix();
    let dir = tempfile::tempdir().context("temp dir for the service's config")?;
    let config = dir.path().join("stereo.toml");
    std::fs::write(
        &config,
        format!(
            "[stereo]\n[stereo.matcher]\nnum_disparities = {}\nthreads = {}\n",
            args.num_disparities, args.threads
        ),
    )
    .with_context(|| format!("writing {}", config.display()))?;

    let result = measure(args, &stereo_bin, &config, &prefix, &camera, &frames);
    let (found, failed) = service_runtime::cleanup::remove_run_files(&prefix);
    let leftovers = service_runtime::cleanup::unexpected_leftovers(&found);
    let report = result?;
    if !leftovers.is_empty() || !failed.is_empty() {
        bail!("the run left files behind: {leftovers:?}; could not remove {failed:?}");
    }
    let load_after = load_average();
    print_report(args, &report, matcher, &load_before, &load_after)
}

/// Renders `--distinct-frames` pairs, each as one `stereo/frame` payload (left rows, then
/// right rows).
fn render_frames(args: &Args) -> Result<(CameraModel, Vec<Vec<u8>>)> {
    let path = args.scenario.clone().unwrap_or_else(|| {
        freespace_tests::workspace_root().join("config/scenarios/corridor.toml")
    });
    let scenario = capture::scenario::load_scenario(&path)
        .with_context(|| format!("scenario {}", path.display()))?;
    let s = f64::from(args.width) / 640.0;
    let camera = CameraModel {
        width_px: args.width,
        height_px: args.height,
        fx_px: 493.0 * s,
        fy_px: 493.0 * s,
        cx_px: f64::from(args.width) / 2.0,
        cy_px: f64::from(args.height) / 2.0,
        baseline_m: 0.12,
    };
    let renderer = Renderer::new(camera, CameraMount::default())?;
    let n = camera.rgb_len();
    let start = scenario.start;
    let mut frames = Vec::with_capacity(args.distinct_frames);
    for k in 0..args.distinct_frames {
        let ahead_m = 0.1 * k as f64;
        let pose = ChairPose {
            x_m: start.x_m + ahead_m * start.yaw_rad.cos(),
            y_m: start.y_m + ahead_m * start.yaw_rad.sin(),
            yaw_rad: start.yaw_rad,
        };
        let mut frame = vec![0u8; 2 * n];
        let (left, right) = frame.split_at_mut(n);
        renderer.render_into(&scenario, pose, 0.0, left, right)?;
        frames.push(frame);
    }
    Ok((camera, frames))
}

/// The matcher alone, in this process, with the service's configuration.
#[derive(Debug, Clone, Copy)]
struct MatcherTime {
    /// median wall time of one `compute_u16_into`, ms
    wall_ms: f64,
    /// CPU time of this process per call (all threads, schedstat), ms
    cpu_ms: f64,
}

/// Times `compute_u16_into` on the rendered pairs after one untimed call; `None` when
/// `--matcher-repeat 0`.
fn time_matcher(
    args: &Args,
    camera: &CameraModel,
    frames: &[Vec<u8>],
) -> Result<Option<MatcherTime>> {
    if args.matcher_repeat == 0 {
        return Ok(None);
    }
    let cfg = MatcherConfig {
        num_disparities: args.num_disparities,
        threads: args.threads,
        ..MatcherConfig::default()
    };
    let mut m = StereoMatcher::new(cfg, camera.width_px, camera.height_px)?;
    let mut out = vec![0u16; camera.pixel_count()];
    let n = camera.rgb_len();
    let mut times = Vec::with_capacity(args.matcher_repeat);
    let mut cpu0 = CpuNs::default();
    for i in 0..=args.matcher_repeat {
        if i == 1 {
            cpu0 = cpu_ns(std::process::id())?;
        }
        let (left, right) = frames[i % frames.len()].split_at(n);
        let t0 = Instant::now();
        m.compute_u16_into(left, right, &mut out)?;
        if i > 0 {
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let cpu1 = cpu_ns(std::process::id())?;
    let cpu_ms =
        cpu1.schedstat.saturating_sub(cpu0.schedstat) as f64 / 1e6 / args.matcher_repeat as f64;
    Ok(stereo::eval::median(&times).map(|wall_ms| MatcherTime { wall_ms, cpu_ms }))
}

/// The service child; SIGTERM (then SIGKILL after 5 s) when dropped.
struct Service(Child);

impl Service {
    fn pid(&self) -> u32 {
        self.0.id()
    }

    fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.0.try_wait().ok().flatten()
    }

    /// Stops the service and returns its exit status, if it gave one.
    fn stop(&mut self) -> Option<std::process::ExitStatus> {
        if let Some(s) = self.exited() {
            return Some(s);
        }
        let pid = nix::unistd::Pid::from_raw(i32::try_from(self.pid()).unwrap_or(i32::MAX));
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let until = Instant::now() + Duration::from_secs(5);
        while Instant::now() < until {
            if let Some(s) = self.exited() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.0.kill();
        self.0.wait().ok()
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

fn measure(
    args: &Args,
    stereo_bin: &Path,
    config: &Path,
    prefix: &str,
    camera: &CameraModel,
    frames: &[Vec<u8>],
) -> Result<Report> {
    // Open both topics before the service starts, so the two never race to create them.
    let iox = iox2_config(prefix)?;
    let node_name: NodeName = "stereo-rate"
        .try_into()
        .map_err(|e| anyhow::anyhow!("node name: {e:?}"))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&iox)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let frame_svc = open_slice_topic::<u8, StereoFrameHeader>(&node, &STEREO_FRAME)?;
    let payload_len = 2 * camera.rgb_len();
    let publisher = frame_svc
        .publisher_builder()
        .initial_max_slice_len(payload_len)
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(STEREO_FRAME.publisher_loaned)
        .create()
        .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", STEREO_FRAME.name))?;
    let disp_svc = open_slice_topic::<u16, DisparityFrameHeader>(&node, &STEREO_DISPARITY)?;
    let subscriber = disp_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", STEREO_DISPARITY.name))?;

    let child = Command::new(stereo_bin)
        .arg("--config")
        .arg(config)
        .args(["--prefix", prefix, "--name", "stereo"])
        // `FREESPACE_LOG=debug` shows the service's frame counts at its stop
        .env(
            "FREESPACE_LOG",
            std::env::var("FREESPACE_LOG").unwrap_or_else(|_| "warn".to_string()),
        )
        .stdin(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", stereo_bin.display()))?;
    let mut service = Service(child);
    let geometry = camera.stereo_geometry();
    let mut seq = 0u64;
    let mut send = |frame: &[u8]| -> Result<u64> {
        let sample = publisher
            .loan_slice_uninit(payload_len)
            .map_err(|e| anyhow::anyhow!("loan a frame: {e:?}"))?;
        let mut sample = sample.write_from_slice(frame);
        let stamp = monotonic_ns();
        *sample.user_header_mut() = StereoFrameHeader {
            header: Header::new(seq, stamp, stamp),
            width_px: camera.width_px,
            height_px: camera.height_px,
            pixel_format: PIXEL_FORMAT_RGB8,
            rectified: 1,
            geometry,
            has_pose: 0,
            pose_in_world: [0.0; 3],
        };
        sample
            .send()
            .map_err(|e| anyhow::anyhow!("send a frame: {e:?}"))?;
        seq += 1;
        Ok(stamp)
    };
    let drain = |out: &mut Vec<Received>| -> Result<()> {
        while let Some(s) = subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("receive a map: {e:?}"))?
        {
            let recv_ns = monotonic_ns();
            let h = *s.user_header();
            h.validate(s.payload().len())
                .context("the service published an invalid map")?;
            out.push(Received {
                recv_ns,
                publish_ns: h.header.stamp_ns,
                source_stamp_ns: h.header.source_stamp_ns,
            });
        }
        Ok(())
    };
    let poll = Duration::from_micros(args.poll_us.max(50));

    // Start-up: a frame every 100 ms until the first map (the service sizes its matcher
    // and publisher on the first frame).
    let mut received = Vec::new();
    let started = Instant::now();
    while received.is_empty() {
        if let Some(status) = service.exited() {
            bail!("{} exited during start-up: {status}", stereo_bin.display());
        }
        if started.elapsed() > Duration::from_secs(60) {
            bail!("no disparity map within 60 s of starting the service");
        }
        send(&frames[0])?;
        let until = Instant::now() + Duration::from_millis(100);
        while Instant::now() < until && received.is_empty() {
            drain(&mut received)?;
            std::thread::sleep(poll);
        }
    }
    eprintln!(
        "stereo-rate: first map after {:.2} s; {} warm-up + {} measured frames at {}",
        started.elapsed().as_secs_f64(),
        args.warmup,
        args.frames,
        if args.rate_hz > 0.0 {
            format!("{} Hz", args.rate_hz)
        } else {
            "the service's pace".to_string()
        }
    );
    received.clear();

    let total = args.warmup + args.frames;
    let mut sent: Vec<Sent> = Vec::with_capacity(total);
    let mut cpu0 = CpuNs::default();
    let mut bench0 = CpuNs::default();
    let mut t_measure0 = 0u64;
    let period_ns = if args.rate_hz > 0.0 {
        (1e9 / args.rate_hz) as u64
    } else {
        0
    };
    let t0 = monotonic_ns();
    let mut i = 0usize;
    let mut last_send_ns = t0;
    loop {
        if let Some(status) = service.exited() {
            bail!("the service exited during the run: {status}");
        }
        let now = monotonic_ns();
        let due = if period_ns > 0 {
            now >= t0 + i as u64 * period_ns
        } else {
            // closed loop: the previous frame's map arrived (or 1 s passed without it)
            sent.last().is_none_or(|s| {
                received
                    .last()
                    .is_some_and(|r: &Received| r.source_stamp_ns == s.source_stamp_ns)
                    || now.saturating_sub(s.source_stamp_ns) > 1_000_000_000
            })
        };
        if i < total && due {
            if i == args.warmup {
                cpu0 = cpu_ns(service.pid()).context("reading the service's CPU time")?;
                bench0 = cpu_ns(std::process::id()).context("reading this process's CPU time")?;
                t_measure0 = monotonic_ns();
            }
            let stamp = send(&frames[i % frames.len()])?;
            sent.push(Sent {
                source_stamp_ns: stamp,
                measured: i >= args.warmup,
            });
            last_send_ns = stamp;
            i += 1;
        }
        drain(&mut received)?;
        if i == total {
            let last = sent.last().map(|s| s.source_stamp_ns);
            let got_last = received
                .last()
                .is_some_and(|r| Some(r.source_stamp_ns) == last);
            if got_last || monotonic_ns().saturating_sub(last_send_ns) > 1_000_000_000 {
                break;
            }
        }
        std::thread::sleep(poll);
    }
    let t_measure1 = monotonic_ns();
    let cpu1 = cpu_ns(service.pid()).context("reading the service's CPU time")?;
    let bench1 = cpu_ns(std::process::id()).context("reading this process's CPU time")?;
    let status = service.stop();
    drop(subscriber);
    drop(disp_svc);
    drop(publisher);
    drop(frame_svc);
    drop(node);
    if status.is_none_or(|s| !s.success()) {
        bail!("the service did not stop cleanly: {status:?}");
    }
    Ok(summarise(
        &sent,
        &received,
        (t_measure0, t_measure1),
        (cpu0, cpu1),
        (bench0, bench1),
    ))
}

fn summarise(
    sent: &[Sent],
    received: &[Received],
    (t0, t1): (u64, u64),
    (cpu0, cpu1): (CpuNs, CpuNs),
    (bench0, bench1): (CpuNs, CpuNs),
) -> Report {
    let measured: HashMap<u64, ()> = sent
        .iter()
        .filter(|s| s.measured)
        .map(|s| (s.source_stamp_ns, ()))
        .collect();
    let got: Vec<&Received> = received
        .iter()
        .filter(|r| measured.contains_key(&r.source_stamp_ns))
        .collect();
    let mut publish_ns: Vec<u64> = got
        .iter()
        .map(|r| r.publish_ns.saturating_sub(r.source_stamp_ns))
        .collect();
    let mut recv_ns: Vec<u64> = got
        .iter()
        .map(|r| r.recv_ns.saturating_sub(r.source_stamp_ns))
        .collect();
    publish_ns.sort_unstable();
    recv_ns.sort_unstable();
    let ms = |v: u64| v as f64 / 1e6;
    let pcts = |v: &[u64]| {
        [
            ms(percentile(v, 0.5)),
            ms(percentile(v, 0.99)),
            ms(v.last().copied().unwrap_or(0)),
        ]
    };
    let rate = |stamps: &[u64]| match (stamps.first(), stamps.last()) {
        (Some(a), Some(b)) if b > a => (stamps.len() - 1) as f64 / ((b - a) as f64 / 1e9),
        _ => f64::NAN,
    };
    let sent_stamps: Vec<u64> = sent
        .iter()
        .filter(|s| s.measured)
        .map(|s| s.source_stamp_ns)
        .collect();
    let recv_stamps: Vec<u64> = got.iter().map(|r| r.recv_ns).collect();
    let wall_ns = t1.saturating_sub(t0).max(1) as f64;
    let n_out = got.len().max(1) as f64;
    Report {
        sent: sent_stamps.len(),
        received: got.len(),
        window_s: wall_ns / 1e9,
        input_hz: rate(&sent_stamps),
        output_hz: rate(&recv_stamps),
        publish_latency_ms: pcts(&publish_ns),
        recv_latency_ms: pcts(&recv_ns),
        service_cpu_ms_per_map: cpu1.schedstat.saturating_sub(cpu0.schedstat) as f64 / 1e6 / n_out,
        service_cpu_stat_ms_per_map: cpu1.stat.saturating_sub(cpu0.stat) as f64 / 1e6 / n_out,
        service_cpu_pct: 100.0 * cpu1.schedstat.saturating_sub(cpu0.schedstat) as f64 / wall_ns,
        bench_cpu_pct: 100.0 * bench1.schedstat.saturating_sub(bench0.schedstat) as f64 / wall_ns,
    }
}

/// The value at quantile `p` of sorted `v` (nearest rank); 0 when empty.
fn percentile(v: &[u64], p: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    let idx = ((v.len() - 1) as f64 * p).round() as usize;
    v[idx.min(v.len() - 1)]
}

/// CPU time of process `pid` so far: the sum over its threads of the first field of
/// `/proc/PID/task/TID/schedstat` (ns on the CPU), and utime + stime of `/proc/PID/stat`.
fn cpu_ns(pid: u32) -> Result<CpuNs> {
    let dir = PathBuf::from(format!("/proc/{pid}/task"));
    let mut schedstat = 0u64;
    for entry in std::fs::read_dir(&dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = entry?.path().join("schedstat");
        // a thread may end between the listing and the read
        if let Ok(text) = std::fs::read_to_string(&path) {
            schedstat +=
                parse_schedstat(&text).with_context(|| format!("{}: {text:?}", path.display()))?;
        }
    }
    let path = format!("/proc/{pid}/stat");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {path}"))?;
    let ticks = parse_stat_ticks(&text).with_context(|| format!("{path}: {text:?}"))?;
    // USER_HZ is 100 on Linux's user ABI
    Ok(CpuNs {
        schedstat,
        stat: ticks * 10_000_000,
    })
}

/// The run time (first field, ns) of a `schedstat` line.
fn parse_schedstat(text: &str) -> Option<u64> {
    text.split_whitespace().next()?.parse().ok()
}

/// utime + stime (fields 14 and 15, clock ticks) of a `/proc/PID/stat` line, whose second
/// field (the command name in parentheses) may hold spaces.
fn parse_stat_ticks(text: &str) -> Option<u64> {
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3 (state): utime is field 14, stime 15
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// The three load averages of /proc/loadavg.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "unknown".to_string())
}

fn print_report(
    args: &Args,
    r: &Report,
    matcher: Option<MatcherTime>,
    load_before: &str,
    load_after: &str,
) -> Result<()> {
    let mode = if args.rate_hz > 0.0 {
        format!("{} Hz", args.rate_hz)
    } else {
        "as fast as it takes".to_string()
    };
    let dropped = r.sent.saturating_sub(r.received);
    let json = serde_json::json!({
        "mode": mode,
        "width": args.width,
        "height": args.height,
        "num_disparities": args.num_disparities,
        "threads": args.threads,
        "frames_in": r.sent,
        "maps_out": r.received,
        "dropped": dropped,
        "window_s": r.window_s,
        "input_hz": r.input_hz,
        "output_hz": r.output_hz,
        "latency_publish_ms_p50_p99_max": r.publish_latency_ms,
        "latency_received_ms_p50_p99_max": r.recv_latency_ms,
        "service_cpu_ms_per_map_schedstat": r.service_cpu_ms_per_map,
        "service_cpu_ms_per_map_stat": r.service_cpu_stat_ms_per_map,
        "service_cpu_pct": r.service_cpu_pct,
        "bench_cpu_pct": r.bench_cpu_pct,
        "matcher_in_process_wall_ms": matcher.map(|m| m.wall_ms),
        "matcher_in_process_cpu_ms": matcher.map(|m| m.cpu_ms),
        "loadavg_before": load_before,
        "loadavg_after": load_after,
    });
    let mut out = std::io::stdout().lock();
    writeln!(out, "{json}")?;
    let f = |v: f64| {
        if v.is_finite() {
            format!("{v:.1}")
        } else {
            "n/a".to_string()
        }
    };
    writeln!(
        out,
        "| mode | frames in | maps out | dropped | input Hz | output Hz | latency to publish p50 / p99 / max ms | latency to receive p50 / p99 / max ms | service CPU ms per map (schedstat / stat) | service CPU % | in-process matcher wall / CPU ms | load avg before → after |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    writeln!(
        out,
        "| {mode} | {} | {} | {dropped} | {} | {} | {} / {} / {} | {} / {} / {} | {} / {} | {} | {} | {load_before} → {load_after} |",
        r.sent,
        r.received,
        f(r.input_hz),
        f(r.output_hz),
        f(r.publish_latency_ms[0]),
        f(r.publish_latency_ms[1]),
        f(r.publish_latency_ms[2]),
        f(r.recv_latency_ms[0]),
        f(r.recv_latency_ms[1]),
        f(r.recv_latency_ms[2]),
        f(r.service_cpu_ms_per_map),
        f(r.service_cpu_stat_ms_per_map),
        f(r.service_cpu_pct),
        matcher.map_or("n/a".to_string(), |m| format!("{} / {}", f(m.wall_ms), f(m.cpu_ms))),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_fields_survive_a_command_name_with_spaces_and_parentheses() {
        let line =
            "1234 (a b) c) S 1 1234 1234 0 -1 4194560 100 0 0 0 250 37 0 0 20 0 3 0 99 0 0\n";
        assert_eq!(parse_stat_ticks(line), Some(287));
        assert_eq!(parse_stat_ticks("1234 (x) S 1"), None);
        assert_eq!(parse_schedstat("1157411 2000 7\n"), Some(1_157_411));
        assert_eq!(parse_schedstat(""), None);
    }

    #[test]
    fn this_process_has_cpu_time() {
        let mut x = 0u64;
        for i in 0..2_000_000u64 {
            x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(i));
        }
        let c = cpu_ns(std::process::id()).unwrap();
        assert!(c.schedstat > 0, "{c:?}");
    }

    #[test]
    fn only_measured_frames_count_and_missing_maps_are_dropped() {
        let sent: Vec<Sent> = (0..6)
            .map(|i| Sent {
                source_stamp_ns: 1_000_000_000 + i * 100_000_000,
                measured: i >= 2,
            })
            .collect();
        // maps for frames 1 (warm-up), 2, 3 and 5; frame 4 was skipped by the service
        let received: Vec<Received> = [1u64, 2, 3, 5]
            .iter()
            .map(|&i| {
                let s = 1_000_000_000 + i * 100_000_000;
                Received {
                    recv_ns: s + 20_000_000,
                    publish_ns: s + 19_000_000,
                    source_stamp_ns: s,
                }
            })
            .collect();
        let cpu = |ns| CpuNs {
            schedstat: ns,
            stat: ns,
        };
        let r = summarise(
            &sent,
            &received,
            (1_200_000_000, 1_600_000_000),
            (cpu(0), cpu(30_000_000)),
            (cpu(0), cpu(0)),
        );
        assert_eq!((r.sent, r.received), (4, 3));
        assert!((r.input_hz - 10.0).abs() < 1e-9, "{}", r.input_hz);
        // maps at 1.22, 1.32 and 1.52 s: 2 intervals over 0.3 s
        assert!((r.output_hz - 2.0 / 0.3).abs() < 1e-9, "{}", r.output_hz);
        assert_eq!(r.recv_latency_ms, [20.0, 20.0, 20.0]);
        assert_eq!(r.publish_latency_ms, [19.0, 19.0, 19.0]);
        assert!((r.service_cpu_ms_per_map - 10.0).abs() < 1e-9);
        assert!((r.service_cpu_pct - 7.5).abs() < 1e-9);
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(percentile(&v, 0.5), 51);
        assert_eq!(percentile(&v, 0.99), 99);
        assert_eq!(percentile(&[], 0.5), 0);
    }
}
