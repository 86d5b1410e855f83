//! `freespace-stereo`: disparity maps from the stereo frames.

use clap::Parser;
use service_runtime::{exit_code, init_tracing, load_section, ServiceArgs, ServiceContext};

/// Matches every rectified stereo pair on `stereo/frame` with the thesis's SAD colour
/// matcher and publishes the disparity on `stereo/disparity`, written in place into shared
/// memory.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let cfg: stereo::service::StereoConfig = load_section(&cli.service.config, "stereo")?;
    let mut ctx = ServiceContext::new(&cli.service, "stereo")?;
    stereo::service::run(&mut ctx, &cfg)
}

fn main() {
    let cli = Cli::parse();
    init_tracing("stereo");
    let result = run(&cli);
    if let Err(e) = &result {
        tracing::error!("stereo failed: {e:#}");
    }
    std::process::exit(exit_code(&result));
}
