//! The launcher's lifecycle as a pure state machine: `(state, input, now) -> actions`.
//!
//! [`Supervisor::handle`] takes one [`Input`] (a report from the executor, a timer tick or an
//! operator request) and the current CLOCK_MONOTONIC time, updates the per-service state, and
//! returns the [`Action`]s the executor must carry out: spawn, signal, clean up stale iceoryx2
//! resources, publish `system/health`, write an event. It owns no process, clock or file, so
//! every transition is unit-tested below without a single child process.
//!
//! # Contract with the executor
//!
//! - Carry out the actions of one call in order. `PublishHealth`, when present, comes first
//!   and at most once, so the actuator learns of a death or hang before anything slow (a
//!   fork) happens; read [`Supervisor::health`] when executing it.
//! - Report every `Spawn` action with exactly one [`Input::Spawned`] or
//!   [`Input::SpawnFailed`], in the order of the `Spawn` actions of that service (the inputs
//!   carry no instance; the supervisor matches them to its queue of pending spawns).
//! - Report every reaped child with [`Input::Exited`], also after a `DeadNode`.
//! - Send [`Input::Tick`] at least at [`Supervisor::next_deadline_ns`] (and periodically).
//!
//! # Lifecycle of one service (the primary instance)
//!
//! | from | input | to | actions |
//! |---|---|---|---|
//! | (not started), stopped, failed | `Start` (only when not started), `RestartRequest` | spawning | `Spawn` |
//! | spawning | `Spawned` | starting | `ServiceStarted` (+ `ServiceRestarted` for a restart) |
//! | spawning | `SpawnFailed` | as an exit with failure | `SpawnFailed` event, see "exit" |
//! | starting | `Heartbeat` | running | - |
//! | starting | `Tick` at spawn + `startup_grace` | hung | `Kill`, `ServiceHung`, `PublishHealth` |
//! | running | `Tick` at last heartbeat + `heartbeat_deadline` | hung | `Kill`, `ServiceHung`, `PublishHealth` |
//! | running | `Heartbeat` with a repeated or regressing seq | hung | `Kill`, `ServiceHung`, `PublishHealth` |
//! | starting, running | `DeadNode` of its pid | hung | `Kill`, `DeadNode`, `PublishHealth` |
//! | starting, running | `RestartRequest` | restarting | `Term`, `Cont`, `RestartRequested`, `PublishHealth` |
//! | terminating | `Tick` at `Term` + `term_grace` | (same) | `Kill` |
//! | any live | `Exited` of its pid | see "exit" | `ServiceExited`, `PublishHealth` |
//! | restarting (backoff) | `Tick` at backoff expiry | spawning | `CleanupDeadNodes`, `Spawn` |
//!
//! Exit: after an operator restart, `CleanupDeadNodes` and `Spawn` at once (no backoff). Else
//! the policy decides: `always` restarts, `on-failure` restarts after a non-zero code, a
//! signal, or a kill by the supervisor (hang, frozen sequence, dead node, startup grace), and
//! otherwise stops (state `Stopped`); `never` marks the service `Failed`. A restart waits
//! `min(initial * factor^k, max)` where `k` is the number of restarts within the last
//! `restart_window_ms`; when that number has reached `restart_cap` the service is `Failed`
//! instead (`ServiceFailed`) and is not restarted again unless an operator asks.
//!
//! # Semantic choices
//!
//! - Hang checks use `>=`: a service is hung at the tick at which its heartbeat is exactly
//!   `heartbeat_deadline_ms` old; a backoff or kill deadline is due at the tick at/after it.
//!   [`Supervisor::next_deadline_ns`] returns exactly those instants.
//! - [`Supervisor::health`] applies the deadlines itself: a service whose deadline passed is
//!   reported `Hung` even before the `Tick` that kills it (any doubt means stop).
//! - `restarts` counts every new primary instance that replaced an earlier one: policy
//!   restarts (counted when decided, so it already shows while `Restarting`) and operator
//!   restarts. Operator restarts do not count toward `restart_cap`; an operator restart of a
//!   `Failed` service clears the window, and so does a successful swap (a new binary gets a
//!   fresh crash-loop budget).
//! - Every reaped process gets exactly one `CleanupDeadNodes`: at once when it exits, or,
//!   for a primary waiting for its backoff, right before the respawn (or at shutdown, or when
//!   a swap or operator restart ends the backoff).
//! - Every `Term` is followed by `Cont`, so a SIGSTOPped child still sees it; a child that
//!   was already sent `Kill` gets no `Term`.
//! - A `DeadNode` is reported `Hung` until its `Exited` arrives, and counts as a failure.
//! - A swap may start from any state except during shutdown or while another swap of the
//!   service is in progress (then `SwapFailed` says "rejected"). On the candidate's first
//!   heartbeat the candidate becomes the primary and whatever was primary is retired: a live
//!   instance gets `Term`, `Cont` and later `Kill`; a backoff is cancelled; a pending
//!   primary spawn is terminated when it arrives. `SwapDone.old_pid` is `None` when no old
//!   instance existed (the service was failed, stopped or not started). The primary keeps
//!   its normal lifecycle while the candidate starts.
//! - `Shutdown` marks every service not yet `Failed` as `Stopped` (a live one keeps its pid
//!   until reaped); a second `Shutdown` sends `Kill` to every child not yet killed.
//! - Inputs naming an unknown service index are ignored (no actions).
//! - The heartbeat fields of [`HealthEntry`] keep the last heartbeat accepted from any
//!   primary instance of the service, across restarts (0 when none ever came).

use std::collections::VecDeque;
use std::fmt;
use std::path::PathBuf;

use ipc_types::{
    ServiceHealth, ServiceState, HEARTBEAT_PERIOD_NS, MAX_SERVICES, NAME_CAPACITY, NS_PER_MS,
};
use serde::{Deserialize, Serialize};

/// Longest duration any policy field may hold: one day, in milliseconds.
pub const MAX_DURATION_MS: u64 = 24 * 60 * 60 * 1000;

/// Longest heartbeat deadline of a required service. The actuator must stop within 300 ms of
/// a hang; detection at the deadline plus the tick, the health message and the actuator's own
/// cycle must fit in that.
pub const MAX_REQUIRED_HEARTBEAT_DEADLINE_MS: u64 = 250;

/// When a service is restarted after its process ended.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// after every exit
    Always,
    /// after a non-zero exit code, a signal, or a kill by the supervisor
    OnFailure,
    /// never; the service is marked failed when its process ends
    Never,
}

/// Supervision policy of one service (the `[services.NAME.policy]` table of the config).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Policy {
    /// when to restart
    pub restart: RestartPolicy,
    /// backoff before the first restart in a window, ms
    pub backoff_initial_ms: u64,
    /// longest backoff, ms
    pub backoff_max_ms: u64,
    /// growth of the backoff per restart within the window (>= 1)
    pub backoff_factor: f64,
    /// most restarts within `restart_window_ms`; one more failure marks the service failed
    pub restart_cap: u32,
    /// window over which restarts are counted, ms
    pub restart_window_ms: u64,
    /// a running service whose last heartbeat is this old is hung, ms
    pub heartbeat_deadline_ms: u64,
    /// time from spawn to the first heartbeat before the service counts as hung, ms
    pub startup_grace_ms: u64,
    /// time between SIGTERM and SIGKILL when stopping a child, ms
    pub term_grace_ms: u64,
    /// the chair may not drive unless this service is running
    pub required: bool,
}

impl Default for Policy {
    fn default() -> Self {
        Self {
            restart: RestartPolicy::Always,
            backoff_initial_ms: 50,
            backoff_max_ms: 2000,
            backoff_factor: 2.0,
            restart_cap: 5,
            restart_window_ms: 60_000,
            heartbeat_deadline_ms: ipc_types::HEARTBEAT_DEADLINE_NS / NS_PER_MS,
            startup_grace_ms: 3000,
            term_grace_ms: 1000,
            required: true,
        }
    }
}

impl Policy {
    /// Every problem of this policy, each naming the service, the field and the value.
    pub fn validate(&self, service: &str) -> Vec<String> {
        let mut problems = Vec::new();
        let mut bad = |field: &str, value: String, rule: &str| {
            problems.push(format!(
                "service '{service}': policy.{field} = {value}: {rule}"
            ));
        };
        let durations = [
            ("backoff_initial_ms", self.backoff_initial_ms),
            ("backoff_max_ms", self.backoff_max_ms),
            ("restart_window_ms", self.restart_window_ms),
            ("heartbeat_deadline_ms", self.heartbeat_deadline_ms),
            ("startup_grace_ms", self.startup_grace_ms),
            ("term_grace_ms", self.term_grace_ms),
        ];
        for (field, value) in durations {
            if value > MAX_DURATION_MS {
                bad(
                    field,
                    value.to_string(),
                    &format!("must be at most {MAX_DURATION_MS} (one day)"),
                );
            }
        }
        if self.backoff_max_ms < self.backoff_initial_ms {
            bad(
                "backoff_max_ms",
                self.backoff_max_ms.to_string(),
                &format!(
                    "must be at least backoff_initial_ms ({})",
                    self.backoff_initial_ms
                ),
            );
        }
        if !(self.backoff_factor.is_finite() && self.backoff_factor >= 1.0) {
            bad(
                "backoff_factor",
                self.backoff_factor.to_string(),
                "must be a finite number >= 1",
            );
        }
        if self.restart_window_ms == 0 {
            bad("restart_window_ms", "0".into(), "must be at least 1");
        }
        let period_ms = HEARTBEAT_PERIOD_NS / NS_PER_MS;
        if self.heartbeat_deadline_ms <= period_ms {
            bad(
                "heartbeat_deadline_ms",
                self.heartbeat_deadline_ms.to_string(),
                &format!("must exceed the heartbeat period ({period_ms} ms)"),
            );
        }
        if self.required && self.heartbeat_deadline_ms > MAX_REQUIRED_HEARTBEAT_DEADLINE_MS {
            bad(
                "heartbeat_deadline_ms",
                self.heartbeat_deadline_ms.to_string(),
                &format!(
                    "must be at most {MAX_REQUIRED_HEARTBEAT_DEADLINE_MS} for a required \
                     service (the actuator stops within 300 ms of a hang)"
                ),
            );
        }
        if self.startup_grace_ms == 0 {
            bad("startup_grace_ms", "0".into(), "must be at least 1");
        }
        problems
    }

    /// Backoff before a restart when `k` restarts already happened within the window:
    /// `min(initial * factor^k, max)`, in nanoseconds.
    pub fn backoff_ns(&self, k: usize) -> u64 {
        let exponent = i32::try_from(k).unwrap_or(i32::MAX);
        let ms = self.backoff_initial_ms as f64 * self.backoff_factor.powi(exponent);
        let max_ms = self.backoff_max_ms;
        let ms = if ms.is_finite() && ms < max_ms as f64 {
            (ms.round() as u64).min(max_ms)
        } else {
            max_ms
        };
        ms_to_ns(ms)
    }

    fn heartbeat_deadline_ns(&self) -> u64 {
        ms_to_ns(self.heartbeat_deadline_ms)
    }

    fn startup_grace_ns(&self) -> u64 {
        ms_to_ns(self.startup_grace_ms)
    }

    fn term_grace_ns(&self) -> u64 {
        ms_to_ns(self.term_grace_ms)
    }

    fn restart_window_ns(&self) -> u64 {
        ms_to_ns(self.restart_window_ms)
    }
}

fn ms_to_ns(ms: u64) -> u64 {
    ms.saturating_mul(NS_PER_MS)
}

/// One supervised service as the config describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct ServiceSpec {
    /// name as the services know it (heartbeats, health)
    pub name: String,
    /// binary to run
    pub bin: PathBuf,
    /// supervision policy
    pub policy: Policy,
}

/// Every problem of a set of services: names empty, too long for the wire, or repeated; too
/// many services for `system/health`; and every policy problem.
pub fn validate_services(specs: &[ServiceSpec]) -> Vec<String> {
    let mut problems = Vec::new();
    if specs.len() > MAX_SERVICES {
        problems.push(format!(
            "services: {} configured, at most {MAX_SERVICES} fit in system/health",
            specs.len()
        ));
    }
    for (i, spec) in specs.iter().enumerate() {
        if spec.name.is_empty() {
            problems.push(format!("service #{i}: name is empty"));
        }
        if spec.name.len() >= NAME_CAPACITY {
            problems.push(format!(
                "service '{}': name is {} bytes, at most {} fit",
                spec.name,
                spec.name.len(),
                NAME_CAPACITY - 1
            ));
        }
        if specs[..i].iter().any(|s| s.name == spec.name) {
            problems.push(format!("service '{}': name is used twice", spec.name));
        }
        problems.extend(spec.policy.validate(&spec.name));
    }
    problems
}

/// How a child ended, as waitpid reports it.
#[derive(Serialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ExitStatusInfo {
    /// exited with this code
    Code(i32),
    /// killed by this signal
    Signal(i32),
}

impl ExitStatusInfo {
    /// Exit code 0.
    pub fn is_success(self) -> bool {
        self == Self::Code(0)
    }
}

impl fmt::Display for ExitStatusInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Code(c) => write!(f, "exit code {c}"),
            Self::Signal(s) => write!(f, "signal {s}"),
        }
    }
}

/// Which instance of a service a spawn is for.
#[derive(Serialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Instance {
    /// the instance the service's health describes
    Primary,
    /// a hot-swap candidate started next to the primary
    SwapCandidate,
}

/// A signal the executor sends to a child.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sig {
    /// SIGTERM
    Term,
    /// SIGKILL
    Kill,
    /// SIGSTOP
    Stop,
    /// SIGCONT
    Cont,
}

