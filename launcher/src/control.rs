//! The client side of the launcher's control service (`freespace status`, `restart`,
//! `swap`, `fault`, `stop`), over iceoryx2 request-response.

use std::path::Path;
use std::time::Duration;

use iceoryx2::prelude::*;
use ipc_types::{
    encode_name, ControlKind, ControlRequest, ControlResponse, FaultKind, LAUNCHER_CONTROL,
    PATH_CAPACITY,
};
use service_runtime::{iox2_config, monotonic_ns};

use crate::run::{current_run_file, RunFile};

/// Talking to the launcher failed.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// No run file and no `--prefix`.
    #[error("no running launcher found ({path} does not exist); start one with `freespace run` or pass --prefix")]
    NoRun {
        /// the run file looked for
        path: String,
    },
    /// The run file is unreadable.
    #[error("run file {path}: {message}")]
    BadRunFile {
        /// the file
        path: String,
        /// why
        message: String,
    },
    /// The launcher's control service is not there.
    #[error("no launcher answers on prefix {prefix:?}: {message}")]
    NotRunning {
        /// the prefix
        prefix: String,
        /// iceoryx2's error
        message: String,
    },
    /// The launcher did not answer in time.
    #[error("the launcher on prefix {prefix:?} did not answer within {timeout_ms} ms")]
    Timeout {
        /// the prefix
        prefix: String,
        /// how long we waited
        timeout_ms: u64,
    },
    /// A path or name does not fit the request.
    #[error("{what} is too long ({len} bytes, at most {max})")]
    TooLong {
        /// what
        what: &'static str,
        /// its length
        len: usize,
        /// capacity
        max: usize,
    },
    /// iceoryx2 failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

/// The run file of the most recent run in `run_dir` (its prefix, pid and config).
pub fn read_run_file(run_dir: &Path) -> Result<RunFile, ControlError> {
    let path = current_run_file(run_dir);
    let text = std::fs::read_to_string(&path).map_err(|_| ControlError::NoRun {
        path: path.display().to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| ControlError::BadRunFile {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// The prefix of the most recent run in `run_dir`.
pub fn discover_prefix(run_dir: &Path) -> Result<String, ControlError> {
    read_run_file(run_dir).map(|run| run.prefix)
}

/// Builds a request.
pub fn build_request(
    kind: ControlKind,
    service: &str,
    fault: Option<FaultKind>,
    bin: Option<&Path>,
) -> Result<ControlRequest, ControlError> {
    if service.len() >= ipc_types::NAME_CAPACITY {
        return Err(ControlError::TooLong {
            what: "service name",
            len: service.len(),
            max: ipc_types::NAME_CAPACITY - 1,
        });
    }
    let bin_text = bin
        .map(|b| {
            std::path::absolute(b)
                .unwrap_or_else(|_| b.to_owned())
                .display()
                .to_string()
        })
        .unwrap_or_default();
    if bin_text.len() >= PATH_CAPACITY {
        return Err(ControlError::TooLong {
            what: "binary path",
            len: bin_text.len(),
            max: PATH_CAPACITY - 1,
        });
    }
    Ok(ControlRequest {
        kind: kind as u32,
        fault: fault.map_or(0, |f| f as u32),
        service: encode_name(service),
        bin_path: encode_name(&bin_text),
    })
}

/// Sends `req` to the launcher of `prefix` and waits for its answer.
pub fn send(
    prefix: &str,
    req: ControlRequest,
    timeout: Duration,
) -> Result<ControlResponse, ControlError> {
    let cfg = iox2_config(prefix).map_err(|e| ControlError::Ipc(e.to_string()))?;
    let node = NodeBuilder::new()
        .name(
            &"freespace-ctl"
                .try_into()
                .map_err(|e| ControlError::Ipc(format!("{e:?}")))?,
        )
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ControlError::Ipc(format!("create node: {e:?}")))?;
    let name: ServiceName = LAUNCHER_CONTROL
        .try_into()
        .map_err(|e| ControlError::Ipc(format!("{e:?}")))?;
    let svc = node
        .service_builder(&name)
        .request_response::<ControlRequest, ControlResponse>()
        .open()
        .map_err(|e| ControlError::NotRunning {
            prefix: prefix.to_owned(),
            message: format!("{e:?}"),
        })?;
    let client = svc
        .client_builder()
        .create()
        .map_err(|e| ControlError::Ipc(format!("create client: {e:?}")))?;
    let pending = client
        .send_copy(req)
        .map_err(|e| ControlError::Ipc(format!("send request: {e:?}")))?;
    let start = monotonic_ns();
    let timeout_ns = timeout.as_nanos() as u64;
    loop {
        match pending.receive() {
            Ok(Some(resp)) => return Ok(*resp),
            Ok(None) => {}
            Err(e) => return Err(ControlError::Ipc(format!("receive response: {e:?}"))),
        }
        if monotonic_ns().saturating_sub(start) > timeout_ns {
            return Err(ControlError::Timeout {
                prefix: prefix.to_owned(),
                timeout_ms: timeout_ns / 1_000_000,
            });
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}
