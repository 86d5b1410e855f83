//! `freespace-capture`: publishes rectified stereo pairs on `stereo/frame`.

use clap::Parser;
use service_runtime::{exit_code, init_tracing, load_section, ServiceArgs, ServiceContext};

/// Publishes stereo pairs at the camera rate from a sim world, a PNG folder, or a V4L2
/// side-by-side camera, written in place into shared memory.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let cfg: capture::service::CaptureConfig = load_section(&cli.service.config, "capture")?;
    let mut ctx = ServiceContext::new(&cli.service, "capture")?;
    capture::service::run(&mut ctx, &cfg, &cli.service.config)
}

fn main() {
    let cli = Cli::parse();
    init_tracing("capture");
    let result = run(&cli);
    if let Err(e) = &result {
        tracing::error!("capture failed: {e:#}");
    }
    std::process::exit(exit_code(&result));
}