/// Something that happened, for the supervisor to act on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Input {
    /// start every service that was not started yet
    Start,
    /// the executor spawned the process of the oldest pending `Spawn` of this service
    Spawned {
        /// service index
        service: usize,
        /// process id of the child
        pid: u32,
    },
    /// the oldest pending `Spawn` of this service failed
    SpawnFailed {
        /// service index
        service: usize,
        /// why, for the events log
        error: String,
    },
    /// waitpid reaped a child
    Exited {
        /// service index
        service: usize,
        /// process id of the child
        pid: u32,
        /// how it ended
        status: ExitStatusInfo,
    },
    /// a heartbeat arrived
    Heartbeat {
        /// service index
        service: usize,
        /// process id of the sender
        pid: u32,
        /// heartbeat sequence number; must grow per process
        seq: u64,
    },
    /// periodic; checks deadlines and backoffs
    Tick,
    /// the executor itself did not run from `since_ns` for `stall_ns` (its loop came round
    /// that much late: the host paused the machine, say). A process cannot beat while the
    /// whole machine stands still, so every heartbeat and start-up clock that was running
    /// at `since_ns` is moved on by `stall_ns`: a stall is nobody's hang. A process that
    /// really hangs is still caught, `stall_ns` later.
    Stalled {
        /// when the executor last ran, CLOCK_MONOTONIC ns
        since_ns: u64,
        /// how long it did not, ns
        stall_ns: u64,
    },
    /// iceoryx2 reports the node of this process dead
    DeadNode {
        /// service index
        service: usize,
        /// process id of the node
        pid: u32,
    },
    /// the operator asks to restart a service
    RestartRequest {
        /// service index
        service: usize,
    },
    /// the operator asks to replace a service's binary
    SwapRequest {
        /// service index
        service: usize,
        /// the new binary
        bin: PathBuf,
    },
    /// stop everything
    Shutdown,
}

/// What the executor must do.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// start `bin` as an instance of the service; report with `Spawned` or `SpawnFailed`
    Spawn {
        /// service index
        service: usize,
        /// binary to run
        bin: PathBuf,
        /// which instance
        instance: Instance,
    },
    /// send a signal to a child
    Signal {
        /// service index
        service: usize,
        /// process id
        pid: u32,
        /// which signal
        signal: Sig,
    },
    /// remove the iceoryx2 resources of this dead process
    CleanupDeadNodes {
        /// service index
        service: usize,
        /// the dead process
        pid: u32,
    },
    /// publish `system/health` now
    PublishHealth,
    /// write this to the events log
    Event(SupervisorEvent),
}

/// Why a service was declared hung.
#[derive(Serialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum HangCause {
    /// the last heartbeat is older than `heartbeat_deadline_ms`
    HeartbeatDeadline,
    /// a heartbeat repeated or regressed the sequence number
    FrozenSequence,
    /// no heartbeat within `startup_grace_ms` of the spawn
    StartupGrace,
}

/// An entry of the events log (`event` is the snake_case variant name).
#[derive(Serialize, Clone, Debug, PartialEq)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SupervisorEvent {
    /// a process of the service was spawned (any instance)
    ServiceStarted {
        /// service index
        service: usize,
        /// process id
        pid: u32,
    },
    /// a process of the service was reaped
    ServiceExited {
        /// service index
        service: usize,
        /// process id
        pid: u32,
        /// how it ended
        status: ExitStatusInfo,
    },
    /// the primary instance was declared hung and is being killed
    ServiceHung {
        /// service index
        service: usize,
        /// process id
        pid: u32,
        /// time since its last heartbeat (since the spawn when none came), ms
        since_last_heartbeat_ms: u64,
        /// why
        cause: HangCause,
    },
    /// iceoryx2 reported the primary's node dead; it is being killed
    DeadNode {
        /// service index
        service: usize,
        /// process id
        pid: u32,
    },
    /// a spawn failed
    SpawnFailed {
        /// service index
        service: usize,
        /// which instance
        instance: Instance,
        /// the executor's error
        error: String,
    },
    /// a new primary replaced one that ended
    ServiceRestarted {
        /// service index
        service: usize,
        /// process id of the new instance
        pid: u32,
        /// restarts so far, this one included
        restarts: u32,
    },
    /// the operator asked for a restart
    RestartRequested {
        /// service index
        service: usize,
    },
    /// the service will not be restarted
    ServiceFailed {
        /// service index
        service: usize,
        /// why
        reason: String,
    },
    /// a hot swap began
    SwapStarted {
        /// service index
        service: usize,
        /// the new binary
        bin: PathBuf,
    },
    /// the new instance sent its first heartbeat and replaced the old one
    SwapDone {
        /// service index
        service: usize,
        /// the old primary (`None` when none was running)
        old_pid: Option<u32>,
        /// the new primary
        new_pid: u32,
    },
    /// a hot swap was rejected or the new instance failed; the old one keeps running
    SwapFailed {
        /// service index
        service: usize,
        /// why
        reason: String,
    },
    /// after `Shutdown`, every child was reaped
    AllStopped,
}

/// One service as `system/health` and `freespace status` show it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HealthEntry {
    /// service name
    pub name: String,
    /// lifecycle state
    pub state: ServiceState,
    /// the chair may not drive unless this service is running
    pub required: bool,
    /// process id of the primary instance, while one is alive
    pub pid: Option<u32>,
    /// restarts so far
    pub restarts: u32,
    /// supervisor time of the last accepted heartbeat (0: none)
    pub last_heartbeat_ns: u64,
    /// sequence number of the last accepted heartbeat
    pub heartbeat_seq: u64,
}

impl HealthEntry {
    /// The wire form for `system/health`.
    pub fn to_wire(&self) -> ServiceHealth {
        ServiceHealth {
            name: ipc_types::encode_name(&self.name),
            state: self.state as u32,
            required: u32::from(self.required),
            pid: self.pid.unwrap_or(0),
            restarts: self.restarts,
            last_heartbeat_ns: self.last_heartbeat_ns,
            heartbeat_seq: self.heartbeat_seq,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// internal state
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Beat {
    at_ns: u64,
    seq: u64,
}

/// Why the supervisor killed a process; every one counts as a failure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Fault {
    Hang(HangCause),
    DeadNode,
}

impl Fault {
    fn describe(self) -> &'static str {
        match self {
            Self::Hang(HangCause::HeartbeatDeadline) => "missed its heartbeat deadline",
            Self::Hang(HangCause::FrozenSequence) => "sent a frozen heartbeat sequence",
            Self::Hang(HangCause::StartupGrace) => "sent no heartbeat within its startup grace",
            Self::DeadNode => "was reported dead by iceoryx2",
        }
    }
}

/// One child process.
#[derive(Clone, Debug)]
struct Proc {
    pid: u32,
    spawned_ns: u64,
    beat: Option<Beat>,
    fault: Option<Fault>,
    /// SIGTERM sent; SIGKILL due at this time
    kill_at_ns: Option<u64>,
    kill_sent: bool,
}

impl Proc {
    fn new(pid: u32, now_ns: u64) -> Self {
        Self {
            pid,
            spawned_ns: now_ns,
            beat: None,
            fault: None,
            kill_at_ns: None,
            kill_sent: false,
        }
    }

    fn pending_kill_at(&self) -> Option<u64> {
        if self.kill_sent {
            None
        } else {
            self.kill_at_ns
        }
    }
}

/// What happens when the primary's process ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Intent {
    /// the restart policy decides
    Policy,
    /// the operator asked for a restart: respawn at once
    RestartNow,
    /// shutdown: stay stopped
    Stop,
}

/// How the primary's process ended, for [`Svc::primary_gone`].
#[derive(Debug)]
struct Ending {
    /// the reaped process (`None` when the spawn failed)
    dead_pid: Option<u32>,
    /// a non-zero code, a signal, a kill by the supervisor or a failed spawn
    failure: bool,
    intent: Intent,
    /// description for `ServiceFailed`
    what: String,
}

#[derive(Clone, Debug)]
enum Phase {
    /// never started
    Idle,
    /// `Spawn` emitted, waiting for `Spawned` or `SpawnFailed`
    Spawning { restart: bool },
    /// a process is alive
    Live { proc: Proc, intent: Intent },
    /// waiting for the restart backoff; the dead process's resources are not cleaned yet
    Backoff {
        until_ns: u64,
        dead_pid: Option<u32>,
    },
    /// will not be restarted
    Failed,
    /// stopped (shutdown, or a clean exit under `on-failure`)
    Stopped,
}

#[derive(Clone, Debug)]
struct Candidate {
    bin: PathBuf,
    proc: Option<Proc>,
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    instance: Instance,
    /// false once the spawn is no longer wanted (shutdown, replaced by a swap): the process
    /// is terminated as soon as it is reported
    wanted: bool,
}

#[derive(Clone, Debug)]
struct Svc {
    index: usize,
    spec: ServiceSpec,
    phase: Phase,
    candidate: Option<Candidate>,
    /// processes that are being stopped and whose exit only needs reaping
    retiring: Vec<Proc>,
    pending: VecDeque<Pending>,
    restarts: u32,
    /// times of the restarts counted toward the cap
    window: VecDeque<u64>,
    last_beat: Option<Beat>,
}

/// Collects the actions of one `handle` call.
#[derive(Debug, Default)]
struct Out {
    actions: Vec<Action>,
    publish: bool,
}

impl Out {
    fn event(&mut self, e: SupervisorEvent) {
        self.actions.push(Action::Event(e));
    }

    fn signal(&mut self, service: usize, pid: u32, signal: Sig) {
        self.actions.push(Action::Signal {
            service,
            pid,
            signal,
        });
    }

    fn cleanup(&mut self, service: usize, pid: Option<u32>) {
        if let Some(pid) = pid {
            self.actions.push(Action::CleanupDeadNodes { service, pid });
        }
    }

    fn finish(mut self) -> Vec<Action> {
        if self.publish {
            self.actions.insert(0, Action::PublishHealth);
        }
        self.actions
    }
}

/// The liveness deadline of a primary process.
#[derive(Clone, Copy, Debug)]
struct Watch {
    /// the last heartbeat, or the spawn when none came yet
    since_ns: u64,
    /// the process counts as hung from this time on
    expires_ns: u64,
    cause: HangCause,
}

/// The liveness deadline of a primary process; `None` while it is not watched (already
/// killed, being terminated, or no longer under its restart policy).
fn watch(policy: &Policy, proc: &Proc, intent: Intent) -> Option<Watch> {
    if intent != Intent::Policy || proc.fault.is_some() || proc.kill_at_ns.is_some() {
        return None;
    }
    let (since_ns, limit_ns, cause) = match proc.beat {
        None => (
            proc.spawned_ns,
            policy.startup_grace_ns(),
            HangCause::StartupGrace,
        ),
        Some(b) => (
            b.at_ns,
            policy.heartbeat_deadline_ns(),
            HangCause::HeartbeatDeadline,
        ),
    };
    Some(Watch {
        since_ns,
        expires_ns: since_ns.saturating_add(limit_ns),
        cause,
    })
}

fn kill(service: usize, proc: &mut Proc, out: &mut Out) {
    out.signal(service, proc.pid, Sig::Kill);
    proc.kill_sent = true;
}

impl Svc {
    fn new(index: usize, spec: ServiceSpec) -> Self {
        Self {
            index,
            spec,
            phase: Phase::Idle,
            candidate: None,
            retiring: Vec::new(),
            pending: VecDeque::new(),
            restarts: 0,
            window: VecDeque::new(),
            last_beat: None,
        }
    }

    fn policy(&self) -> &Policy {
        &self.spec.policy
    }

    /// SIGTERM + SIGCONT with a SIGKILL deadline, unless already done or killed.
    fn terminate(&self, proc: &mut Proc, now_ns: u64, out: &mut Out) {
        if proc.kill_sent || proc.kill_at_ns.is_some() {
            return;
        }
        out.signal(self.index, proc.pid, Sig::Term);
        out.signal(self.index, proc.pid, Sig::Cont);
        proc.kill_at_ns = Some(now_ns.saturating_add(self.policy().term_grace_ns()));
    }

    fn spawn_primary(&mut self, restart: bool, out: &mut Out) {
        self.pending.push_back(Pending {
            instance: Instance::Primary,
            wanted: true,
        });
        self.phase = Phase::Spawning { restart };
        out.actions.push(Action::Spawn {
            service: self.index,
            bin: self.spec.bin.clone(),
            instance: Instance::Primary,
        });
    }

    fn unwant_pending_primary(&mut self) {
        if let Some(p) = self
            .pending
            .iter_mut()
            .find(|p| p.wanted && p.instance == Instance::Primary)
        {
            p.wanted = false;
        }
    }

    fn fail(&mut self, reason: String, out: &mut Out) {
        self.phase = Phase::Failed;
        out.event(SupervisorEvent::ServiceFailed {
            service: self.index,
            reason,
        });
    }

    /// The primary's process ended (or never started): decide what comes next.
    fn primary_gone(&mut self, end: Ending, now_ns: u64, shutting_down: bool, out: &mut Out) {
        let Ending {
            dead_pid,
            failure,
            intent,
            what,
        } = end;
        out.publish = true;
        let intent = if shutting_down { Intent::Stop } else { intent };
        match intent {
            Intent::Stop => {
                out.cleanup(self.index, dead_pid);
                self.phase = Phase::Stopped;
            }
            Intent::RestartNow => {
                out.cleanup(self.index, dead_pid);
                self.restarts = self.restarts.saturating_add(1);
                self.spawn_primary(true, out);
            }
            Intent::Policy => {
                let restart = match self.policy().restart {
                    RestartPolicy::Always => true,
                    RestartPolicy::OnFailure => failure,
                    RestartPolicy::Never => false,
                };
                if !restart {
                    out.cleanup(self.index, dead_pid);
                    if self.policy().restart == RestartPolicy::Never {
                        self.fail(format!("{what}; restart policy is never"), out);
                    } else {
                        self.phase = Phase::Stopped;
                    }
                    return;
                }
                let window_ns = self.policy().restart_window_ns();
                while self
                    .window
                    .front()
                    .is_some_and(|&t| t.saturating_add(window_ns) <= now_ns)
                {
                    self.window.pop_front();
                }
                let cap = self.policy().restart_cap;
                if self.window.len() >= cap as usize {
                    out.cleanup(self.index, dead_pid);
                    let reason = format!(
                        "{what}; restart cap reached ({cap} restarts within {} ms)",
                        self.policy().restart_window_ms
                    );
                    self.fail(reason, out);
                    return;
                }
                let delay_ns = self.policy().backoff_ns(self.window.len());
                self.window.push_back(now_ns);
                self.restarts = self.restarts.saturating_add(1);
                self.phase = Phase::Backoff {
                    until_ns: now_ns.saturating_add(delay_ns),
                    dead_pid,
                };
            }
        }
    }

