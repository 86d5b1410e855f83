//! `freespace-stereo`: disparity maps from the stereo frames.

use clap::Parser;
use service_runtime::ServiceArgs;

/// Matches every rectified stereo pair on `stereo/frame` with the thesis's SAD colour
/// matcher and publishes the disparity on `stereo/disparity`, written in place into shared
/// memory.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() {
    let cli = Cli::parse();
    service_runtime::run_service::<stereo::service::StereoConfig>(
        &cli.service,
        "stereo",
        "stereo",
        stereo::service::run,
    )
}
