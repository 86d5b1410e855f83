//! The service's iceoryx2 node, its heartbeat, and the shutdown check.

use std::fmt::Debug;
use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::Builder as PubSubBuilder;
use ipc_types::{encode_name, Header, Heartbeat, TopicQos, HEARTBEAT_PERIOD_NS, SYSTEM_HEARTBEAT};

use crate::clock::monotonic_ns;
use crate::faults::{FaultHook, Tamper};

/// Command-line arguments every service binary takes. The launcher passes `--config` and
/// sets the environment (`FREESPACE_IOX2_PREFIX`, `FREESPACE_SERVICE_NAME`).
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// The run's config file (the service reads its own section of it).
    #[arg(long, env = ipc_types::ENV_CONFIG, default_value = "config/freespace.toml")]
    pub config: PathBuf,
    /// The service's name as the launcher knows it (heartbeats, node name).
    #[arg(long, env = ipc_types::ENV_SERVICE_NAME)]
    pub name: Option<String>,
    /// iceoryx2 prefix of the run; every process of one run uses the same one.
    #[arg(long, env = ipc_types::ENV_IOX2_PREFIX, default_value = "freespace_")]
    pub prefix: String,
}

/// Setting up the service's IPC failed.
#[derive(Debug, thiserror::Error)]
pub enum ContextError {
    /// The prefix is not a valid iceoryx2 file name.
    #[error(
        "iceoryx2 prefix {prefix:?} is not a valid file name (letters, digits, '_', '-', '.')"
    )]
    BadPrefix {
        /// the prefix
        prefix: String,
    },
    /// The node name is too long or invalid.
    #[error("node name {name:?} is invalid: {message}")]
    BadName {
        /// the name
        name: String,
        /// why
        message: String,
    },
    /// iceoryx2 refused to create the node or a port.
    #[error("iceoryx2: {what}: {message}")]
    Ipc {
        /// what was being created
        what: String,
        /// iceoryx2's error
        message: String,
    },
}

impl ContextError {
    /// Wraps any iceoryx2 error with what was being done.
    pub fn ipc(what: impl Into<String>, e: impl Debug) -> Self {
        Self::Ipc {
            what: what.into(),
            message: format!("{e:?}"),
        }
    }
}

/// The iceoryx2 config of a run: the defaults with the run's own prefix, so two runs (or
/// parallel tests) never see each other.
pub fn iox2_config(prefix: &str) -> Result<Config, ContextError> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes()).map_err(|_| ContextError::BadPrefix {
        prefix: prefix.to_owned(),
    })?;
    Ok(cfg)
}

/// Applies a topic's sizing to a publish-subscribe builder. Safe overflow stays on: a slow
/// or dead subscriber never blocks a publisher.
pub fn apply_qos<P: Debug + ?Sized + IceoryxSend, H: Debug + ZeroCopySend>(
    builder: PubSubBuilder<P, H, ipc::Service>,
    qos: &TopicQos,
) -> PubSubBuilder<P, H, ipc::Service> {
    builder
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .subscriber_max_buffer_size(qos.subscriber_buffer)
        .subscriber_max_borrowed_samples(qos.subscriber_borrowed)
        .history_size(qos.history)
        .enable_safe_overflow(true)
        .max_nodes(32)
}

/// The port factory of a fixed-size topic.
pub type Topic<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// The port factory of a slice topic with a user header (the frame topics).
pub type SliceTopic<T, H> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [T], H>;

/// Opens (or creates) a fixed-size topic with its sizing from `ipc_types`.
pub fn open_topic<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    qos: &TopicQos,
) -> Result<Topic<T>, ContextError> {
    let name: ServiceName = qos
        .name
        .try_into()
        .map_err(|e| ContextError::ipc(format!("topic name {}", qos.name), e))?;
    apply_qos(node.service_builder(&name).publish_subscribe::<T>(), qos)
        .open_or_create()
        .map_err(|e| ContextError::ipc(format!("open {}", qos.name), e))
}

/// Opens (or creates) a slice topic with a user header (`stereo/frame`, `stereo/disparity`).
pub fn open_slice_topic<T: Debug + ZeroCopySend, H: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    qos: &TopicQos,
) -> Result<SliceTopic<T, H>, ContextError> {
    let name: ServiceName = qos
        .name
        .try_into()
        .map_err(|e| ContextError::ipc(format!("topic name {}", qos.name), e))?;
    apply_qos(
        node.service_builder(&name)
            .publish_subscribe::<[T]>()
            .user_header::<H>(),
        qos,
    )
    .open_or_create()
    .map_err(|e| ContextError::ipc(format!("open {}", qos.name), e))
}

/// A running service: its node, its heartbeat publisher, and the signal check.
pub struct ServiceContext {
    name: String,
    node: Node<ipc::Service>,
    heartbeat: iceoryx2::port::publisher::Publisher<ipc::Service, Heartbeat, ()>,
    heartbeat_seq: std::cell::Cell<u64>,
    last_beat_ns: std::cell::Cell<u64>,
    pid: u32,
    faults: FaultHook,
}

