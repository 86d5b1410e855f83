//! `freespace-user-input`: publishes the head-movement commands on `input/head`.

use clap::Parser;
use service_runtime::ServiceArgs;

/// Reads the head sensor (scripted sim, serial microcontroller or CSV recording), turns the
/// voltages into head angles, command windows and proportional commands, and publishes them
/// at 50 Hz with the stream's quality (good, degraded, lost).
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() {
    let cli = Cli::parse();
    let config_path = cli.service.config.clone();
    service_runtime::run_service::<user_input::service::UserInputConfig>(
        &cli.service,
        "user-input",
        user_input::service::SECTION,
        |ctx, cfg| user_input::service::run(ctx, cfg, &config_path),
    )
}
