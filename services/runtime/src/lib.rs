//! What every Freespace service shares: the run's iceoryx2 node, typed config sections,
//! the heartbeat, graceful shutdown, tracing, and exit codes.
//!
//! A service's `main` does: parse [`ServiceArgs`], [`init_tracing`], load its config
//! section with [`load_section`] (validated before anything starts), create a
//! [`ServiceContext`], run its loop calling [`ServiceContext::cycle`] (heartbeat +
//! signal check) at least every 40 ms, and map the result to an exit code with
//! [`exit_code`]. A panic anywhere in a service logs its message and location and aborts
//! the process at once ([`panic`]). Every sample a service publishes goes through
//! [`ServiceContext::tamper`] first: the [`faults`] hook, inert unless the run turned fault
//! injection on.

pub mod cleanup;
pub mod clock;
pub mod config;
pub mod context;
pub mod exit;
pub mod extends;
pub mod faults;
pub mod logging;
pub mod panic;

pub use clock::monotonic_ns;
pub use config::{load_section, ConfigError, Validate};
pub use context::{
    apply_qos, iox2_config, open_slice_topic, open_topic, ContextError, ServiceArgs, ServiceContext,
};
pub use exit::{exit_code, EXIT_CONFIG, EXIT_OK, EXIT_RUNTIME};
pub use logging::init_tracing;

/// Rate-limits a repeated log line (a stream of bad samples) to one a second, counting the
/// lines it held back so the one that goes out can say how many.
#[derive(Debug, Default)]
pub struct Throttle {
    last_ns: u64,
    held: u64,
}

impl Throttle {
    /// `Some(held back since the last line)` when a line may go out at `now_ns`.
    pub fn ready(&mut self, now_ns: u64) -> Option<u64> {
        if self.last_ns == 0 || now_ns.saturating_sub(self.last_ns) >= 1_000_000_000 {
            self.last_ns = now_ns;
            Some(std::mem::take(&mut self.held))
        } else {
            self.held += 1;
            None
        }
    }
}

/// The whole `main` of a service binary after argument parsing: tracing, the
/// abort-on-panic hook ([`panic::abort_on_panic`]: a panic ends the process at once, as a
/// crash does), the config section (validated before anything starts), the context, the
/// service's loop, and the exit code (0 clean, 1 runtime failure, 78 config error).
pub fn run_service<C: serde::de::DeserializeOwned + Validate>(
    args: &ServiceArgs,
    service: &str,
    section: &str,
    run: impl FnOnce(&mut ServiceContext, &C) -> anyhow::Result<()>,
) -> ! {
    init_tracing(service);
    panic::abort_on_panic(service);
    let result = (|| {
        let cfg: C = load_section(&args.config, section)?;
        let mut ctx = ServiceContext::new(args, service)?;
        run(&mut ctx, &cfg)
    })();
    if let Err(e) = &result {
        tracing::error!("{service} failed: {e:#}");
    }
    std::process::exit(exit_code(&result));
}
