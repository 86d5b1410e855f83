//! `joystick-emulator --port PATH`: the far end of the serial joystick link on a real (or
//! virtual) serial port. Reads frames, applies the contract of
//! `actuation::joystick_protocol`, and prints the two output voltages as JSON lines, one per
//! period (default 20 ms) and one whenever the neutral reason changes:
//!
//! ```text
//! {"t_ns":123,"v_speed":3.1,"v_steer":2.5,"neutral":false,"reason":"none","frames_ok":42,"bad_crc":0,"stalled":0,"garbage_bytes":0}
//! ```
//!
//! `t_ns` is nanoseconds since the emulator started (not CLOCK_MONOTONIC). It runs until killed, or until the
//! port or stdout fails.

use actuation::drivers::VoltageScale;
use anyhow::Context;
use clap::Parser;
use freespace_tests::joystick_emulator::{EmulatorConfig, JoystickEmulator, NeutralReason};
use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(about = "Emulates the serial joystick microcontroller and prints its output voltages")]
struct Args {
    /// serial device to read frames from
    #[arg(long)]
    port: String,
    /// baud rate
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// output voltage at neutral, V
    #[arg(long, default_value_t = 2.5)]
    neutral_v: f32,
    /// deflection from neutral at full scale, V
    #[arg(long, default_value_t = 1.2)]
    span_v: f32,
    /// period of the JSON lines, ms
    #[arg(long, default_value_t = 20)]
    period_ms: u64,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("joystick-emulator: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.span_v.is_finite() && args.span_v > 0.0 && args.span_v <= 1.4,
        "--span-v {} must be in (0, 1.4]",
        args.span_v
    );
    anyhow::ensure!(
        args.neutral_v.is_finite(),
        "--neutral-v {} must be finite",
        args.neutral_v
    );
    anyhow::ensure!(
        (1..=10_000).contains(&args.period_ms),
        "--period-ms {} must be in 1..=10000",
        args.period_ms
    );
    let period = Duration::from_millis(args.period_ms);
    let mut port = serialport::new(&args.port, args.baud)
        .timeout(period)
        .open()
        .with_context(|| format!("cannot open {}", args.port))?;
    let mut emulator = JoystickEmulator::new(EmulatorConfig {
        scale: VoltageScale {
            neutral_v: args.neutral_v,
            span_v: args.span_v,
        },
        ..EmulatorConfig::default()
    });
    let start = Instant::now();
    let now_ns = || u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut buf = [0u8; 256];
    let mut next_print = Duration::ZERO;
    let mut last_reason: Option<NeutralReason> = None;
    loop {
        match port.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => emulator.feed(&buf[..n], now_ns()),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::Interrupted | ErrorKind::WouldBlock
                ) => {}
            Err(e) => return Err(e).with_context(|| format!("read from {} failed", args.port)),
        }
        let now = now_ns();
        let o = emulator.output(now);
        let elapsed = start.elapsed();
        if elapsed < next_print && last_reason == Some(o.reason) {
            continue;
        }
        next_print = elapsed + period;
        last_reason = Some(o.reason);
        let c = emulator.counters();
        let line = serde_json::json!({
            "t_ns": now,
            "v_speed": o.v_speed,
            "v_steer": o.v_steer,
            "neutral": o.neutral,
            "reason": o.reason.as_str(),
            "frames_ok": c.frames_ok,
            "bad_crc": c.bad_crc,
            "stalled": c.stalled,
            "garbage_bytes": c.garbage_bytes,
        });
        if writeln!(out, "{line}").and_then(|()| out.flush()).is_err() {
            // stdout closed (the reader went away): nothing left to report to.
            return Ok(());
        }
    }
}
