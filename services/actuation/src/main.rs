//! `freespace-actuation`: the safety gate between the drive commands and the wheels.

use clap::Parser;
use service_runtime::{exit_code, init_tracing, load_section, ServiceArgs, ServiceContext};

/// Applies drive commands to the chair only while every safety condition holds; otherwise
/// ramps to a stop at the deceleration limit and reports why on `chair/state`.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    service: ServiceArgs,
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let cfg: actuation::service::ActuationConfig = load_section(&cli.service.config, "actuation")?;
    let mut ctx = ServiceContext::new(&cli.service, "actuation")?;
    actuation::service::run(&mut ctx, &cfg)
}

fn main() {
    let cli = Cli::parse();
    init_tracing("actuation");
    let result = run(&cli);
    if let Err(e) = &result {
        tracing::error!("actuation failed: {e:#}");
    }
    std::process::exit(exit_code(&result));
}
