//! `freespace fault SERVICE KIND`: the launcher's side of fault injection.
//!
//! `crash`, `hang`, `term` and `resume` are signals to the service's process (SIGKILL,
//! SIGSTOP, SIGTERM, SIGCONT). `panic`, `garbage`, `slow` and `stale` need the service's
//! help: they go out as a [`FaultRequest`] on `fault/request`, which the service's runtime
//! hook (`service_runtime::faults`) carries out. Those are refused unless the run was
//! started with fault injection on (`[launcher] fault_injection = true` or
//! `freespace run --fault-injection`); only then are the children started with
//! `FREESPACE_FAULT_INJECTION=1` and listen for requests. `resume` also ends a
//! `garbage`, `slow` or `stale` fault.

use iceoryx2::prelude::*;
use ipc_types::{encode_name, FaultKind, FaultRequest, Header, FAULT_REQUEST};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use service_runtime::open_topic;

/// A fault request the launcher did not carry out.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FaultError {
    /// A service-assisted fault in a run without fault injection.
    #[error(
        "fault `{kind}` needs the service's help, and fault injection is off for this run; \
         start the run with `freespace run --fault-injection` or `[launcher] \
         fault_injection = true` (signal faults crash, hang, term and resume always work)"
    )]
    Disabled {
        /// the kind asked for
        kind: &'static str,
    },
    /// The signal could not be sent.
    #[error("signal {signal} to pid {pid} failed: {message}")]
    Signal {
        /// the signal
        signal: &'static str,
        /// the process
        pid: u32,
        /// the OS error
        message: String,
    },
    /// The request could not be published.
    #[error("fault/request not sent: {0}")]
    Publish(String),
}

/// Carries out fault requests for the executor.
pub struct FaultInjector {
    publisher: Option<iceoryx2::port::publisher::Publisher<ipc::Service, FaultRequest, ()>>,
    seq: u64,
}

impl std::fmt::Debug for FaultInjector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultInjector")
            .field("enabled", &self.enabled())
            .field("seq", &self.seq)
            .finish()
    }
}

impl FaultInjector {
    /// An injector; with `enabled` it publishes on `fault/request` of `node`'s run.
    pub fn new(node: &Node<ipc::Service>, enabled: bool) -> anyhow::Result<Self> {
        let publisher = if enabled {
            let topic = open_topic::<FaultRequest>(node, &FAULT_REQUEST)?;
            Some(
                topic
                    .publisher_builder()
                    .max_loaned_samples(FAULT_REQUEST.publisher_loaned)
                    .create()
                    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", FAULT_REQUEST.name))?,
            )
        } else {
            None
        };
        Ok(Self { publisher, seq: 0 })
    }

    /// Whether service-assisted faults are available.
    pub fn enabled(&self) -> bool {
        self.publisher.is_some()
    }

    /// Injects `kind` into the process `pid` of `service`; returns what was done.
    pub fn inject(
        &mut self,
        service: &str,
        pid: u32,
        kind: FaultKind,
        now_ns: u64,
    ) -> Result<String, FaultError> {
        let signal = match kind {
            FaultKind::Crash => Some(Signal::SIGKILL),
            FaultKind::Hang => Some(Signal::SIGSTOP),
            FaultKind::Resume => Some(Signal::SIGCONT),
            FaultKind::Term => Some(Signal::SIGTERM),
            FaultKind::Panic | FaultKind::Garbage | FaultKind::Slow | FaultKind::Stale => None,
        };
        if kind.needs_service() && !self.enabled() {
            return Err(FaultError::Disabled {
                kind: kind.as_str(),
            });
        }
        if let Some(signal) = signal {
            kill(Pid::from_raw(pid as i32), signal).map_err(|e| FaultError::Signal {
                signal: signal.as_str(),
                pid,
                message: e.to_string(),
            })?;
        }
        // `resume` also ends a service-assisted fault, when there can be one
        if kind.needs_service() || (kind == FaultKind::Resume && self.enabled()) {
            self.publish(service, pid, kind, now_ns)?;
        }
        Ok(format!(
            "{} injected into {service} (pid {pid})",
            kind.as_str()
        ))
    }

    fn publish(
        &mut self,
        service: &str,
        pid: u32,
        kind: FaultKind,
        now_ns: u64,
    ) -> Result<(), FaultError> {
        let Some(publisher) = &self.publisher else {
            return Err(FaultError::Disabled {
                kind: kind.as_str(),
            });
        };
        let req = FaultRequest {
            header: Header::new(self.seq, now_ns.max(1), 0),
            service: encode_name(service),
            pid,
            kind: kind as u32,
        };
        publisher
            .send_copy(req)
            .map_err(|e| FaultError::Publish(format!("{e:?}")))?;
        self.seq += 1;
        Ok(())
    }
}