impl Debug for ServiceContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServiceContext")
            .field("name", &self.name)
            .field("heartbeat_seq", &self.heartbeat_seq.get())
            .finish_non_exhaustive()
    }
}

impl ServiceContext {
    /// Creates the node (cleaning up dead nodes of earlier instances) and the heartbeat
    /// publisher. `default_name` is used when the launcher gave no name.
    pub fn new(args: &ServiceArgs, default_name: &str) -> Result<Self, ContextError> {
        let name = args.name.clone().unwrap_or_else(|| default_name.to_owned());
        let cfg = iox2_config(&args.prefix)?;
        let node_name: NodeName = name
            .as_str()
            .try_into()
            .map_err(|e| ContextError::BadName {
                name: name.clone(),
                message: format!("{e:?}"),
            })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .create::<ipc::Service>()
            .map_err(|e| ContextError::ipc("create node", e))?;
        let service = open_topic::<Heartbeat>(&node, &SYSTEM_HEARTBEAT)?;
        let heartbeat = create_publisher_with_retry(&node, || {
            service
                .publisher_builder()
                .max_loaned_samples(SYSTEM_HEARTBEAT.publisher_loaned)
                .create()
        })
        .map_err(|e| ContextError::ipc("heartbeat publisher", e))?;
        let faults = FaultHook::new(&node, &name)?;
        // No heartbeat yet: the first one goes out from the service's loop, so "running"
        // means the loop cycles. Set-up time is covered by the launcher's startup grace.
        Ok(Self {
            name,
            node,
            heartbeat,
            heartbeat_seq: std::cell::Cell::new(0),
            last_beat_ns: std::cell::Cell::new(0),
            pid: std::process::id(),
            faults,
        })
    }

    /// The service's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The node, to open services and ports.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Sends a heartbeat now (the loop calls [`Self::cycle`], which beats when due).
    pub fn beat(&self, now_ns: u64) {
        let hb = Heartbeat {
            header: Header::new(self.heartbeat_seq.get(), now_ns.max(1), 0),
            service: encode_name(&self.name),
            pid: self.pid,
            reserved: 0,
        };
        match self.heartbeat.send_copy(hb) {
            Ok(_) => {
                self.heartbeat_seq.set(self.heartbeat_seq.get() + 1);
                self.last_beat_ns.set(now_ns);
            }
            Err(e) => tracing::warn!(error = ?e, "heartbeat not sent"),
        }
    }

    /// The fault-injection hook (inert unless the run turned fault injection on).
    pub fn faults(&self) -> &FaultHook {
        &self.faults
    }

    /// Passes a sample about to be published through the injected fault, if any (see
    /// [`crate::faults`]); call it on every sample right before sending.
    pub fn tamper<T: Tamper>(&self, msg: &mut T) {
        self.faults.tamper(msg);
    }

    /// One turn of the service loop: the fault hook, heartbeat when due, then sleep up to
    /// `sleep` (0 is fine) while watching for SIGTERM/SIGINT. Returns false when the
    /// service must stop.
    pub fn cycle(&self, sleep: Duration) -> bool {
        let slow = self.faults.poll();
        if !slow.is_zero() {
            std::thread::sleep(slow);
        }
        let now = monotonic_ns();
        if now.saturating_sub(self.last_beat_ns.get()) >= HEARTBEAT_PERIOD_NS / 2 {
            self.beat(now);
        }
        // Never sleep past the next heartbeat.
        let until_beat_ns = (self.last_beat_ns.get() + HEARTBEAT_PERIOD_NS / 2).saturating_sub(now);
        let sleep = sleep.min(Duration::from_nanos(until_beat_ns.max(1_000_000)));
        match self.node.wait(sleep) {
            Ok(()) => true,
            // Any handled signal ends the sleep early as an `Interrupt`, SIGCONT too (the
            // launcher's `resume` after a hang fault, a shell's `fg`). Only SIGINT and
            // SIGTERM stop the service: a zero-length wait reports them as a termination
            // request, and returns at once for any other signal.
            Err(NodeWaitFailure::Interrupt) => match self.node.wait(Duration::ZERO) {
                Ok(()) => {
                    tracing::debug!(service = %self.name, "woken by a signal that is no stop request");
                    true
                }
                Err(e) => {
                    tracing::info!(service = %self.name, reason = %e, "stopping");
                    false
                }
            },
            Err(e) => {
                tracing::info!(service = %self.name, reason = %e, "stopping");
                false
            }
        }
    }
}

/// Creates a port, retrying briefly when a dead predecessor still holds the slot (the
/// `ExceedsMaxSupported*` race after a crash): dead nodes are cleaned and it tries again.
pub fn create_publisher_with_retry<T, E: Debug>(
    node: &Node<ipc::Service>,
    mut create: impl FnMut() -> Result<T, E>,
) -> Result<T, E> {
    let mut attempt = 0;
    loop {
        match create() {
            Ok(p) => return Ok(p),
            Err(e) if attempt < 20 => {
                tracing::debug!(error = ?e, attempt, "port creation failed; cleaning dead nodes");
                let _ = node.try_cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(10));
                attempt += 1;
            }
            Err(e) => return Err(e),
        }
    }
}
