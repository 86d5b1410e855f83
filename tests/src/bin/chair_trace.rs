//! `chair-trace`: prints what a running closed loop does, for judging a scenario by eye:
//! every `--period-s` one line with the chair's odometry pose, applied speed and gate state
//! (`chair/state`) and the newest drive decision (`control/drive`: mode, reason, p_user).
//!
//!     freespace run --scenario exp4-1 --prefix P &
//!     chair-trace --prefix P --seconds 30

use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::*;
use ipc_types::{ChairState, DriveCommand, CHAIR_STATE, CONTROL_DRIVE};
use service_runtime::{iox2_config, open_topic};

#[derive(Debug, Parser)]
#[command(about = "Print the chair's pose and drive decisions of a running closed loop")]
struct Cli {
    /// The run's iceoryx2 prefix (`freespace run --prefix`).
    #[arg(long)]
    prefix: String,
    /// How long to trace, s.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// One line per this period, s.
    #[arg(long, default_value_t = 0.5)]
    period_s: f64,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let cfg = iox2_config(&cli.prefix)?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?;
    let chair = open_topic::<ChairState>(&node, &CHAIR_STATE)?;
    let chair_sub = chair.subscriber_builder().buffer_size(4).create()?;
    let drive = open_topic::<DriveCommand>(&node, &CONTROL_DRIVE)?;
    let drive_sub = drive.subscriber_builder().buffer_size(4).create()?;
    let start = Instant::now();
    let mut next = 0.0;
    let (mut last_chair, mut last_drive): (Option<ChairState>, Option<DriveCommand>) = (None, None);
    while start.elapsed().as_secs_f64() < cli.seconds {
        while let Some(s) = chair_sub.receive()? {
            last_chair = Some(*s);
        }
        while let Some(s) = drive_sub.receive()? {
            last_drive = Some(*s);
        }
        let t = start.elapsed().as_secs_f64();
        if t >= next {
            next = t + cli.period_s;
            if let Some(c) = last_chair {
                let d = last_drive.map_or(String::new(), |d| {
                    format!(
                        "mode {} reason {} cmd {:+.2} {:+.2} p_user {:.2} p_pass {:.2}",
                        d.mode, d.reason, d.speed_mps, d.yaw_rate_radps, d.p_user, d.p_pass
                    )
                });
                println!(
                    "{t:6.1} x {:+.2} y {:+.2} yaw {:+6.1} v {:+.2} w {:+.2} gate {} stop {} | {d}",
                    c.x_m,
                    c.y_m,
                    c.yaw_rad.to_degrees(),
                    c.applied_speed_mps,
                    c.applied_yaw_rate_radps,
                    c.gate_state,
                    c.stop_reason
                );
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}
