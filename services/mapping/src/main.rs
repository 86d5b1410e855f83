//! `freespace-mapping`: the 2D distance map with its freespaces, from the disparity maps.

use clap::Parser;
use service_runtime::ServiceArgs;

/// Turns every disparity map on `stereo/disparity` into 3D points in the chair's frame, the
/// top-down grid and polar range scan, and the freespaces with their width and height, and
/// publishes them on `map/distance`.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() {
    let cli = Cli::parse();
    service_runtime::run_service::<mapping::service::MappingServiceConfig>(
        &cli.service,
        "mapping",
        "mapping",
        mapping::service::run,
    )
}