    fn on_start(&mut self, out: &mut Out) {
        if matches!(self.phase, Phase::Idle) {
            self.spawn_primary(false, out);
        }
    }

    fn on_spawned(&mut self, pid: u32, now_ns: u64, out: &mut Out) {
        out.event(SupervisorEvent::ServiceStarted {
            service: self.index,
            pid,
        });
        let mut proc = Proc::new(pid, now_ns);
        let Some(pending) = self.pending.pop_front() else {
            // a spawn nobody asked for: do not let it run unsupervised
            kill(self.index, &mut proc, out);
            self.retiring.push(proc);
            return;
        };
        let wanted = pending.wanted
            && match pending.instance {
                Instance::Primary => matches!(self.phase, Phase::Spawning { .. }),
                Instance::SwapCandidate => {
                    self.candidate.as_ref().is_some_and(|c| c.proc.is_none())
                }
            };
        if !wanted {
            self.terminate(&mut proc, now_ns, out);
            self.retiring.push(proc);
            return;
        }
        match pending.instance {
            Instance::Primary => {
                if matches!(self.phase, Phase::Spawning { restart: true }) {
                    out.event(SupervisorEvent::ServiceRestarted {
                        service: self.index,
                        pid,
                        restarts: self.restarts,
                    });
                }
                self.phase = Phase::Live {
                    proc,
                    intent: Intent::Policy,
                };
            }
            Instance::SwapCandidate => {
                if let Some(c) = self.candidate.as_mut() {
                    c.proc = Some(proc);
                }
            }
        }
    }

    fn on_spawn_failed(&mut self, error: String, now_ns: u64, shutting_down: bool, out: &mut Out) {
        let Some(pending) = self.pending.pop_front() else {
            return;
        };
        out.event(SupervisorEvent::SpawnFailed {
            service: self.index,
            instance: pending.instance,
            error: error.clone(),
        });
        if !pending.wanted {
            return;
        }
        match pending.instance {
            Instance::Primary => {
                if matches!(self.phase, Phase::Spawning { .. }) {
                    let end = Ending {
                        dead_pid: None,
                        failure: true,
                        intent: Intent::Policy,
                        what: format!("spawn failed: {error}"),
                    };
                    self.primary_gone(end, now_ns, shutting_down, out);
                }
            }
            Instance::SwapCandidate => {
                if self.candidate.as_ref().is_some_and(|c| c.proc.is_none()) {
                    self.candidate = None;
                    out.event(SupervisorEvent::SwapFailed {
                        service: self.index,
                        reason: format!("the new binary did not start: {error}"),
                    });
                }
            }
        }
    }

    fn on_exited(
        &mut self,
        pid: u32,
        status: ExitStatusInfo,
        now_ns: u64,
        shutting_down: bool,
        out: &mut Out,
    ) {
        let exited = SupervisorEvent::ServiceExited {
            service: self.index,
            pid,
            status,
        };
        if let Phase::Live { proc, intent } = &self.phase {
            if proc.pid == pid {
                out.event(exited);
                let failure = proc.fault.is_some() || !status.is_success();
                let what = match proc.fault {
                    Some(f) => format!("pid {pid} {} and was killed ({status})", f.describe()),
                    None => format!("pid {pid} ended with {status}"),
                };
                let end = Ending {
                    dead_pid: Some(pid),
                    failure,
                    intent: *intent,
                    what,
                };
                self.primary_gone(end, now_ns, shutting_down, out);
                return;
            }
        }
        let is_candidate = self
            .candidate
            .as_ref()
            .and_then(|c| c.proc.as_ref())
            .is_some_and(|p| p.pid == pid);
        if is_candidate {
            out.event(exited);
            out.cleanup(self.index, Some(pid));
            self.candidate = None;
            out.event(SupervisorEvent::SwapFailed {
                service: self.index,
                reason: format!(
                    "the new instance (pid {pid}) ended with {status} before its first heartbeat"
                ),
            });
            return;
        }
        if let Some(i) = self.retiring.iter().position(|p| p.pid == pid) {
            self.retiring.remove(i);
            out.event(exited);
            out.cleanup(self.index, Some(pid));
        }
        // anything else: an unknown or already reaped pid; nothing to disturb
    }

    fn on_heartbeat(
        &mut self,
        pid: u32,
        seq: u64,
        now_ns: u64,
        shutting_down: bool,
        out: &mut Out,
    ) {
        let index = self.index;
        if let Phase::Live { proc, intent } = &mut self.phase {
            if proc.pid == pid {
                if proc.fault.is_some() {
                    return;
                }
                match proc.beat {
                    Some(last) if seq <= last.seq => {
                        if *intent == Intent::Policy && !shutting_down {
                            proc.fault = Some(Fault::Hang(HangCause::FrozenSequence));
                            kill(index, proc, out);
                            out.event(SupervisorEvent::ServiceHung {
                                service: index,
                                pid,
                                since_last_heartbeat_ms: now_ns.saturating_sub(last.at_ns)
                                    / NS_PER_MS,
                                cause: HangCause::FrozenSequence,
                            });
                            out.publish = true;
                        }
                    }
                    _ => {
                        let beat = Beat { at_ns: now_ns, seq };
                        proc.beat = Some(beat);
                        self.last_beat = Some(beat);
                    }
                }
                return;
            }
        }
        let is_candidate = self
            .candidate
            .as_ref()
            .and_then(|c| c.proc.as_ref())
            .is_some_and(|p| p.pid == pid);
        if is_candidate {
            self.promote_candidate(Beat { at_ns: now_ns, seq }, now_ns, out);
        }
    }

    /// The swap candidate sent its first heartbeat: it becomes the primary.
    fn promote_candidate(&mut self, beat: Beat, now_ns: u64, out: &mut Out) {
        let Some(Candidate {
            bin,
            proc: Some(mut proc),
        }) = self.candidate.take()
        else {
            return;
        };
        proc.beat = Some(beat);
        self.last_beat = Some(beat);
        let new_pid = proc.pid;
        let old = std::mem::replace(
            &mut self.phase,
            Phase::Live {
                proc,
                intent: Intent::Policy,
            },
        );
        let old_pid = match old {
            Phase::Live { mut proc, .. } => {
                self.terminate(&mut proc, now_ns, out);
                let pid = proc.pid;
                self.retiring.push(proc);
                Some(pid)
            }
            Phase::Backoff { dead_pid, .. } => {
                out.cleanup(self.index, dead_pid);
                dead_pid
            }
            Phase::Spawning { .. } => {
                self.unwant_pending_primary();
                None
            }
            Phase::Idle | Phase::Failed | Phase::Stopped => None,
        };
        self.spec.bin = bin;
        self.window.clear();
        out.event(SupervisorEvent::SwapDone {
            service: self.index,
            old_pid,
            new_pid,
        });
        out.publish = true;
    }

    fn on_stalled(&mut self, since_ns: u64, stall_ns: u64) {
        let credit = |proc: &mut Proc| match &mut proc.beat {
            Some(b) if b.at_ns <= since_ns => b.at_ns = b.at_ns.saturating_add(stall_ns),
            Some(_) => {}
            None if proc.spawned_ns <= since_ns => {
                proc.spawned_ns = proc.spawned_ns.saturating_add(stall_ns)
            }
            None => {}
        };
        if let Phase::Live { proc, .. } = &mut self.phase {
            credit(proc);
        }
        if let Some(proc) = self.candidate.as_mut().and_then(|c| c.proc.as_mut()) {
            credit(proc);
        }
    }

    fn on_tick(&mut self, now_ns: u64, shutting_down: bool, out: &mut Out) {
        let index = self.index;
        if let Phase::Backoff { until_ns, dead_pid } = self.phase {
            if !shutting_down && now_ns >= until_ns {
                out.cleanup(index, dead_pid);
                self.spawn_primary(true, out);
            }
        }
        let grace_ns = self.policy().startup_grace_ns();
        if let Phase::Live { proc, intent } = &mut self.phase {
            if let Some(w) = watch(&self.spec.policy, proc, *intent) {
                if now_ns >= w.expires_ns {
                    proc.fault = Some(Fault::Hang(w.cause));
                    kill(index, proc, out);
                    out.event(SupervisorEvent::ServiceHung {
                        service: index,
                        pid: proc.pid,
                        since_last_heartbeat_ms: now_ns.saturating_sub(w.since_ns) / NS_PER_MS,
                        cause: w.cause,
                    });
                    out.publish = true;
                }
            }
        }
        let candidate_timed_out = self
            .candidate
            .as_ref()
            .and_then(|c| c.proc.as_ref())
            .is_some_and(|p| p.beat.is_none() && now_ns >= p.spawned_ns.saturating_add(grace_ns));
        if candidate_timed_out {
            if let Some(mut proc) = self.candidate.take().and_then(|c| c.proc) {
                kill(index, &mut proc, out);
                out.event(SupervisorEvent::SwapFailed {
                    service: index,
                    reason: format!(
                        "the new instance (pid {}) sent no heartbeat within {} ms",
                        proc.pid,
                        self.policy().startup_grace_ms
                    ),
                });
                self.retiring.push(proc);
            }
        }
        for proc in self.procs_mut() {
            if proc.pending_kill_at().is_some_and(|t| now_ns >= t) {
                kill(index, proc, out);
            }
        }
    }

    fn procs_mut(&mut self) -> impl Iterator<Item = &mut Proc> {
        let primary = match &mut self.phase {
            Phase::Live { proc, .. } => Some(proc),
            _ => None,
        };
        let candidate = self.candidate.as_mut().and_then(|c| c.proc.as_mut());
        primary
            .into_iter()
            .chain(candidate)
            .chain(self.retiring.iter_mut())
    }

    fn procs(&self) -> impl Iterator<Item = &Proc> {
        let primary = match &self.phase {
            Phase::Live { proc, .. } => Some(proc),
            _ => None,
        };
        let candidate = self.candidate.as_ref().and_then(|c| c.proc.as_ref());
        primary
            .into_iter()
            .chain(candidate)
            .chain(self.retiring.iter())
    }

    fn on_dead_node(&mut self, pid: u32, out: &mut Out) {
        let index = self.index;
        if let Phase::Live { proc, .. } = &mut self.phase {
            if proc.pid == pid {
                if proc.fault.is_none() {
                    proc.fault = Some(Fault::DeadNode);
                    out.event(SupervisorEvent::DeadNode {
                        service: index,
                        pid,
                    });
                    out.publish = true;
                }
                if !proc.kill_sent {
                    kill(index, proc, out);
                }
                return;
            }
        }
        let is_candidate = self
            .candidate
            .as_ref()
            .and_then(|c| c.proc.as_ref())
            .is_some_and(|p| p.pid == pid);
        if is_candidate {
            if let Some(mut proc) = self.candidate.take().and_then(|c| c.proc) {
                kill(index, &mut proc, out);
                self.retiring.push(proc);
                out.event(SupervisorEvent::SwapFailed {
                    service: index,
                    reason: format!(
                        "the new instance's node (pid {pid}) died before its first heartbeat"
                    ),
                });
            }
            return;
        }
        if let Some(proc) = self.retiring.iter_mut().find(|p| p.pid == pid) {
            if !proc.kill_sent {
                kill(index, proc, out);
            }
        }
    }

    fn on_restart_request(&mut self, now_ns: u64, out: &mut Out) {
        out.event(SupervisorEvent::RestartRequested {
            service: self.index,
        });
        match std::mem::replace(&mut self.phase, Phase::Idle) {
            Phase::Live { mut proc, .. } => {
                self.terminate(&mut proc, now_ns, out);
                self.phase = Phase::Live {
                    proc,
                    intent: Intent::RestartNow,
                };
                out.publish = true;
            }
            Phase::Backoff { dead_pid, .. } => {
                // the restart was counted when the backoff began
                out.cleanup(self.index, dead_pid);
                self.spawn_primary(true, out);
            }
            Phase::Failed | Phase::Stopped => {
                self.window.clear();
                self.restarts = self.restarts.saturating_add(1);
                self.spawn_primary(true, out);
            }
            Phase::Idle => self.spawn_primary(false, out),
            spawning @ Phase::Spawning { .. } => {
                // a fresh instance is already on its way
                self.phase = spawning;
            }
        }
    }

    fn on_swap_request(&mut self, bin: PathBuf, shutting_down: bool, out: &mut Out) {
        let rejected = if shutting_down {
            Some("rejected: the run is shutting down")
        } else if self.candidate.is_some() {
            Some("rejected: a swap of this service is already in progress")
        } else {
            None
        };
        if let Some(reason) = rejected {
            out.event(SupervisorEvent::SwapFailed {
                service: self.index,
                reason: reason.into(),
            });
            return;
        }
        out.event(SupervisorEvent::SwapStarted {
            service: self.index,
            bin: bin.clone(),
        });
        self.pending.push_back(Pending {
            instance: Instance::SwapCandidate,
            wanted: true,
        });
        out.actions.push(Action::Spawn {
            service: self.index,
            bin: bin.clone(),
            instance: Instance::SwapCandidate,
        });
        self.candidate = Some(Candidate { bin, proc: None });
    }

    fn on_shutdown(&mut self, now_ns: u64, out: &mut Out) {
        for p in &mut self.pending {
            p.wanted = false;
        }
        match std::mem::replace(&mut self.phase, Phase::Stopped) {
            Phase::Live { mut proc, .. } => {
                self.terminate(&mut proc, now_ns, out);
                self.phase = Phase::Live {
                    proc,
                    intent: Intent::Stop,
                };
            }
            Phase::Backoff { dead_pid, .. } => out.cleanup(self.index, dead_pid),
            Phase::Failed => self.phase = Phase::Failed,
            Phase::Idle | Phase::Spawning { .. } | Phase::Stopped => {}
        }
        if let Some(c) = self.candidate.take() {
            if let Some(mut proc) = c.proc {
                self.terminate(&mut proc, now_ns, out);
                self.retiring.push(proc);
            }
            out.event(SupervisorEvent::SwapFailed {
                service: self.index,
                reason: "the run is shutting down".into(),
            });
        }
    }

