//! `freespace-actuation`: the safety gate between the drive commands and the wheels.

use clap::Parser;
use service_runtime::ServiceArgs;

/// Applies drive commands to the chair only while every safety condition holds; otherwise
/// ramps to a stop at the deceleration limit and reports why on `chair/state`.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() {
    let cli = Cli::parse();
    service_runtime::run_service::<actuation::service::ActuationConfig>(
        &cli.service,
        "actuation",
        "actuation",
        actuation::service::run,
    )
}
