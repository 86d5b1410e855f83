//! `freespace-mapping`: the 2D distance map with its freespaces, from the disparity maps.

use clap::Parser;
use service_runtime::{exit_code, init_tracing, load_section, ServiceArgs, ServiceContext};

/// Turns every disparity map on `stereo/disparity` into 3D points in the chair's frame, the
/// top-down grid and polar range scan, and the freespaces with their width and height, and
/// publishes them on `map/distance`.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let cfg: mapping::service::MappingServiceConfig = load_section(&cli.service.config, "mapping")?;
    let mut ctx = ServiceContext::new(&cli.service, "mapping")?;
    mapping::service::run(&mut ctx, &cfg)
}

fn main() {
    let cli = Cli::parse();
    init_tracing("mapping");
    let result = run(&cli);
    if let Err(e) = &result {
        tracing::error!("mapping failed: {e:#}");
    }
    std::process::exit(exit_code(&result));
}