    fn kill_all(&mut self, out: &mut Out) {
        let index = self.index;
        for proc in self.procs_mut() {
            if !proc.kill_sent {
                kill(index, proc, out);
            }
        }
    }

    fn next_deadline_ns(&self, shutting_down: bool) -> Option<u64> {
        let mut next: Option<u64> = None;
        let mut consider = |t: u64| next = Some(next.map_or(t, |n| n.min(t)));
        match &self.phase {
            Phase::Backoff { until_ns, .. } if !shutting_down => consider(*until_ns),
            Phase::Live { proc, intent } => {
                if let Some(w) = watch(self.policy(), proc, *intent) {
                    consider(w.expires_ns);
                }
            }
            _ => {}
        }
        if let Some(p) = self.candidate.as_ref().and_then(|c| c.proc.as_ref()) {
            if p.beat.is_none() {
                consider(
                    p.spawned_ns
                        .saturating_add(self.policy().startup_grace_ns()),
                );
            }
        }
        for t in self.procs().filter_map(Proc::pending_kill_at) {
            consider(t);
        }
        next
    }

    fn is_quiet(&self) -> bool {
        self.procs().next().is_none() && self.pending.is_empty()
    }

    fn health(&self, now_ns: u64) -> HealthEntry {
        let policy = self.policy();
        let (state, pid) = match &self.phase {
            Phase::Idle | Phase::Stopped => (ServiceState::Stopped, None),
            Phase::Spawning { .. } => (ServiceState::Starting, None),
            Phase::Backoff { .. } => (ServiceState::Restarting, None),
            Phase::Failed => (ServiceState::Failed, None),
            Phase::Live { proc, intent } => {
                let expired = watch(policy, proc, *intent).is_some_and(|w| now_ns >= w.expires_ns);
                let state = if proc.fault.is_some() || expired {
                    ServiceState::Hung
                } else {
                    match (intent, proc.beat) {
                        (Intent::Stop, _) => ServiceState::Stopped,
                        (Intent::RestartNow, _) => ServiceState::Restarting,
                        (Intent::Policy, None) => ServiceState::Starting,
                        (Intent::Policy, Some(_)) => ServiceState::Running,
                    }
                };
                (state, Some(proc.pid))
            }
        };
        HealthEntry {
            name: self.spec.name.clone(),
            state,
            required: policy.required,
            pid,
            restarts: self.restarts,
            last_heartbeat_ns: self.last_beat.map_or(0, |b| b.at_ns),
            heartbeat_seq: self.last_beat.map_or(0, |b| b.seq),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// the supervisor
// ---------------------------------------------------------------------------------------------

/// The launcher's lifecycle state machine over every service of a run.
#[derive(Clone, Debug)]
pub struct Supervisor {
    services: Vec<Svc>,
    shutting_down: bool,
    all_stopped_sent: bool,
}

impl Supervisor {
    /// A supervisor for these services, none started yet. Check them with
    /// [`validate_services`] first.
    pub fn new(services: Vec<ServiceSpec>) -> Self {
        Self {
            services: services
                .into_iter()
                .enumerate()
                .map(|(i, spec)| Svc::new(i, spec))
                .collect(),
            shutting_down: false,
            all_stopped_sent: false,
        }
    }

    /// Applies one input at `now_ns` (CLOCK_MONOTONIC) and returns what the executor must do,
    /// in order.
    pub fn handle(&mut self, input: Input, now_ns: u64) -> Vec<Action> {
        let mut out = Out::default();
        let shutting_down = self.shutting_down;
        match input {
            Input::Start => {
                if !shutting_down {
                    for s in &mut self.services {
                        s.on_start(&mut out);
                    }
                }
            }
            Input::Spawned { service, pid } => {
                if let Some(s) = self.services.get_mut(service) {
                    s.on_spawned(pid, now_ns, &mut out);
                }
            }
            Input::SpawnFailed { service, error } => {
                if let Some(s) = self.services.get_mut(service) {
                    s.on_spawn_failed(error, now_ns, shutting_down, &mut out);
                }
            }
            Input::Exited {
                service,
                pid,
                status,
            } => {
                if let Some(s) = self.services.get_mut(service) {
                    s.on_exited(pid, status, now_ns, shutting_down, &mut out);
                }
            }
            Input::Heartbeat { service, pid, seq } => {
                if let Some(s) = self.services.get_mut(service) {
                    s.on_heartbeat(pid, seq, now_ns, shutting_down, &mut out);
                }
            }
            Input::Tick => {
                for s in &mut self.services {
                    s.on_tick(now_ns, shutting_down, &mut out);
                }
            }
            Input::Stalled { since_ns, stall_ns } => {
                for s in &mut self.services {
                    s.on_stalled(since_ns, stall_ns);
                }
            }
            Input::DeadNode { service, pid } => {
                if let Some(s) = self.services.get_mut(service) {
                    s.on_dead_node(pid, &mut out);
                }
            }
            Input::RestartRequest { service } => {
                if let Some(s) = self.services.get_mut(service) {
                    if !shutting_down {
                        s.on_restart_request(now_ns, &mut out);
                    }
                }
            }
            Input::SwapRequest { service, bin } => {
                if let Some(s) = self.services.get_mut(service) {
                    s.on_swap_request(bin, shutting_down, &mut out);
                }
            }
            Input::Shutdown => {
                if shutting_down {
                    for s in &mut self.services {
                        s.kill_all(&mut out);
                    }
                } else {
                    self.shutting_down = true;
                    for s in &mut self.services {
                        s.on_shutdown(now_ns, &mut out);
                    }
                    out.publish = true;
                }
            }
        }
        if self.shutting_down && !self.all_stopped_sent && self.is_finished() {
            self.all_stopped_sent = true;
            out.event(SupervisorEvent::AllStopped);
        }
        out.finish()
    }

    /// Every service as `system/health` shows it at `now_ns`.
    pub fn health(&self, now_ns: u64) -> Vec<HealthEntry> {
        self.services.iter().map(|s| s.health(now_ns)).collect()
    }

    /// True after `Shutdown` once every child was reaped and no spawn is outstanding.
    pub fn is_finished(&self) -> bool {
        self.shutting_down && self.services.iter().all(Svc::is_quiet)
    }

    /// True after `Shutdown`.
    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down
    }

    /// The earliest time at which a `Tick` would change anything: a backoff expiry, a
    /// heartbeat or startup deadline, a SIGKILL deadline. `None` when no timer runs.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        self.services
            .iter()
            .filter_map(|s| s.next_deadline_ns(self.shutting_down))
            .min()
    }

    /// Index of the service called `name`.
    pub fn service_index(&self, name: &str) -> Option<usize> {
        self.services.iter().position(|s| s.spec.name == name)
    }

    /// The spec of a service as it is now (after a swap, `bin` is the new binary).
    pub fn spec(&self, service: usize) -> Option<&ServiceSpec> {
        self.services.get(service).map(|s| &s.spec)
    }

    /// Number of services.
    pub fn len(&self) -> usize {
        self.services.len()
    }

    /// True when there are no services.
    pub fn is_empty(&self) -> bool {
        self.services.is_empty()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use std::collections::{BTreeMap, BTreeSet};

    use super::*;
    use ExitStatusInfo::{Code, Signal};
    use ServiceState::{Failed, Hung, Restarting, Running, Starting, Stopped};

    const MS: u64 = NS_PER_MS;

    fn spec(name: &str, policy: Policy) -> ServiceSpec {
        ServiceSpec {
            name: name.into(),
            bin: PathBuf::from(format!("/bin/{name}")),
            policy,
        }
    }

    fn events(actions: &[Action]) -> Vec<SupervisorEvent> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Event(e) => Some(e.clone()),
                _ => None,
            })
            .collect()
    }

    fn signals(actions: &[Action]) -> Vec<(u32, Sig)> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Signal { pid, signal, .. } => Some((*pid, *signal)),
                _ => None,
            })
            .collect()
    }

    fn spawns(actions: &[Action]) -> Vec<(usize, PathBuf, Instance)> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Spawn {
                    service,
                    bin,
                    instance,
                } => Some((*service, bin.clone(), *instance)),
                _ => None,
            })
            .collect()
    }

    fn cleanups(actions: &[Action]) -> Vec<u32> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::CleanupDeadNodes { pid, .. } => Some(*pid),
                _ => None,
            })
            .collect()
    }

    fn publishes(actions: &[Action]) -> bool {
        actions.first() == Some(&Action::PublishHealth)
    }

    fn touches(actions: &[Action], service: usize) -> bool {
        actions.iter().any(|a| match a {
            Action::Spawn { service: s, .. }
            | Action::Signal { service: s, .. }
            | Action::CleanupDeadNodes { service: s, .. } => *s == service,
            Action::Event(e) => {
                serde_json::to_value(e)
                    .ok()
                    .and_then(|v| v.get("service").and_then(|s| s.as_u64()))
                    == Some(service as u64)
            }
            Action::PublishHealth => false,
        })
    }

    /// A supervisor, a fake clock and per-pid heartbeat counters.
    struct Rig {
        sup: Supervisor,
        now: u64,
        seq: BTreeMap<u32, u64>,
    }

    impl Rig {
        fn new(policies: &[Policy]) -> Self {
            let specs = policies
                .iter()
                .enumerate()
                .map(|(i, p)| spec(&format!("svc{i}"), p.clone()))
                .collect();
            Self {
                sup: Supervisor::new(specs),
                now: 0,
                seq: BTreeMap::new(),
            }
        }

        fn at_ms(&mut self, ms: u64) -> &mut Self {
            self.now = ms * MS;
            self
        }

        fn send(&mut self, input: Input) -> Vec<Action> {
            self.sup.handle(input, self.now)
        }

        fn tick(&mut self) -> Vec<Action> {
            self.send(Input::Tick)
        }

        fn beat(&mut self, service: usize, pid: u32) -> Vec<Action> {
            let seq = self.seq.entry(pid).or_insert(0);
            *seq += 1;
            let seq = *seq;
            self.send(Input::Heartbeat { service, pid, seq })
        }

        fn spawned(&mut self, service: usize, pid: u32) -> Vec<Action> {
            self.send(Input::Spawned { service, pid })
        }

        fn exit(&mut self, service: usize, pid: u32, status: ExitStatusInfo) -> Vec<Action> {
            self.send(Input::Exited {
                service,
                pid,
                status,
            })
        }

        fn state(&self, service: usize) -> ServiceState {
            self.sup.health(self.now)[service].state
        }

        fn entry(&self, service: usize) -> HealthEntry {
            self.sup.health(self.now)[service].clone()
        }

        /// Starts everything; service `i` gets pid `100 * (i + 1)` and one heartbeat.
        fn run_all(&mut self) {
            let actions = self.send(Input::Start);
            for (service, _, _) in spawns(&actions) {
                let pid = 100 * (service as u32 + 1);
                self.spawned(service, pid);
                self.beat(service, pid);
            }
        }

        /// Crashes `pid` now, lets the backoff run out and brings the service back with
        /// `new_pid`. Returns the backoff in ms.
        fn crash_and_restart(&mut self, service: usize, pid: u32, new_pid: u32) -> u64 {
            let a = self.exit(service, pid, Code(1));
            assert!(publishes(&a), "{a:?}");
            assert!(spawns(&a).is_empty() && cleanups(&a).is_empty(), "{a:?}");
            assert_eq!(self.state(service), Restarting);
            let until = self.sup.next_deadline_ns().expect("a backoff runs");
            let delay_ns = until - self.now;
            self.now = until - 1;
            assert!(self.tick().is_empty());
            self.now = until;
            let bin = self
                .sup
                .spec(service)
                .map(|s| s.bin.clone())
                .expect("service");
            assert_eq!(
                self.tick(),
                vec![
                    Action::CleanupDeadNodes { service, pid },
                    Action::Spawn {
                        service,
                        bin,
                        instance: Instance::Primary
                    }
                ]
            );
            assert_eq!(self.state(service), Starting);
            let restarts = self.entry(service).restarts;
            assert_eq!(
                events(&self.spawned(service, new_pid)),
                vec![
                    SupervisorEvent::ServiceStarted {
                        service,
                        pid: new_pid
                    },
                    SupervisorEvent::ServiceRestarted {
                        service,
                        pid: new_pid,
                        restarts
                    }
                ]
            );
            self.beat(service, new_pid);
            assert_eq!(self.state(service), Running);
            delay_ns / MS
        }
    }

    // ----- policy ------------------------------------------------------------------------

    #[test]
    fn policy_defaults_and_strict_toml() {
        let p: Policy = toml::from_str("").unwrap();
        assert_eq!(p, Policy::default());
        assert_eq!(
            (
                p.restart,
                p.backoff_initial_ms,
                p.backoff_max_ms,
                p.backoff_factor
            ),
            (RestartPolicy::Always, 50, 2000, 2.0)
        );
        assert_eq!(
            (p.restart_cap, p.restart_window_ms, p.heartbeat_deadline_ms),
            (5, 60_000, 150)
        );
        assert_eq!(
            (p.startup_grace_ms, p.term_grace_ms, p.required),
            (3000, 1000, true)
        );
        for (text, policy) in [
            ("always", RestartPolicy::Always),
            ("on-failure", RestartPolicy::OnFailure),
            ("never", RestartPolicy::Never),
        ] {
            let p: Policy =
                toml::from_str(&format!("restart = \"{text}\"\nrestart_cap = 3")).unwrap();
            assert_eq!(
                (p.restart, p.restart_cap, p.backoff_initial_ms),
                (policy, 3, 50)
            );
        }
        assert!(toml::from_str::<Policy>("restart_kap = 3").is_err());
        assert!(toml::from_str::<Policy>("restart = \"on_failure\"").is_err());
        assert!(toml::from_str::<Policy>("restart = \"sometimes\"").is_err());
    }

    #[test]
    fn validate_reports_every_problem_with_service_field_and_value() {
        assert!(Policy::default().validate("capture").is_empty());
        let bad = Policy {
            backoff_initial_ms: 500,
            backoff_max_ms: 100,
            backoff_factor: f64::NAN,
            restart_window_ms: 0,
            heartbeat_deadline_ms: 40,
            startup_grace_ms: 0,
            term_grace_ms: MAX_DURATION_MS + 1,
            ..Policy::default()
        };
        let problems = bad.validate("capture");
        assert_eq!(problems.len(), 6, "{problems:#?}");
        for needle in [
            "policy.backoff_max_ms = 100:",
            "policy.backoff_factor = NaN:",
            "policy.restart_window_ms = 0:",
            "policy.heartbeat_deadline_ms = 40:",
            "policy.startup_grace_ms = 0:",
            "policy.term_grace_ms = 86400001:",
        ] {
            assert!(
                problems
                    .iter()
                    .any(|p| p.starts_with("service 'capture': ") && p.contains(needle)),
                "{needle} missing in {problems:#?}"
            );
        }
        let shrinking = Policy {
            backoff_factor: 0.5,
            ..Policy::default()
        };
        assert_eq!(shrinking.validate("x").len(), 1);
        let slow = Policy {
            heartbeat_deadline_ms: 400,
            ..Policy::default()
        };
        assert_eq!(
            slow.validate("x").len(),
            1,
            "a required service must stop the chair in time"
        );
        let optional = Policy {
            required: false,
            ..slow
        };
        assert!(optional.validate("x").is_empty());
    }

    #[test]
    fn validate_services_checks_names_and_count() {
        let p = Policy::default;
        let specs = vec![
            spec("capture", p()),
            spec("capture", p()),
            spec("", p()),
            spec(&"x".repeat(NAME_CAPACITY), p()),
            spec(
                "stereo",
                Policy {
                    restart_window_ms: 0,
                    ..p()
                },
            ),
        ];
        let problems = validate_services(&specs);
        assert_eq!(problems.len(), 4, "{problems:#?}");
        assert!(problems
            .iter()
            .any(|s| s.contains("'capture': name is used twice")));
        assert!(problems.iter().any(|s| s.contains("#2: name is empty")));
        assert!(problems.iter().any(|s| s.contains("32 bytes, at most 31")));
        assert!(problems
            .iter()
            .any(|s| s.contains("'stereo': policy.restart_window_ms")));
        let many: Vec<_> = (0..=MAX_SERVICES)
            .map(|i| spec(&format!("s{i}"), p()))
            .collect();
        assert_eq!(validate_services(&many).len(), 1);
        assert!(validate_services(&many[..MAX_SERVICES]).is_empty());
    }

    #[test]
    fn backoff_is_exponential_and_capped() {
        let p = Policy::default();
        let ms: Vec<u64> = (0..8).map(|k| p.backoff_ns(k) / MS).collect();
        assert_eq!(ms, [50, 100, 200, 400, 800, 1600, 2000, 2000]);
        assert_eq!(p.backoff_ns(10_000), 2000 * MS);
        assert_eq!(p.backoff_ns(usize::MAX), 2000 * MS);
        let p = Policy {
            backoff_factor: 1.5,
            backoff_initial_ms: 10,
            ..Policy::default()
        };
        let ms: Vec<u64> = (0..4).map(|k| p.backoff_ns(k) / MS).collect();
        assert_eq!(ms, [10, 15, 23, 34]);
        let flat = Policy {
            backoff_factor: 1.0,
            ..Policy::default()
        };
        assert_eq!(flat.backoff_ns(7), 50 * MS);
    }

    // ----- start, heartbeat, health ---------------------------------------------------

    #[test]
    fn start_spawns_every_service_and_heartbeats_make_it_running() {
        let optional = Policy {
            required: false,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[Policy::default(), optional]);
        let h = rig.sup.health(0);
        assert_eq!(h.len(), 2);
        assert_eq!(
            (h[0].name.as_str(), h[0].state, h[0].pid),
            ("svc0", Stopped, None)
        );
        assert_eq!(rig.sup.next_deadline_ns(), None);
        assert!(!rig.sup.is_finished());

        rig.at_ms(5);
        let a = rig.send(Input::Start);
        assert_eq!(
            spawns(&a),
            vec![
                (0, PathBuf::from("/bin/svc0"), Instance::Primary),
                (1, PathBuf::from("/bin/svc1"), Instance::Primary)
            ]
        );
        assert_eq!(a.len(), 2, "no health publish, no events: {a:?}");
        assert_eq!((rig.state(0), rig.entry(0).pid), (Starting, None));
        assert!(
            rig.send(Input::Start).is_empty(),
            "a second Start starts nothing"
        );

        assert_eq!(
            rig.spawned(0, 100),
            vec![Action::Event(SupervisorEvent::ServiceStarted {
                service: 0,
                pid: 100
            })]
        );
        rig.spawned(1, 200);
        assert_eq!((rig.state(0), rig.entry(0).pid), (Starting, Some(100)));
        assert_eq!(rig.sup.next_deadline_ns(), Some(3005 * MS), "startup grace");

        rig.at_ms(20);
        assert!(rig.beat(0, 100).is_empty());
        assert_eq!(rig.state(0), Running);
        assert_eq!(rig.state(1), Starting);
        assert_eq!(
            rig.sup.next_deadline_ns(),
            Some(170 * MS),
            "heartbeat deadline"
        );
        rig.at_ms(30);
        rig.beat(0, 100);
        assert_eq!(
            rig.entry(0),
            HealthEntry {
                name: "svc0".into(),
                state: Running,
                required: true,
                pid: Some(100),
                restarts: 0,
                last_heartbeat_ns: 30 * MS,
                heartbeat_seq: 2,
            }
        );
        assert!(!rig.entry(1).required);
        assert_eq!(rig.sup.service_index("svc1"), Some(1));
        assert_eq!(rig.sup.service_index("nope"), None);
        assert_eq!(rig.sup.len(), 2);

        let wire = rig.entry(0).to_wire();
        assert_eq!(ipc_types::decode_name("name", &wire.name), Ok("svc0"));
        assert_eq!(
            (wire.state, wire.required, wire.pid, wire.heartbeat_seq),
            (Running as u32, 1, 100, 2)
        );
        assert_eq!(rig.entry(1).to_wire().required, 0);
    }

    #[test]
    fn heartbeats_in_time_keep_a_service_running() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        for t in (40..5000).step_by(40) {
            rig.at_ms(t);
            assert!(rig.beat(0, 100).is_empty());
            assert!(rig.tick().is_empty(), "at {t} ms");
        }
        assert_eq!(rig.state(0), Running);
    }

    #[test]
    fn inputs_for_unknown_services_are_ignored() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        for input in [
            Input::Spawned { service: 7, pid: 1 },
            Input::SpawnFailed {
                service: 7,
                error: "x".into(),
            },
            Input::Exited {
                service: 7,
                pid: 100,
                status: Code(1),
            },
            Input::Heartbeat {
                service: 7,
                pid: 100,
                seq: 9,
            },
            Input::DeadNode {
                service: 7,
                pid: 100,
            },
            Input::RestartRequest { service: 7 },
            Input::SwapRequest {
                service: 7,
                bin: "/x".into(),
            },
        ] {
            assert!(rig.send(input).is_empty());
        }
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(100)));
    }

    // ----- exits and restarts ----------------------------------------------------------

    #[test]
    fn crashes_restart_with_exponential_backoff_until_the_cap() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        let mut pid = 100;
        for (k, expected_ms) in [50, 100, 200, 400, 800].into_iter().enumerate() {
            assert_eq!(
                rig.crash_and_restart(0, pid, pid + 1),
                expected_ms,
                "restart {k}"
            );
            assert_eq!(rig.entry(0).restarts, k as u32 + 1);
            pid += 1;
        }
        // the sixth failure within the window exceeds the cap of 5
        let a = rig.exit(0, pid, Signal(11));
        assert!(publishes(&a));
        assert_eq!(
            cleanups(&a),
            vec![pid],
            "no restart follows, so clean up at once"
        );
        assert!(spawns(&a).is_empty());
        let failed = events(&a);
        assert!(
            matches!(
                &failed[..],
                [SupervisorEvent::ServiceExited { status: Signal(11), .. }, SupervisorEvent::ServiceFailed { reason, .. }]
                    if reason.contains("restart cap reached (5 restarts within 60000 ms)")
            ),
            "{failed:?}"
        );
        assert_eq!(
            (rig.state(0), rig.entry(0).pid, rig.entry(0).restarts),
            (Failed, None, 5)
        );
        assert_eq!(rig.sup.next_deadline_ns(), None);
        rig.at_ms(100_000);
        assert!(rig.tick().is_empty(), "a failed service stays failed");
    }

    #[test]
    fn backoff_stops_growing_at_its_maximum() {
        let p = Policy {
            restart_cap: 10,
            backoff_max_ms: 300,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[p]);
        rig.run_all();
        let delays: Vec<u64> = (0..6)
            .map(|i| rig.crash_and_restart(0, 100 + i, 101 + i))
            .collect();
        assert_eq!(delays, [50, 100, 200, 300, 300, 300]);
    }

    #[test]
    fn the_restart_window_forgets_old_restarts() {
        let p = Policy {
            restart_cap: 2,
            restart_window_ms: 1000,
            ..Policy::default()
        };
        // crash times (ms) and what the last crash leads to
        let cases: [(&[u64], Option<u64>); 4] = [
            (&[0, 100], Some(100)),
            (&[0, 100, 300], None),       // third restart within 1 s: failed
            (&[0, 100, 1000], Some(100)), // the first restart left the window
            (&[0, 100, 1200], Some(50)),  // both left
        ];
        for (crashes, expected) in cases {
            let mut rig = Rig::new(std::slice::from_ref(&p));
            rig.run_all();
            let mut pid = 100;
            for &t in &crashes[..crashes.len() - 1] {
                rig.at_ms(t);
                rig.crash_and_restart(0, pid, pid + 1);
                pid += 1;
            }
            rig.at_ms(crashes[crashes.len() - 1]);
            rig.beat(0, pid);
            match expected {
                Some(ms) => assert_eq!(rig.crash_and_restart(0, pid, pid + 1), ms, "{crashes:?}"),
                None => {
                    rig.exit(0, pid, Code(1));
                    assert_eq!(rig.state(0), Failed, "{crashes:?}");
                }
            }
        }
    }

    #[test]
    fn restart_policy_decides_by_exit_status() {
        use RestartPolicy::{Always, Never, OnFailure};
        let cases = [
            (Always, Code(0), Restarting),
            (Always, Code(3), Restarting),
            (Always, Signal(9), Restarting),
            (OnFailure, Code(0), Stopped),
            (OnFailure, Code(2), Restarting),
            (OnFailure, Signal(11), Restarting),
            (Never, Code(0), Failed),
            (Never, Code(1), Failed),
            (Never, Signal(9), Failed),
        ];
        for (restart, status, expected) in cases {
            let mut rig = Rig::new(&[Policy {
                restart,
                ..Policy::default()
            }]);
            rig.run_all();
            let a = rig.exit(0, 100, status);
            let case = format!("{restart:?} {status}");
            assert_eq!(rig.state(0), expected, "{case}");
            assert!(publishes(&a), "{case}");
            assert!(spawns(&a).is_empty(), "{case}");
            let failed = events(&a)
                .iter()
                .any(|e| matches!(e, SupervisorEvent::ServiceFailed { .. }));
            assert_eq!(failed, expected == Failed, "{case}");
            let deferred = expected == Restarting;
            assert_eq!(cleanups(&a).is_empty(), deferred, "{case}");
            rig.at_ms(10_000);
            assert_eq!(spawns(&rig.tick()).len(), usize::from(deferred), "{case}");
        }
    }

    #[test]
    fn a_failed_spawn_counts_as_a_failure() {
        let never = Policy {
            restart: RestartPolicy::Never,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[Policy::default(), never]);
        rig.send(Input::Start);
        let a = rig.send(Input::SpawnFailed {
            service: 0,
            error: "no such file".into(),
        });
        assert!(publishes(&a));
        assert_eq!(
            events(&a),
            vec![SupervisorEvent::SpawnFailed {
                service: 0,
                instance: Instance::Primary,
                error: "no such file".into()
            }]
        );
        assert_eq!(rig.state(0), Restarting);
        assert_eq!(rig.sup.next_deadline_ns(), Some(50 * MS));
        rig.at_ms(50);
        assert_eq!(
            rig.tick(),
            vec![Action::Spawn {
                service: 0,
                bin: "/bin/svc0".into(),
                instance: Instance::Primary
            }],
            "nothing to clean up after a failed spawn"
        );
        let a = rig.send(Input::SpawnFailed {
            service: 1,
            error: "denied".into(),
        });
        assert_eq!(rig.state(1), Failed);
        assert!(events(&a).iter().any(|e| matches!(
            e,
            SupervisorEvent::ServiceFailed { service: 1, reason } if reason.contains("spawn failed: denied")
        )));
    }

    #[test]
    fn exits_of_unknown_or_old_pids_do_not_disturb_the_current_instance() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        assert!(rig.exit(0, 555, Code(1)).is_empty());
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(100)));
        rig.crash_and_restart(0, 100, 101);
        assert!(
            rig.exit(0, 100, Signal(9)).is_empty(),
            "pid 100 was already reaped"
        );
        assert!(rig
            .send(Input::DeadNode {
                service: 0,
                pid: 100
            })
            .is_empty());
        assert!(rig
            .send(Input::Heartbeat {
                service: 0,
                pid: 100,
                seq: 99
            })
            .is_empty());
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(101)));
    }

    // ----- hangs -------------------------------------------------------------------------

    #[test]
    fn a_stall_of_the_whole_machine_is_no_hang() {
        let p = Policy {
            restart: RestartPolicy::OnFailure,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[p]);
        rig.run_all();
        rig.at_ms(1000);
        rig.beat(0, 100);
        rig.at_ms(1010);
        assert!(rig.tick().is_empty());
        // the executor comes round 300 ms late: nobody ran, the service could not beat
        rig.at_ms(1310);
        assert!(rig
            .send(Input::Stalled {
                since_ns: 1010 * MS,
                stall_ns: 300 * MS,
            })
            .is_empty());
        assert!(rig.tick().is_empty(), "not hung");
        assert_eq!(rig.state(0), Running);
        assert_eq!(rig.sup.next_deadline_ns(), Some(1450 * MS));
        // the deadline still runs: with no beat it is hung 150 ms (of running time) on
        rig.at_ms(1449);
        assert!(rig.tick().is_empty());
        rig.at_ms(1450);
        assert!(rig.tick().contains(&Action::Signal {
            service: 0,
            pid: 100,
            signal: Sig::Kill
        }));
        assert_eq!(rig.state(0), Hung);
    }

    #[test]
    fn a_missed_heartbeat_deadline_kills_and_restarts() {
        let p = Policy {
            restart: RestartPolicy::OnFailure,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[p]);
        rig.run_all();
        rig.at_ms(1000);
        rig.beat(0, 100);
        assert_eq!(rig.sup.next_deadline_ns(), Some(1150 * MS));
        rig.at_ms(1149);
        assert!(rig.tick().is_empty());
        assert_eq!(rig.state(0), Running);
        // health applies the deadline before the tick does: any doubt means stop
        assert_eq!(rig.sup.health(1150 * MS)[0].state, Hung);
        rig.at_ms(1150);
        assert_eq!(
            rig.tick(),
            vec![
                Action::PublishHealth,
                Action::Signal {
                    service: 0,
                    pid: 100,
                    signal: Sig::Kill
                },
                Action::Event(SupervisorEvent::ServiceHung {
                    service: 0,
                    pid: 100,
                    since_last_heartbeat_ms: 150,
                    cause: HangCause::HeartbeatDeadline
                })
            ]
        );
        assert_eq!((rig.state(0), rig.entry(0).pid), (Hung, Some(100)));
        assert_eq!(rig.sup.next_deadline_ns(), None, "waiting for the reaper");
        rig.at_ms(1300);
        assert!(rig.tick().is_empty(), "killed once");
        assert!(
            rig.beat(0, 100).is_empty(),
            "a late heartbeat does not revive it"
        );
        assert_eq!(rig.state(0), Hung);
        let a = rig.exit(0, 100, Signal(9));
        assert!(publishes(&a));
        assert_eq!(
            rig.state(0),
            Restarting,
            "a hang is a failure even for on-failure"
        );
        assert_eq!(rig.entry(0).restarts, 1);
    }

    #[test]
    fn a_frozen_heartbeat_sequence_is_a_hang() {
        // heartbeat sequences of one pid, and whether the last one is a fault
        let cases: [(&[u64], bool); 5] = [
            (&[1, 2, 3], false),
            (&[1, 5, 9], false), // lost samples are no fault
            (&[1, 2, 2], true),  // repeated
            (&[4, 3], true),     // regressing
            (&[0, 0], true),
        ];
        for (seqs, fault) in cases {
            let mut rig = Rig::new(&[Policy::default()]);
            rig.send(Input::Start);
            rig.spawned(0, 100);
            let mut last = Vec::new();
            for (i, &seq) in seqs.iter().enumerate() {
                rig.at_ms(10 * (i as u64 + 1));
                last = rig.send(Input::Heartbeat {
                    service: 0,
                    pid: 100,
                    seq,
                });
            }
            assert_eq!(rig.state(0) == Hung, fault, "{seqs:?}");
            if fault {
                let t = 10 * seqs.len() as u64;
                assert_eq!(
                    last,
                    vec![
                        Action::PublishHealth,
                        Action::Signal {
                            service: 0,
                            pid: 100,
                            signal: Sig::Kill
                        },
                        Action::Event(SupervisorEvent::ServiceHung {
                            service: 0,
                            pid: 100,
                            since_last_heartbeat_ms: 10,
                            cause: HangCause::FrozenSequence
                        })
                    ],
                    "{seqs:?} at {t} ms"
                );
                assert_eq!(rig.entry(0).heartbeat_seq, seqs[seqs.len() - 2]);
            } else {
                assert!(last.is_empty());
                assert_eq!(rig.entry(0).heartbeat_seq, seqs[seqs.len() - 1]);
            }
        }
    }

    #[test]
    fn a_new_pid_starts_a_new_heartbeat_sequence() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        rig.send(Input::Heartbeat {
            service: 0,
            pid: 100,
            seq: 500,
        });
        rig.crash_and_restart(0, 100, 101);
        assert!(rig
            .send(Input::Heartbeat {
                service: 0,
                pid: 101,
                seq: 2
            })
            .is_empty());
        assert_eq!(rig.state(0), Running);
        assert_eq!(rig.entry(0).heartbeat_seq, 2);
    }

    #[test]
    fn no_heartbeat_within_the_startup_grace_is_a_hang() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.send(Input::Start);
        rig.spawned(0, 100);
        rig.at_ms(2999);
        assert!(rig.tick().is_empty());
        assert_eq!(rig.state(0), Starting);
        assert_eq!(rig.sup.next_deadline_ns(), Some(3000 * MS));
        rig.at_ms(3000);
        let a = rig.tick();
        assert!(publishes(&a));
        assert_eq!(signals(&a), vec![(100, Sig::Kill)]);
        assert_eq!(
            events(&a),
            vec![SupervisorEvent::ServiceHung {
                service: 0,
                pid: 100,
                since_last_heartbeat_ms: 3000,
                cause: HangCause::StartupGrace
            }]
        );
        assert_eq!(rig.state(0), Hung);
        rig.exit(0, 100, Signal(9));
        assert_eq!(rig.state(0), Restarting);
    }

    #[test]
    fn a_dead_node_is_killed_and_restarted() {
        let mut rig = Rig::new(&[Policy::default(), Policy::default()]);
        rig.run_all();
        assert!(rig
            .send(Input::DeadNode {
                service: 0,
                pid: 999
            })
            .is_empty());
        let a = rig.send(Input::DeadNode {
            service: 0,
            pid: 100,
        });
        assert_eq!(
            a,
            vec![
                Action::PublishHealth,
                Action::Event(SupervisorEvent::DeadNode {
                    service: 0,
                    pid: 100
                }),
                Action::Signal {
                    service: 0,
                    pid: 100,
                    signal: Sig::Kill
                },
            ]
        );
        assert_eq!(rig.state(0), Hung);
        assert_eq!(rig.state(1), Running);
        assert!(
            rig.send(Input::DeadNode {
                service: 0,
                pid: 100
            })
            .is_empty(),
            "once"
        );
        let a = rig.exit(0, 100, Signal(9));
        assert!(events(&a)
            .iter()
            .any(|e| matches!(e, SupervisorEvent::ServiceExited { pid: 100, .. })));
        assert_eq!(rig.state(0), Restarting);
        rig.at_ms(50);
        let a = rig.tick();
        assert_eq!(cleanups(&a), vec![100]);
        assert_eq!(spawns(&a).len(), 1);
    }

    #[test]
    fn a_dead_node_of_a_hung_service_sends_no_second_kill() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        rig.at_ms(500);
        assert_eq!(signals(&rig.tick()), vec![(100, Sig::Kill)]);
        assert!(rig
            .send(Input::DeadNode {
                service: 0,
                pid: 100
            })
            .is_empty());
    }

    // ----- operator restart --------------------------------------------------------------

    #[test]
    fn an_operator_restart_terminates_and_respawns_without_backoff() {
        let mut rig = Rig::new(&[Policy::default(), Policy::default()]);
        rig.run_all();
        rig.at_ms(10);
        let a = rig.send(Input::RestartRequest { service: 0 });
        assert_eq!(
            a,
            vec![
                Action::PublishHealth,
                Action::Event(SupervisorEvent::RestartRequested { service: 0 }),
                Action::Signal {
                    service: 0,
                    pid: 100,
                    signal: Sig::Term
                },
                Action::Signal {
                    service: 0,
                    pid: 100,
                    signal: Sig::Cont
                },
            ]
        );
        assert_eq!((rig.state(0), rig.entry(0).pid), (Restarting, Some(100)));
        assert_eq!(
            rig.sup.next_deadline_ns(),
            Some(150 * MS),
            "svc1's heartbeat deadline"
        );
        // svc1 keeps beating; svc0 ignores SIGTERM and stops beating: no hang, the kill
        // deadline rules
        for t in (50..1010).step_by(40) {
            rig.at_ms(t);
            rig.beat(1, 200);
            assert!(rig.tick().is_empty(), "at {t} ms");
        }
        rig.at_ms(1010);
        assert_eq!(
            rig.tick(),
            vec![Action::Signal {
                service: 0,
                pid: 100,
                signal: Sig::Kill
            }]
        );
        rig.at_ms(1011);
        let a = rig.exit(0, 100, Signal(9));
        assert_eq!(
            a,
            vec![
                Action::PublishHealth,
                Action::Event(SupervisorEvent::ServiceExited {
                    service: 0,
                    pid: 100,
                    status: Signal(9)
                }),
                Action::CleanupDeadNodes {
                    service: 0,
                    pid: 100
                },
                Action::Spawn {
                    service: 0,
                    bin: "/bin/svc0".into(),
                    instance: Instance::Primary
                },
            ]
        );
        assert_eq!(rig.entry(0).restarts, 1);
        assert_eq!(
            events(&rig.spawned(0, 101)),
            vec![
                SupervisorEvent::ServiceStarted {
                    service: 0,
                    pid: 101
                },
                SupervisorEvent::ServiceRestarted {
                    service: 0,
                    pid: 101,
                    restarts: 1
                }
            ]
        );
        rig.beat(0, 101);
        // operator restarts do not count toward the cap: the next crash gets the first backoff
        assert_eq!(rig.crash_and_restart(0, 101, 102), 50);
        assert_eq!(rig.entry(0).restarts, 2);
    }

    #[test]
    fn an_operator_restart_revives_failed_and_waiting_services() {
        let never = Policy {
            restart: RestartPolicy::Never,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[never, Policy::default()]);
        rig.run_all();
        rig.exit(0, 100, Code(1));
        assert_eq!(rig.state(0), Failed);
        let a = rig.send(Input::RestartRequest { service: 0 });
        assert_eq!(spawns(&a), vec![(0, "/bin/svc0".into(), Instance::Primary)]);
        assert!(cleanups(&a).is_empty(), "cleaned when it failed");
        assert_eq!((rig.state(0), rig.entry(0).restarts), (Starting, 1));

        rig.exit(1, 200, Code(1));
        assert_eq!((rig.state(1), rig.entry(1).restarts), (Restarting, 1));
        let a = rig.send(Input::RestartRequest { service: 1 });
        assert_eq!(cleanups(&a), vec![200]);
        assert_eq!(spawns(&a).len(), 1, "no waiting for the backoff");
        assert_eq!(rig.entry(1).restarts, 1, "counted once");
        let again = rig.send(Input::RestartRequest { service: 1 });
        assert_eq!(
            again,
            vec![Action::Event(SupervisorEvent::RestartRequested {
                service: 1
            })],
            "a spawn is already on its way"
        );
        rig.at_ms(50);
        assert!(
            spawns(&rig.tick()).is_empty(),
            "the cancelled backoff does not fire"
        );
    }

    #[test]
    fn a_restart_request_of_a_hung_service_skips_the_backoff() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        rig.at_ms(200);
        rig.tick();
        assert_eq!(rig.state(0), Hung);
        let a = rig.send(Input::RestartRequest { service: 0 });
        assert!(signals(&a).is_empty(), "already killed");
        let a = rig.exit(0, 100, Signal(9));
        assert_eq!(spawns(&a).len(), 1);
    }

    // ----- hot swap ----------------------------------------------------------------------

    /// Two running services; a swap of svc0 to `/new/svc0` whose candidate is pid 300.
    fn swapping_rig() -> (Rig, Vec<Action>) {
        let mut rig = Rig::new(&[Policy::default(), Policy::default()]);
        rig.run_all();
        rig.at_ms(10);
        let mut all = rig.send(Input::SwapRequest {
            service: 0,
            bin: "/new/svc0".into(),
        });
        assert_eq!(
            all,
            vec![
                Action::Event(SupervisorEvent::SwapStarted {
                    service: 0,
                    bin: "/new/svc0".into()
                }),
                Action::Spawn {
                    service: 0,
                    bin: "/new/svc0".into(),
                    instance: Instance::SwapCandidate
                }
            ]
        );
        let a = rig.spawned(0, 300);
        assert_eq!(
            a,
            vec![Action::Event(SupervisorEvent::ServiceStarted {
                service: 0,
                pid: 300
            })]
        );
        all.extend(a);
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(100)));
        (rig, all)
    }

    #[test]
    fn a_swap_retires_the_old_instance_only_after_the_new_ones_first_heartbeat() {
        let (mut rig, mut all) = swapping_rig();
        // old and new run side by side; the old keeps beating, nothing is signalled
        for t in (40..400).step_by(40) {
            rig.at_ms(t);
            all.extend(rig.beat(0, 100));
            all.extend(rig.beat(1, 200));
            let a = rig.tick();
            assert!(a.is_empty(), "at {t} ms: {a:?}");
        }
        assert_eq!(rig.sup.next_deadline_ns(), Some(510 * MS));
        rig.at_ms(400);
        let a = rig.beat(0, 300);
        assert_eq!(
            a,
            vec![
                Action::PublishHealth,
                Action::Signal {
                    service: 0,
                    pid: 100,
                    signal: Sig::Term
                },
                Action::Signal {
                    service: 0,
                    pid: 100,
                    signal: Sig::Cont
                },
                Action::Event(SupervisorEvent::SwapDone {
                    service: 0,
                    old_pid: Some(100),
                    new_pid: 300
                }),
            ]
        );
        all.extend(a);
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(300)));
        assert_eq!(rig.entry(0).restarts, 0, "a swap is no restart");
        assert_eq!(
            rig.sup.spec(0).map(|s| s.bin.clone()),
            Some("/new/svc0".into())
        );
        // the retiring instance's heartbeats and silence no longer matter
        rig.at_ms(450);
        all.extend(rig.beat(0, 100));
        all.extend(rig.beat(0, 100));
        all.extend(rig.beat(0, 300));
        all.extend(rig.beat(1, 200));
        assert_eq!(rig.state(0), Running);
        let a = rig.exit(0, 100, Code(0));
        assert_eq!(
            a,
            vec![
                Action::Event(SupervisorEvent::ServiceExited {
                    service: 0,
                    pid: 100,
                    status: Code(0)
                }),
                Action::CleanupDeadNodes {
                    service: 0,
                    pid: 100
                },
            ]
        );
        all.extend(a);
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(300)));
        assert!(!touches(&all, 1), "the other service is untouched: {all:?}");
        assert_eq!((rig.state(1), rig.entry(1).pid), (Running, Some(200)));
        // from now on the service runs the new binary
        let a = rig.exit(0, 300, Code(1));
        assert!(publishes(&a));
        rig.at_ms(1000);
        assert_eq!(
            spawns(&rig.tick()),
            vec![(0, "/new/svc0".into(), Instance::Primary)]
        );
    }

    #[test]
    fn a_retired_instance_that_ignores_sigterm_is_killed_after_the_grace() {
        let (mut rig, _) = swapping_rig();
        rig.at_ms(100);
        rig.beat(0, 100);
        rig.beat(1, 200);
        rig.beat(0, 300);
        assert_eq!(rig.sup.next_deadline_ns(), Some(250 * MS));
        for t in (140..1100).step_by(40) {
            rig.at_ms(t);
            rig.beat(0, 300);
            rig.beat(1, 200);
            assert!(rig.tick().is_empty(), "at {t} ms");
        }
        rig.at_ms(1100);
        assert_eq!(
            rig.tick(),
            vec![Action::Signal {
                service: 0,
                pid: 100,
                signal: Sig::Kill
            }]
        );
        assert_eq!(cleanups(&rig.exit(0, 100, Signal(9))), vec![100]);
        assert_eq!(rig.state(0), Running);
    }

    #[test]
    fn a_failed_swap_keeps_the_old_instance_running() {
        #[derive(Debug, Clone, Copy)]
        enum Fail {
            CrashAtStart,
            NoHeartbeat,
            SpawnError,
            NodeDied,
        }
        for fail in [
            Fail::CrashAtStart,
            Fail::NoHeartbeat,
            Fail::SpawnError,
            Fail::NodeDied,
        ] {
            let mut rig = Rig::new(&[Policy::default(), Policy::default()]);
            rig.run_all();
            rig.send(Input::SwapRequest {
                service: 0,
                bin: "/new/svc0".into(),
            });
            let mut candidate_alive = true;
            let a = match fail {
                Fail::CrashAtStart => {
                    rig.spawned(0, 300);
                    rig.at_ms(20);
                    let a = rig.exit(0, 300, Code(101));
                    assert_eq!(cleanups(&a), vec![300], "{fail:?}");
                    candidate_alive = false;
                    a
                }
                Fail::NoHeartbeat => {
                    rig.spawned(0, 300);
                    let mut a = Vec::new();
                    for t in (40..=3000).step_by(40) {
                        rig.at_ms(t);
                        rig.beat(0, 100);
                        rig.beat(1, 200);
                        a = rig.tick();
                        if !a.is_empty() {
                            assert_eq!(t, 3000, "{fail:?}");
                        }
                    }
                    assert_eq!(signals(&a), vec![(300, Sig::Kill)], "{fail:?}");
                    a
                }
                Fail::SpawnError => {
                    candidate_alive = false;
                    rig.send(Input::SpawnFailed {
                        service: 0,
                        error: "exec format error".into(),
                    })
                }
                Fail::NodeDied => {
                    rig.spawned(0, 300);
                    let a = rig.send(Input::DeadNode {
                        service: 0,
                        pid: 300,
                    });
                    assert_eq!(signals(&a), vec![(300, Sig::Kill)], "{fail:?}");
                    a
                }
            };
            assert!(
                !publishes(&a),
                "{fail:?}: the service's health did not change"
            );
            assert!(
                events(&a)
                    .iter()
                    .any(|e| matches!(e, SupervisorEvent::SwapFailed { service: 0, .. })),
                "{fail:?}: {a:?}"
            );
            assert!(signals(&a).iter().all(|(pid, _)| *pid != 100), "{fail:?}");
            assert_eq!(
                (rig.state(0), rig.entry(0).pid),
                (Running, Some(100)),
                "{fail:?}"
            );
            assert_eq!(
                rig.sup.spec(0).map(|s| s.bin.clone()),
                Some("/bin/svc0".into())
            );
            if candidate_alive {
                let a = rig.exit(0, 300, Signal(9));
                assert_eq!(cleanups(&a), vec![300], "{fail:?}");
                assert_eq!(events(&a).len(), 1, "{fail:?}: only ServiceExited");
            }
            // a late heartbeat of the dead candidate changes nothing
            assert!(rig
                .send(Input::Heartbeat {
                    service: 0,
                    pid: 300,
                    seq: 1
                })
                .is_empty());
            // the old binary stays the one to restart, and a new swap may begin
            rig.beat(0, 100);
            let pid = 100;
            rig.crash_and_restart(0, pid, 101);
            let a = rig.send(Input::SwapRequest {
                service: 0,
                bin: "/new/svc0".into(),
            });
            assert_eq!(spawns(&a).len(), 1, "{fail:?}");
        }
    }

    #[test]
    fn a_second_swap_is_rejected_while_one_runs() {
        let (mut rig, _) = swapping_rig();
        let a = rig.send(Input::SwapRequest {
            service: 0,
            bin: "/other".into(),
        });
        assert!(matches!(
            &events(&a)[..],
            [SupervisorEvent::SwapFailed { reason, .. }] if reason.contains("already in progress")
        ));
        assert!(spawns(&a).is_empty());
        // the first swap still completes
        let a = rig.beat(0, 300);
        assert!(events(&a)
            .iter()
            .any(|e| matches!(e, SupervisorEvent::SwapDone { .. })));
        assert_eq!(
            rig.sup.spec(0).map(|s| s.bin.clone()),
            Some("/new/svc0".into())
        );
    }

    #[test]
    fn a_swap_brings_back_a_failed_service() {
        let never = Policy {
            restart: RestartPolicy::Never,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[never]);
        rig.run_all();
        rig.exit(0, 100, Code(1));
        assert_eq!(rig.state(0), Failed);
        rig.send(Input::SwapRequest {
            service: 0,
            bin: "/fixed".into(),
        });
        rig.spawned(0, 300);
        let a = rig.beat(0, 300);
        assert_eq!(
            events(&a),
            vec![SupervisorEvent::SwapDone {
                service: 0,
                old_pid: None,
                new_pid: 300
            }]
        );
        assert!(signals(&a).is_empty());
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(300)));
    }

    #[test]
    fn a_swap_during_a_backoff_cancels_the_restart() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        rig.send(Input::SwapRequest {
            service: 0,
            bin: "/new".into(),
        });
        rig.spawned(0, 300);
        rig.at_ms(10);
        rig.exit(0, 100, Signal(11));
        assert_eq!(rig.state(0), Restarting);
        rig.at_ms(20);
        let a = rig.beat(0, 300);
        assert_eq!(cleanups(&a), vec![100]);
        assert!(events(&a).contains(&SupervisorEvent::SwapDone {
            service: 0,
            old_pid: Some(100),
            new_pid: 300
        }));
        rig.at_ms(100);
        assert!(spawns(&rig.tick()).is_empty());
        assert_eq!((rig.state(0), rig.entry(0).pid), (Running, Some(300)));
    }

    #[test]
    fn a_swap_during_a_pending_restart_spawn_terminates_the_late_primary() {
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        rig.send(Input::SwapRequest {
            service: 0,
            bin: "/new".into(),
        });
        rig.spawned(0, 300);
        rig.exit(0, 100, Code(1));
        rig.at_ms(50);
        assert_eq!(
            spawns(&rig.tick()).len(),
            1,
            "the old binary restarts meanwhile"
        );
        // the candidate beats before the executor reported the primary's spawn
        rig.beat(0, 300);
        let a = rig.spawned(0, 101);
        assert_eq!(signals(&a), vec![(101, Sig::Term), (101, Sig::Cont)]);
        assert_eq!(rig.entry(0).pid, Some(300));
        assert_eq!(cleanups(&rig.exit(0, 101, Signal(15))), vec![101]);
        assert_eq!(rig.state(0), Running);
    }

    // ----- shutdown ----------------------------------------------------------------------

    #[test]
    fn shutdown_stops_every_child_including_a_hung_one() {
        let mut rig = Rig::new(&[Policy::default(), Policy::default(), Policy::default()]);
        rig.run_all();
        // svc1 stops beating and is declared hung; svc2 is SIGSTOPped just now (not yet
        // detected); svc0 runs
        rig.at_ms(100);
        rig.beat(0, 100);
        rig.beat(2, 300);
        rig.at_ms(150);
        assert_eq!(signals(&rig.tick()), vec![(200, Sig::Kill)]);
        rig.at_ms(160);
        let a = rig.send(Input::Shutdown);
        assert!(publishes(&a));
        assert_eq!(
            signals(&a),
            vec![
                (100, Sig::Term),
                (100, Sig::Cont),
                (300, Sig::Term),
                (300, Sig::Cont)
            ],
            "the hung child was already killed; the stopped one gets SIGCONT with SIGTERM"
        );
        assert!(rig.sup.is_shutting_down());
        assert_eq!(
            [rig.state(0), rig.state(1), rig.state(2)],
            [Stopped, Hung, Stopped]
        );
        assert_eq!(rig.entry(0).pid, Some(100), "alive until reaped");
        assert_eq!(rig.sup.next_deadline_ns(), Some(1160 * MS));
        // restarts are off
        assert!(rig.send(Input::Start).is_empty());
        assert!(rig.send(Input::RestartRequest { service: 0 }).is_empty());
        let a = rig.exit(0, 100, Signal(15));
        assert!(spawns(&a).is_empty());
        assert_eq!(cleanups(&a), vec![100]);
        assert_eq!((rig.state(0), rig.entry(0).pid), (Stopped, None));
        // no hang detection while stopping
        rig.at_ms(1159);
        assert!(rig.tick().is_empty());
        rig.at_ms(1160);
        assert_eq!(signals(&rig.tick()), vec![(300, Sig::Kill)]);
        assert!(!rig.sup.is_finished());
        let a = rig.exit(1, 200, Signal(9));
        assert!(!events(&a).contains(&SupervisorEvent::AllStopped));
        assert_eq!(rig.state(1), Stopped);
        let a = rig.exit(2, 300, Signal(9));
        assert_eq!(events(&a).last(), Some(&SupervisorEvent::AllStopped));
        assert!(rig.sup.is_finished());
        assert_eq!(rig.sup.next_deadline_ns(), None);
        assert!(rig.tick().is_empty(), "AllStopped only once");
        assert!(rig.send(Input::Shutdown).is_empty());
    }

    #[test]
    fn shutdown_with_a_backoff_and_a_pending_spawn() {
        let never = Policy {
            restart: RestartPolicy::Never,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[Policy::default(), Policy::default(), never]);
        rig.send(Input::Start);
        rig.spawned(0, 100);
        rig.spawned(1, 200);
        // svc2's spawn is not reported yet
        rig.exit(0, 100, Code(1));
        rig.exit(1, 200, Code(1)); // restarting too
        let a = rig.send(Input::Shutdown);
        assert_eq!(
            cleanups(&a),
            vec![100, 200],
            "the deferred cleanups happen now"
        );
        assert!(signals(&a).is_empty());
        assert_eq!(
            [rig.state(0), rig.state(1), rig.state(2)],
            [Stopped, Stopped, Stopped]
        );
        assert!(!rig.sup.is_finished(), "svc2's spawn is outstanding");
        rig.at_ms(5000);
        assert!(rig.tick().is_empty(), "no restart during shutdown");
        let a = rig.spawned(2, 300);
        assert_eq!(signals(&a), vec![(300, Sig::Term), (300, Sig::Cont)]);
        assert_eq!(rig.state(2), Stopped);
        let a = rig.exit(2, 300, Code(0));
        assert_eq!(events(&a).last(), Some(&SupervisorEvent::AllStopped));
        assert!(rig.sup.is_finished());
    }

    #[test]
    fn shutdown_of_an_idle_or_failed_run_finishes_at_once() {
        let mut rig = Rig::new(&[Policy::default()]);
        let a = rig.send(Input::Shutdown);
        assert_eq!(
            a,
            vec![
                Action::PublishHealth,
                Action::Event(SupervisorEvent::AllStopped)
            ]
        );
        assert!(rig.sup.is_finished());

        let never = Policy {
            restart: RestartPolicy::Never,
            ..Policy::default()
        };
        let mut rig = Rig::new(&[never]);
        rig.run_all();
        rig.exit(0, 100, Code(1));
        let a = rig.send(Input::Shutdown);
        assert_eq!(events(&a), vec![SupervisorEvent::AllStopped]);
        assert_eq!(rig.state(0), Failed, "a failed service stays failed");
    }

    #[test]
    fn shutdown_stops_a_swap_candidate_too() {
        let (mut rig, _) = swapping_rig();
        let a = rig.send(Input::Shutdown);
        assert_eq!(
            signals(&a),
            vec![
                (100, Sig::Term),
                (100, Sig::Cont),
                (300, Sig::Term),
                (300, Sig::Cont),
                (200, Sig::Term),
                (200, Sig::Cont)
            ]
        );
        assert!(events(&a)
            .iter()
            .any(|e| matches!(e, SupervisorEvent::SwapFailed { service: 0, .. })));
        assert!(rig.beat(0, 300).is_empty(), "no promotion during shutdown");
        let rejected = rig.send(Input::SwapRequest {
            service: 1,
            bin: "/x".into(),
        });
        assert!(spawns(&rejected).is_empty());
        rig.exit(0, 100, Code(0));
        rig.exit(1, 200, Code(0));
        assert!(!rig.sup.is_finished());
        let a = rig.exit(0, 300, Code(0));
        assert_eq!(events(&a).last(), Some(&SupervisorEvent::AllStopped));
    }

    #[test]
    fn a_second_shutdown_kills_at_once() {
        let mut rig = Rig::new(&[Policy::default(), Policy::default()]);
        rig.run_all();
        rig.send(Input::Shutdown);
        rig.exit(1, 200, Code(0));
        let a = rig.send(Input::Shutdown);
        assert_eq!(
            a,
            vec![Action::Signal {
                service: 0,
                pid: 100,
                signal: Sig::Kill
            }]
        );
        assert!(rig.send(Input::Shutdown).is_empty());
        assert_eq!(rig.sup.next_deadline_ns(), None);
    }

    // ----- deadlines and events -----------------------------------------------------------

    #[test]
    fn next_deadline_is_the_earliest_timer_of_all_services() {
        let mut rig = Rig::new(&[Policy::default(), Policy::default(), Policy::default()]);
        assert_eq!(rig.sup.next_deadline_ns(), None, "nothing started");
        rig.at_ms(1);
        rig.send(Input::Start);
        assert_eq!(rig.sup.next_deadline_ns(), None, "spawns not reported yet");
        rig.spawned(0, 100);
        rig.spawned(1, 200);
        rig.spawned(2, 300);
        assert_eq!(rig.sup.next_deadline_ns(), Some(3001 * MS));
        rig.at_ms(100);
        rig.beat(0, 100);
        assert_eq!(rig.sup.next_deadline_ns(), Some(250 * MS));
        rig.at_ms(120);
        rig.exit(0, 100, Code(1));
        assert_eq!(rig.sup.next_deadline_ns(), Some(170 * MS), "backoff");
        rig.at_ms(130);
        rig.beat(1, 200);
        rig.beat(2, 300);
        rig.send(Input::RestartRequest { service: 1 });
        assert_eq!(rig.sup.next_deadline_ns(), Some(170 * MS));
        rig.at_ms(170);
        rig.tick(); // respawns svc0, whose report is pending
        assert_eq!(
            rig.sup.next_deadline_ns(),
            Some(280 * MS),
            "svc2's heartbeat"
        );
        rig.at_ms(280);
        rig.tick(); // svc2 hung and killed
        assert_eq!(
            rig.sup.next_deadline_ns(),
            Some(1130 * MS),
            "svc1's kill deadline"
        );
        // every deadline reported is one at which a Tick acts, and not one ns before
        let mut rig = Rig::new(&[Policy::default()]);
        rig.run_all();
        while let Some(t) = rig.sup.next_deadline_ns() {
            rig.now = t - 1;
            assert!(rig.tick().is_empty());
            rig.now = t;
            let a = rig.tick();
            assert!(!a.is_empty());
            if let Some(pid) = signals(&a).first().map(|s| s.0) {
                rig.exit(0, pid, Signal(9));
            }
            if let Some((s, _, _)) = spawns(&a).first() {
                if rig.entry(*s).restarts > 3 {
                    break;
                }
                rig.spawned(*s, 1000 + rig.entry(*s).restarts);
            }
        }
        assert_eq!(rig.entry(0).restarts, 4);
    }

    #[test]
    fn events_serialize_as_tagged_snake_case_json() {
        let e = SupervisorEvent::ServiceExited {
            service: 2,
            pid: 7,
            status: Signal(9),
        };
        assert_eq!(
            serde_json::to_string(&e).unwrap(),
            r#"{"event":"service_exited","service":2,"pid":7,"status":{"signal":9}}"#
        );
        let e = SupervisorEvent::ServiceHung {
            service: 0,
            pid: 1,
            since_last_heartbeat_ms: 150,
            cause: HangCause::FrozenSequence,
        };
        assert_eq!(
            serde_json::to_string(&e).unwrap(),
            r#"{"event":"service_hung","service":0,"pid":1,"since_last_heartbeat_ms":150,"cause":"frozen_sequence"}"#
        );
        assert_eq!(
            serde_json::to_string(&SupervisorEvent::AllStopped).unwrap(),
            r#"{"event":"all_stopped"}"#
        );
        assert_eq!(Code(3).to_string(), "exit code 3");
        assert!(Code(0).is_success() && !Signal(0).is_success());
    }

    // ----- randomized executor -----------------------------------------------------------

    /// A fake executor that spawns, signals and reaps at random, checking invariants at
    /// every step: PublishHealth first and at most once, and whenever a service stops
    /// running; signals only to unreaped children; every reaped child cleaned up exactly
    /// once, only after it was reaped; after Shutdown every child ends and AllStopped comes
    /// once.
    struct Sim {
        rng: u64,
        sup: Supervisor,
        now: u64,
        next_pid: u32,
        /// alive: service, heartbeat seq, frozen (SIGSTOPped)
        alive: BTreeMap<u32, (usize, u64, bool)>,
        /// dead, not reaped yet
        dying: BTreeMap<u32, (usize, ExitStatusInfo)>,
        reaped: BTreeSet<u32>,
        cleaned: BTreeMap<u32, u32>,
        inbox: VecDeque<Input>,
        all_stopped: u32,
        swaps: u32,
        /// events seen, by their `event` tag
        seen: BTreeMap<String, u32>,
    }

    impl Sim {
        fn new(seed: u64) -> Self {
            let policies = [
                Policy::default(),
                Policy {
                    restart: RestartPolicy::OnFailure,
                    restart_cap: 3,
                    restart_window_ms: 500,
                    term_grace_ms: 0,
                    ..Policy::default()
                },
                Policy {
                    restart: RestartPolicy::Never,
                    startup_grace_ms: 200,
                    ..Policy::default()
                },
                Policy {
                    backoff_initial_ms: 0,
                    restart_cap: 100,
                    term_grace_ms: 300,
                    required: false,
                    ..Policy::default()
                },
            ];
            let specs = policies
                .iter()
                .enumerate()
                .map(|(i, p)| spec(&format!("s{i}"), p.clone()))
                .collect();
            Self {
                rng: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
                sup: Supervisor::new(specs),
                now: 1,
                next_pid: 1000,
                alive: BTreeMap::new(),
                dying: BTreeMap::new(),
                reaped: BTreeSet::new(),
                cleaned: BTreeMap::new(),
                inbox: VecDeque::new(),
                all_stopped: 0,
                swaps: 0,
                seen: BTreeMap::new(),
            }
        }

        fn rand(&mut self, n: u64) -> u64 {
            // xorshift64*
            self.rng ^= self.rng >> 12;
            self.rng ^= self.rng << 25;
            self.rng ^= self.rng >> 27;
            self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) % n.max(1)
        }

        fn pick<T: Copy>(&mut self, items: &[T]) -> Option<T> {
            if items.is_empty() {
                None
            } else {
                Some(items[self.rand(items.len() as u64) as usize])
            }
        }

        fn die(&mut self, pid: u32, status: ExitStatusInfo) {
            if let Some((service, _, _)) = self.alive.remove(&pid) {
                self.dying.insert(pid, (service, status));
            }
        }

        fn step(&mut self, input: Input) {
            let before = self.sup.health(self.now);
            let actions = self.sup.handle(input.clone(), self.now);
            let after = self.sup.health(self.now);
            let publish = actions
                .iter()
                .filter(|a| **a == Action::PublishHealth)
                .count();
            assert!(publish <= 1, "{actions:?}");
            assert!(
                publish == 0 || actions[0] == Action::PublishHealth,
                "{actions:?}"
            );
            for (b, a) in before.iter().zip(&after) {
                if b.state == Running && a.state != Running {
                    assert_eq!(
                        publish, 1,
                        "{input:?} stopped {} without PublishHealth",
                        a.name
                    );
                }
            }
            for action in actions {
                match action {
                    Action::Spawn { service, .. } => {
                        if self.rand(10) == 0 {
                            self.inbox.push_back(Input::SpawnFailed {
                                service,
                                error: "random".into(),
                            });
                        } else {
                            let pid = self.next_pid;
                            self.next_pid += 1;
                            self.alive.insert(pid, (service, 0, false));
                            self.inbox.push_back(Input::Spawned { service, pid });
                        }
                    }
                    Action::Signal { pid, signal, .. } => {
                        assert!(!self.reaped.contains(&pid), "signal to reaped pid {pid}");
                        assert!(
                            self.alive.contains_key(&pid) || self.dying.contains_key(&pid),
                            "signal to unknown pid {pid}"
                        );
                        match signal {
                            Sig::Kill => self.die(pid, Signal(9)),
                            Sig::Term => {
                                if self.rand(3) > 0 {
                                    self.die(pid, Signal(15));
                                }
                            }
                            Sig::Cont | Sig::Stop => {}
                        }
                    }
                    Action::CleanupDeadNodes { pid, .. } => {
                        assert!(self.reaped.contains(&pid), "cleanup of unreaped pid {pid}");
                        let n = self.cleaned.entry(pid).or_insert(0);
                        *n += 1;
                        assert_eq!(*n, 1, "pid {pid} cleaned twice");
                    }
                    Action::PublishHealth => {}
                    Action::Event(e) => {
                        let tag = serde_json::to_value(&e).ok().and_then(|v| {
                            v.get("event").and_then(|t| t.as_str()).map(str::to_owned)
                        });
                        *self.seen.entry(tag.unwrap_or_default()).or_insert(0) += 1;
                        if e == SupervisorEvent::AllStopped {
                            self.all_stopped += 1;
                        }
                    }
                }
            }
            for h in &after {
                if let Some(pid) = h.pid {
                    assert!(
                        !self.reaped.contains(&pid),
                        "{} reports reaped pid {pid}",
                        h.name
                    );
                }
            }
            while let Some(next) = self.inbox.pop_front() {
                self.step(next);
            }
        }

        fn reap_one(&mut self) {
            let pids: Vec<u32> = self.dying.keys().copied().collect();
            if let Some(pid) = self.pick(&pids) {
                if let Some((service, status)) = self.dying.remove(&pid) {
                    self.reaped.insert(pid);
                    self.step(Input::Exited {
                        service,
                        pid,
                        status,
                    });
                }
            }
        }

        fn run(&mut self, steps: usize) {
            self.step(Input::Start);
            for _ in 0..steps {
                let alive: Vec<u32> = self.alive.keys().copied().collect();
                let services = self.sup.len() as u64;
                match self.rand(100) {
                    0..=29 => {
                        self.now += self.rand(60) * MS + self.rand(MS);
                        self.step(Input::Tick);
                    }
                    30..=59 => {
                        for pid in alive {
                            let Some(&(service, seq, frozen)) = self.alive.get(&pid) else {
                                continue;
                            };
                            if frozen {
                                continue;
                            }
                            let seq = if self.rand(50) == 0 { seq } else { seq + 1 };
                            self.alive.insert(pid, (service, seq, false));
                            self.step(Input::Heartbeat { service, pid, seq });
                        }
                    }
                    60..=65 => {
                        if let Some(pid) = self.pick(&alive) {
                            let status = if self.rand(2) == 0 {
                                Code(self.rand(3) as i32)
                            } else {
                                Signal(11)
                            };
                            self.die(pid, status);
                        }
                    }
                    66..=74 => self.reap_one(),
                    75..=77 => {
                        if let Some(pid) = self.pick(&alive) {
                            if let Some(p) = self.alive.get_mut(&pid) {
                                p.2 = true;
                            }
                        }
                    }
                    78..=80 => {
                        let dying: Vec<(u32, usize)> =
                            self.dying.iter().map(|(pid, (s, _))| (*pid, *s)).collect();
                        if let Some((pid, service)) = self.pick(&dying) {
                            self.step(Input::DeadNode { service, pid });
                        }
                    }
                    81..=83 => {
                        let service = self.rand(services) as usize;
                        self.step(Input::RestartRequest { service });
                    }
                    84..=86 => {
                        let service = self.rand(services) as usize;
                        self.swaps += 1;
                        let bin = PathBuf::from(format!("/swap/{}", self.swaps));
                        self.step(Input::SwapRequest { service, bin });
                    }
                    _ => {
                        self.now += MS;
                        self.step(Input::Tick);
                    }
                }
            }
            self.step(Input::Shutdown);
            for _ in 0..10_000 {
                if self.sup.is_finished() {
                    break;
                }
                if self.dying.is_empty() {
                    self.now += 100 * MS;
                    self.step(Input::Tick);
                } else {
                    self.reap_one();
                }
            }
            assert!(self.sup.is_finished());
            assert!(
                self.alive.is_empty() && self.dying.is_empty(),
                "{:?}",
                self.alive
            );
            assert_eq!(self.all_stopped, 1);
            for pid in &self.reaped {
                assert_eq!(
                    self.cleaned.get(pid),
                    Some(&1),
                    "pid {pid} never cleaned up"
                );
            }
            assert!(self.sup.health(self.now).iter().all(|h| h.pid.is_none()));
        }
    }

    #[test]
    fn random_executor_runs_keep_every_invariant() {
        let mut seen: BTreeMap<String, u32> = BTreeMap::new();
        for seed in 0..64 {
            let mut sim = Sim::new(seed);
            sim.run(1500);
            assert!(sim.reaped.len() > 4, "seed {seed} exercised too little");
            for (tag, n) in sim.seen {
                *seen.entry(tag).or_insert(0) += n;
            }
        }
        for tag in [
            "service_started",
            "service_exited",
            "service_hung",
            "dead_node",
            "spawn_failed",
            "service_restarted",
            "restart_requested",
            "service_failed",
            "swap_started",
            "swap_done",
            "swap_failed",
            "all_stopped",
        ] {
            assert!(seen.get(tag).is_some_and(|n| *n > 10), "{tag}: {seen:?}");
        }
    }
}
