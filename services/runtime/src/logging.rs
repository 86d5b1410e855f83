//! Tracing, set up once per process.

use tracing_subscriber::EnvFilter;

/// Environment variable with the log filter (tracing `EnvFilter` syntax), default `info`.
pub const ENV_LOG: &str = "FREESPACE_LOG";

/// Sets up tracing on stderr for `service`. Safe to call twice (the second call is ignored).
/// iceoryx2's own log records arrive through the same subscriber at WARN and above.
pub fn init_tracing(service: &str) {
    let filter = EnvFilter::try_from_env(ENV_LOG).unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
    tracing::debug!(service, "tracing ready");
}
