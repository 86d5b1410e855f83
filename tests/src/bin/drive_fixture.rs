//! `drive-fixture`: a scripted stand-in for the estimation stage, for process tests only.
//!
//! It subscribes to `stereo/frame` and publishes `control/drive` at 30 Hz carrying the
//! newest frame's `source_stamp_ns`, so the actuator's staleness check sees the real chain:
//! a dead or hung capture makes the commands stale. It publishes nothing until the first
//! frame arrives. Switches make it misbehave on purpose (frozen source stamps, commands
//! over the limits, NaN garbage).

use std::time::Duration;

use clap::Parser;
use ipc_types::{
    DriveCommand, DriveMode, DriveReason, Header, StereoFrameHeader, CONTROL_DRIVE, STEREO_FRAME,
};
use service_runtime::{
    exit_code, init_tracing, monotonic_ns, open_slice_topic, open_topic, ServiceArgs,
    ServiceContext,
};

#[derive(Debug, Parser)]
#[command(about = "Scripted drive commands for process tests")]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
    /// Forward speed to command, m/s.
    #[arg(long, default_value_t = 0.4, allow_negative_numbers = true)]
    speed_mps: f32,
    /// Yaw rate to command, rad/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    yaw_rate_radps: f32,
    /// Command period, ms.
    #[arg(long, default_value_t = 33)]
    period_ms: u64,
    /// After this many seconds keep publishing, but with the source stamp frozen.
    #[arg(long)]
    freeze_source_after_s: Option<f64>,
    /// Every Nth command is garbage (NaN speed).
    #[arg(long)]
    garbage_every: Option<u64>,
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let ctx = ServiceContext::new(&cli.service, "drive-fixture")?;
    let node = ctx.node();
    let frame_svc = open_slice_topic::<u8, StereoFrameHeader>(node, &STEREO_FRAME)?;
    let frames = frame_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe stereo/frame: {e:?}"))?;
    let drive_svc = open_topic::<DriveCommand>(node, &CONTROL_DRIVE)?;
    let publisher = drive_svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("publish control/drive: {e:?}"))?;
    let start = monotonic_ns();
    let mut source_stamp_ns = 0u64;
    let mut seq = 0u64;
    loop {
        let now = monotonic_ns();
        let frozen = cli
            .freeze_source_after_s
            .is_some_and(|s| now.saturating_sub(start) as f64 * 1e-9 > s);
        while let Ok(Some(frame)) = frames.receive() {
            if !frozen && frame.user_header().validate(frame.payload().len()).is_ok() {
                source_stamp_ns = frame.user_header().header.source_stamp_ns;
            }
        }
        if source_stamp_ns != 0 {
            let garbage = cli.garbage_every.is_some_and(|n| n > 0 && seq % n == n - 1);
            let mut cmd = DriveCommand {
                header: Header::new(seq, now, source_stamp_ns.min(now)),
                mode: DriveMode::Auto as u32,
                speed_mps: if garbage { f32::NAN } else { cli.speed_mps },
                yaw_rate_radps: cli.yaw_rate_radps,
                p_user: 0.0,
                p_pass: 1.0,
                reason: DriveReason::Scripted as u32,
                ..DriveCommand::default()
            };
            ctx.tamper(&mut cmd);
            publisher
                .send_copy(cmd)
                .map_err(|e| anyhow::anyhow!("send command: {e:?}"))?;
            seq += 1;
        }
        if !ctx.cycle(Duration::from_millis(cli.period_ms)) {
            return Ok(());
        }
    }
}

fn main() {
    let cli = Cli::parse();
    init_tracing("drive-fixture");
    let result = run(&cli);
    if let Err(e) = &result {
        tracing::error!("drive-fixture failed: {e:#}");
    }
    std::process::exit(exit_code(&result));
}
