//! Exit codes that tell a config error from a runtime failure.

use crate::config::ConfigError;

/// Clean exit (also after SIGTERM/SIGINT).
pub const EXIT_OK: i32 = 0;
/// A runtime failure (IPC, device, ...): restarting may help.
pub const EXIT_RUNTIME: i32 = 1;
/// The configuration is invalid (sysexits EX_CONFIG): restarting will not help.
pub const EXIT_CONFIG: i32 = 78;

/// Maps a service's result to its exit code, looking through the error chain for a
/// [`ConfigError`].
pub fn exit_code(result: &anyhow::Result<()>) -> i32 {
    match result {
        Ok(()) => EXIT_OK,
        Err(e) if e.chain().any(|c| c.downcast_ref::<ConfigError>().is_some()) => EXIT_CONFIG,
        Err(_) => EXIT_RUNTIME,
    }
}
