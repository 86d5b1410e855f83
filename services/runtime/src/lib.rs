//! What every Freespace service shares: the run's iceoryx2 node, typed config sections,
//! the heartbeat, graceful shutdown, tracing, and exit codes.
//!
//! A service's `main` does: parse [`ServiceArgs`], [`init_tracing`], load its config
//! section with [`load_section`] (validated before anything starts), create a
//! [`ServiceContext`], run its loop calling [`ServiceContext::cycle`] (heartbeat +
//! signal check) at least every 40 ms, and map the result to an exit code with
//! [`exit_code`].

pub mod cleanup;
pub mod clock;
pub mod config;
pub mod context;
pub mod exit;
pub mod logging;

pub use clock::monotonic_ns;
pub use config::{load_section, ConfigError, Validate};
pub use context::{apply_qos, iox2_config, ContextError, ServiceArgs, ServiceContext};
pub use exit::{exit_code, EXIT_CONFIG, EXIT_OK, EXIT_RUNTIME};
pub use logging::init_tracing;
