//! `freespace-estimation`: the drive decision, from the distance maps, the chair state and
//! the head commands.

use clap::Parser;
use service_runtime::ServiceArgs;

/// Tracks the freespaces of every distance map on `map/distance` with Bayesian filters,
/// reads the user's intention from `input/head`, and publishes the drive decision on
/// `control/drive`: one command per map, repeated at `rate_hz` between maps while the
/// inputs are fresh, a stop (reason `stale_inputs`) once the map's camera frame or
/// `chair/state` is older than the staleness limit or a chair state is bad, and a stop
/// (reason `head_lost`) once the head stream is broken for `head_timeout_ms` (in every mode
/// unless that is 0).
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() {
    let cli = Cli::parse();
    let config_path = cli.service.config.clone();
    service_runtime::run_service::<estimation::service::EstimationServiceConfig>(
        &cli.service,
        "estimation",
        estimation::service::SECTION,
        |ctx, cfg| estimation::service::run(ctx, cfg, &config_path),
    )
}
