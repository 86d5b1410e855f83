//! `watchdog-timing`: how fast the chair stops when capture dies or hangs, and how fast
//! capture comes back, over real processes.
//!
//! Runs capture, actuation and the drive fixture under the launcher, waits until the chair
//! drives, then per trial injects a fault into capture (`freespace fault capture crash` =
//! SIGKILL, or `hang` = SIGSTOP) and reads from the events log (all stamps are
//! CLOCK_MONOTONIC): injection → the actuator's `stopping`; for crashes also injection →
//! the restarted capture's first frame, seen by a subscriber in this process. Prints JSON
//! lines per trial and a markdown table.

use std::time::Duration;

use clap::Parser;
use freespace_tests::{base_config, fixture_service, kind, mono_ns, TestRun};
use ipc_types::{StereoFrameHeader, STEREO_FRAME};
use service_runtime::{monotonic_ns, open_slice_topic};

#[derive(Debug, Parser)]
#[command(about = "Stop and restart times after capture faults")]
struct Cli {
    /// Trials per fault kind.
    #[arg(long, default_value_t = 20)]
    trials: usize,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let config = base_config(
        &fixture_service(&["--speed-mps", "0.3"], "required = false"),
        "restart_cap = 1000\nbackoff_initial_ms = 10\nbackoff_max_ms = 10",
    );
    let mut run = TestRun::start("wdt", &config, &[]);
    let node = freespace_tests::observer_node(&run.prefix);
    let svc = open_slice_topic::<u8, StereoFrameHeader>(&node, &STEREO_FRAME)?;
    let frames = svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;

    let mut stop_crash = Vec::new();
    let mut stop_hang = Vec::new();
    let mut first_frame = Vec::new();
    for fault in ["crash", "hang"] {
        for trial in 0..cli.trials {
            let from = run.events.len();
            run.wait_event(from, Duration::from_secs(30), |e| {
                kind(e) == "actuator_state" && e["state"] == "driving"
            });
            // let it drive a little
            std::thread::sleep(Duration::from_millis(400));
            let from = run.events.len();
            let (code, out) = run.ctl(&["fault", "capture", fault]);
            anyhow::ensure!(code == 0, "fault injection failed: {out}");
            let inj = run.wait_event(from, Duration::from_secs(5), |e| {
                kind(e) == "fault_injected"
            });
            let inj_ns = mono_ns(&run.events[inj]);
            let stop = run.wait_event(from, Duration::from_secs(5), |e| {
                kind(e) == "actuator_state" && e["state"] == "stopping"
            });
            let stop_ms = mono_ns(&run.events[stop]).saturating_sub(inj_ns) as f64 / 1e6;
            let mut frame_ms = None;
            if fault == "crash" {
                // the first frame of the restarted capture
                let start = monotonic_ns();
                while monotonic_ns() - start < 5_000_000_000 {
                    if let Ok(Some(s)) = frames.receive() {
                        let stamp = s.user_header().header.stamp_ns;
                        if stamp > inj_ns {
                            frame_ms = Some(monotonic_ns().saturating_sub(inj_ns) as f64 / 1e6);
                            break;
                        }
                    } else {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                stop_crash.push(stop_ms);
                if let Some(f) = frame_ms {
                    first_frame.push(f);
                }
            } else {
                stop_hang.push(stop_ms);
                // drain frames from before the hang
                while let Ok(Some(_)) = frames.receive() {}
            }
            println!(
                "{}",
                serde_json::json!({"fault": fault, "trial": trial, "stopping_ms": stop_ms, "first_frame_ms": frame_ms})
            );
        }
    }
    drop(frames);
    drop(svc);
    drop(node);
    run.stop(Duration::from_secs(10));
    for v in [&mut stop_crash, &mut stop_hang, &mut first_frame] {
        v.sort_by(f64::total_cmp);
    }
    let row = |name: &str, v: &[f64], target: &str| {
        format!(
            "| {name} | {:.1} ms | {:.1} ms | {} | {target} |\n",
            percentile(v, 0.5),
            v.last().copied().unwrap_or(f64::NAN),
            v.len()
        )
    };
    let mut table =
        String::from("| measure | p50 | max | trials | target |\n|---|---|---|---|---|\n");
    table += &row(
        "SIGKILL of capture → actuator `stopping`",
        &stop_crash,
        "≤ 100 ms",
    );
    table += &row(
        "SIGSTOP of capture → actuator `stopping`",
        &stop_hang,
        "≤ 300 ms",
    );
    table += &row(
        "SIGKILL of capture → first frame of the restarted capture",
        &first_frame,
        "≤ 1000 ms",
    );
    eprintln!("{table}");
    Ok(())
}
