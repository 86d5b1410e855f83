//! `freespace faults`: the fault campaign.
//!
//! It runs the default scenario under the real launcher (`freespace run --fault-injection`,
//! a child process with its own iceoryx2 prefix and events log) and, while the chair is
//! driving, injects every fault kind into every service at a random moment, one after the
//! other: inject, watch the actuator stop, wait until the service runs again and the chair
//! drives again, next. A run hosts a few injections; when the chair comes near the goal, or
//! does not drive again, the campaign stops that run (checking that no shared-memory file of
//! its prefix is left) and starts a fresh one.
//!
//! What it measures, per trial, with the campaign's own observer subscribed to
//! `chair/state`, `control/drive` and `system/health` (polled every millisecond):
//!
//! - **stop**: from the launcher's `fault_injected` event (the signal, or the request to
//!   the service) to the first `chair/state` whose gate state is `stopping` or `stopped`.
//!   When `chair/state` itself falls silent for more than 100 ms from the injection on (the
//!   actuator is the one that crashed, hung or stalls), the stop is the last state plus
//!   100 ms (a silence that began more than 40 ms before the injection is the machine
//!   starving the actuator, and does not count): the drive link's
//!   contract (the serial joystick emulator goes neutral after 100 ms without a frame; the
//!   simulated chair stops integrating with the process). Such stops are marked "link".
//! - **contact**: whether the chair's footprint (1.10 m x 0.64 m, centred on the axle) met
//!   any obstacle of the scenario at any odometry pose of the trial (from 1 s before the
//!   injection to its end), told apart in two kinds: the chair **moved into** an obstacle
//!   (its pose changed since the state before, or the obstacle stands still), which fails
//!   the trial; or a **moving obstacle walked into the standing chair** (the pose is the
//!   same as in the state before and the obstacle met is a mover), which the chair could not
//!   avoid by stopping and is reported on its own. The first contact of each kind is kept
//!   with the obstacle, the time from the injection and the chair's speed.
//! - **restart**: to the first `system/health` that shows the service `running` with a new
//!   pid (not for `garbage` and `stale`, which leave the process alone; those are ended with
//!   `resume` after `fault_hold_ms`).
//! - **drive again**: to the first `driving` chair state after the stop.
//! - **lost / duplicated commands**: gaps and repeats of `control/drive` sequence numbers per
//!   publisher (a restarted estimation starts a new sequence), from 0.5 s before the
//!   injection to the end of the trial. Garbage in estimation freezes the sequence number on
//!   purpose, which shows up as duplicates.
//! - **files left**: shared-memory files of the run's prefix after the launcher exited.
//!
//! Two more experiments close the campaign: crashing one service past its restart cap (it
//! must end `failed` and the chair must stay stopped), and killing the launcher itself with
//! SIGKILL while the chair drives (the actuator must stop, every child must exit, and the
//! next `freespace run` must clean up what is left).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Seek, SeekFrom};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::Context;
use capture::scenario::{ItemRef, ObstacleKind, Scenario};
use iceoryx2::prelude::*;
use ipc_types::{
    decode_name, ChairState, ControlKind, DriveCommand, FaultKind, GateState, ServiceState,
    SystemHealth, CHAIR_STATE, CONTROL_DRIVE, NS_PER_MS, SYSTEM_HEALTH,
};
use serde_json::Value;
use service_runtime::cleanup::leftover_files;
use service_runtime::cleanup::search_roots;
use service_runtime::{iox2_config, monotonic_ns, open_topic};

use crate::config::RunConfig;
use crate::control;
use crate::referee::Footprint;
use crate::run::run_scenario;

/// The fault kinds of the campaign (`resume` is how faults end, not a fault).
pub const CAMPAIGN_KINDS: [FaultKind; 7] = [
    FaultKind::Crash,
    FaultKind::Hang,
    FaultKind::Panic,
    FaultKind::Term,
    FaultKind::Garbage,
    FaultKind::Slow,
    FaultKind::Stale,
];

/// The drive link's timeout: a drive without a command frame for this long is neutral.
const LINK_TIMEOUT_NS: u64 = 100 * NS_PER_MS;
/// A state's own stamp is taken as the time the actuator made it only when the observer
/// read it at most this long after (a `stale` fault of actuation freezes its stamps).
const STAMP_TRUST_NS: u64 = 50 * NS_PER_MS;

/// When the actuator made a state stamped `stamp_ns` that the observer read at `rx_ns`: its
/// own stamp (the actuator's cycle time, the same monotonic clock), where that is plausible
/// (not after the reading and at most [`STAMP_TRUST_NS`] before it), else the reading. The
/// stop times count from this, not from the reading: on a loaded machine the observer reads
/// late, and its lateness is not the chair's.
fn sent_ns(stamp_ns: u64, rx_ns: u64) -> u64 {
    if stamp_ns <= rx_ns && rx_ns - stamp_ns <= STAMP_TRUST_NS {
        stamp_ns
    } else {
        rx_ns
    }
}
/// A silence of `chair/state` counts as the fault's stop only if it began at most this long
/// before the injection (two periods of the 50 Hz stream).
const SILENCE_SLACK_NS: u64 = 40 * NS_PER_MS;
/// The chair must have been driving this long before an injection.
const DRIVING_BEFORE_NS: u64 = 500 * NS_PER_MS;
/// How long a trial is watched at most after the injection.
const TRIAL_WATCH_NS: u64 = 10_000 * NS_PER_MS;
/// No injection closer to the goal than this (the chair stops there anyway), metres.
const GOAL_MARGIN_M: f64 = 2.5;

/// Stop target of a kind, ms: 100 for crash, panic and term, 300 for the others.
pub fn stop_target_ms(kind: FaultKind) -> f64 {
    match kind {
        FaultKind::Crash | FaultKind::Panic | FaultKind::Term => 100.0,
        _ => 300.0,
    }
}

/// Whether the kind ends the process, so the watchdog must bring the service back.
pub fn restarts(kind: FaultKind) -> bool {
    !matches!(
        kind,
        FaultKind::Garbage | FaultKind::Stale | FaultKind::Resume
    )
}

/// Restart target, ms.
pub const RESTART_TARGET_MS: f64 = 1000.0;
/// Drive-again target, ms from the fault.
pub const DRIVE_TARGET_MS: f64 = 2000.0;

/// The campaign options are unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CampaignError {
    /// A number outside its range.
    #[error("{field} = {value} must be in {min}..={max}")]
    OutOfRange {
        /// the option
        field: &'static str,
        /// its value
        value: u64,
        /// smallest allowed
        min: u64,
        /// largest allowed
        max: u64,
    },
    /// A service the config does not start.
    #[error("service {name:?} is not in the config; services: {known}")]
    UnknownService {
        /// the name given
        name: String,
        /// the config's services
        known: String,
    },
    /// `resume` is not a fault.
    #[error("fault kind `resume` ends a fault; it cannot be a cell of the campaign")]
    ResumeIsNotAFault,
    /// The config does not run the simulation, so there is no scenario to drive.
    #[error("the campaign needs the sim capture source (a scenario to drive); {0}")]
    NoScenario(String),
}

/// What `freespace faults` was asked to do.
#[derive(Debug, Clone)]
pub struct CampaignOptions {
    /// the run config
    pub config: PathBuf,
    /// scenario (default: the config's)
    pub scenario: Option<String>,
    /// trials per cell
    pub trials: usize,
    /// services to inject into (empty: every service of the config)
    pub services: Vec<String>,
    /// fault kinds (empty: [`CAMPAIGN_KINDS`])
    pub kinds: Vec<FaultKind>,
    /// only these cells, service and kind (empty: every service of `services` times every
    /// kind of `kinds`)
    pub only: Vec<(String, FaultKind)>,
    /// seed of the random injection moments
    pub seed: u64,
    /// injections per run of the scenario
    pub injections_per_run: usize,
    /// how long `garbage` and `stale` last before `resume`, ms
    pub fault_hold_ms: u64,
    /// crash this service past its restart cap at the end (None: skip)
    pub cap_service: Option<String>,
    /// kill the launcher with SIGKILL while driving, at the end
    pub launcher_death: bool,
    /// the `freespace` binary to run
    pub freespace_bin: PathBuf,
    /// where the events logs and the launcher's output go
    pub work_dir: PathBuf,
    /// longest wait for the chair to drive, s
    pub drive_timeout_s: u64,
}

/// One injection.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// the service
    pub service: String,
    /// the fault
    pub kind: FaultKind,
    /// index of the run that hosted it
    pub run: usize,
    /// why the trial has no figures, if it has none
    pub error: Option<String>,
    /// the chair was driving when the fault went in
    pub driving_at_injection: bool,
    /// speed at the injection, m/s
    pub speed_mps: f32,
    /// injection to stopping, ms
    pub stop_ms: Option<f64>,
    /// the stop is the drive link's timeout (chair/state went silent)
    pub stop_by_link: bool,
    /// the reason of the first non-driving chair state after the injection, if one came
    pub stop_reason: Option<ipc_types::StopReason>,
    /// the chair moved into an obstacle during the trial (its first such contact)
    pub contact: Option<Contact>,
    /// a moving obstacle walked into the standing chair during the trial (the first time)
    pub walked_into: Option<Contact>,
    /// injection to the service running again with a new pid, ms
    pub restart_ms: Option<f64>,
    /// injection to driving again, ms
    pub drive_ms: Option<f64>,
    /// control/drive sequence gaps
    pub lost_commands: u64,
    /// control/drive sequence repeats
    pub duplicated_commands: u64,
}

impl Trial {
    /// A trial of `kind` into `service` in run `run`, with no figures yet.
    pub fn new(service: &str, kind: FaultKind, run: usize) -> Self {
        Self {
            service: service.to_owned(),
            kind,
            run,
            error: None,
            driving_at_injection: false,
            speed_mps: 0.0,
            stop_ms: None,
            stop_by_link: false,
            stop_reason: None,
            contact: None,
            walked_into: None,
            restart_ms: None,
            drive_ms: None,
            lost_commands: 0,
            duplicated_commands: 0,
        }
    }
}

/// A contact of the chair's footprint with an obstacle of the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// the obstacle, as `'person' (world.movers[0])`
    pub obstacle: String,
    /// from the injection, ms (negative: before it)
    pub at_ms: f64,
    /// the chair's applied speed then, m/s
    pub speed_mps: f32,
}

/// One run of the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    /// the prefix
    pub prefix: String,
    /// the launcher's exit code
    pub exit_code: Option<i32>,
    /// shared-memory files of the prefix after the launcher exited
    pub files_left: Vec<PathBuf>,
}

/// The restart-cap experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct CapRecord {
    /// the service
    pub service: String,
    /// crashes injected
    pub crashes: u32,
    /// the service ended `failed`
    pub failed: bool,
    /// no `driving` chair state in the hold after the failure
    pub stayed_stopped: bool,
    /// how long the chair was watched after the failure, ms
    pub hold_ms: f64,
}

/// The launcher-death experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct LauncherDeathRecord {
    /// SIGKILL of the launcher to the actuator stopping, ms
    pub stop_ms: Option<f64>,
    /// the stop reason the actuator gave
    pub reason: String,
    /// SIGKILL to the last child gone, ms (None: some were still alive at the end)
    pub children_gone_ms: Option<f64>,
    /// children alive when the next launcher started
    pub orphans_left: usize,
    /// files of the dead run's prefix before the next launcher started
    pub files_before_cleanup: usize,
    /// files of the dead run's prefix after the next launcher started
    pub files_after_cleanup: usize,
}

/// Everything the campaign measured.
#[derive(Debug, Clone, Default)]
pub struct CampaignReport {
    /// every injection
    pub trials: Vec<Trial>,
    /// every run
    pub runs: Vec<RunRecord>,
    /// the restart-cap experiment
    pub cap: Option<CapRecord>,
    /// the launcher-death experiment
    pub launcher_death: Option<LauncherDeathRecord>,
    /// the scenario
    pub scenario: String,
    /// wall time of the campaign, s
    pub duration_s: f64,
    /// load average at the start and the end
    pub load: (String, String),
}

// ---------------------------------------------------------------------------------------------
// small helpers
// ---------------------------------------------------------------------------------------------

/// xorshift64*: reproducible injection moments from `--seed`.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            0
        } else {
            self.next() % n
        }
    }
}

/// The `q` quantile (nearest rank) of `values`; `None` when empty.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

fn ms(ns: u64) -> f64 {
    ns as f64 / NS_PER_MS as f64
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Whether the chair's footprint at this pose meets an obstacle of the scenario at `t_s`.
pub fn footprint_contact(
    scenario: &Scenario,
    chair: &Footprint,
    pose: (f64, f64, f64),
    t_s: f64,
) -> bool {
    footprint_hit(scenario, chair, pose, t_s).is_some()
}

/// The first obstacle of the scenario (its kind and item) the chair's footprint (the run's
/// `[referee]` footprint, the body the referee judges) at `pose` (`x_m, y_m, yaw_rad` of
/// the base) meets at `t_s`. The rectangle's outline is sampled every tenth of a side, at
/// four heights up to the chair's.
pub fn footprint_hit(
    scenario: &Scenario,
    chair: &Footprint,
    (x_m, y_m, yaw_rad): (f64, f64, f64),
    t_s: f64,
) -> Option<(ObstacleKind, ItemRef)> {
    let (front, rear) = (chair.front_m, -chair.rear_m);
    let half_w = chair.width_m / 2.0;
    let (s, c) = yaw_rad.sin_cos();
    let mut points = Vec::with_capacity(64);
    let steps = 10;
    for i in 0..=steps {
        let f = i as f64 / steps as f64;
        let along = rear + f * (front - rear);
        let across = -half_w + f * 2.0 * half_w;
        points.push((along, half_w));
        points.push((along, -half_w));
        points.push((front, across));
        points.push((rear, across));
    }
    let heights = [0.05, 0.4, 0.8, chair.height_m - 0.05];
    let mut hit = None;
    scenario.for_each_obstacle_at(t_s, |b| {
        if hit.is_some() {
            return;
        }
        for &(a, l) in &points {
            let wx = x_m + c * a - s * l;
            let wy = y_m + s * a + c * l;
            if heights.iter().any(|&z| b.contains([wx, wy, z])) {
                hit = Some((
                    b.kind,
                    ItemRef {
                        list: b.kind.list(),
                        index: b.index,
                    },
                ));
                return;
            }
        }
    });
    hit
}

/// The contacts of a trial: the chair's first move into an obstacle, and the first time a
/// mover walked into the standing chair (see the module docs). `obs` are the chair's valid
/// states in arrival order; `t_scn` gives the scenario time of an arrival; times are from
/// `t_inj`.
fn classify_contacts(
    scenario: &Scenario,
    chair: &Footprint,
    obs: &[&ChairObs],
    t_inj: u64,
    t_scn: impl Fn(u64) -> f64,
) -> (Option<Contact>, Option<Contact>) {
    // the simulated chair's pose does not change at all while it stands
    const STILL_M: f64 = 1e-4;
    const STILL_RAD: f64 = 1e-4;
    let (mut moved_into, mut walked_into) = (None, None);
    for (k, o) in obs.iter().enumerate() {
        let pose = (o.x_m, o.y_m, o.yaw_rad);
        let Some((kind, item)) = footprint_hit(scenario, chair, pose, t_scn(o.rx_ns)) else {
            continue;
        };
        let still = k > 0 && {
            let p = obs[k - 1];
            (p.x_m - o.x_m).hypot(p.y_m - o.y_m) < STILL_M
                && (p.yaw_rad - o.yaw_rad).abs() < STILL_RAD
        };
        let contact = Contact {
            obstacle: scenario.item_label(item),
            at_ms: (o.rx_ns as f64 - t_inj as f64) / NS_PER_MS as f64,
            speed_mps: o.speed_mps,
        };
        let slot = if still && kind == ObstacleKind::Mover {
            &mut walked_into
        } else {
            &mut moved_into
        };
        if slot.is_none() {
            *slot = Some(contact);
        }
        if moved_into.is_some() && walked_into.is_some() {
            break;
        }
    }
    (moved_into, walked_into)
}

/// Counts sequence gaps and repeats per publisher, in arrival order.
fn lost_and_duplicated<K: PartialEq + Copy>(samples: &[(K, u64)]) -> (u64, u64) {
    let mut last: Vec<(K, u64)> = Vec::new();
    let (mut lost, mut dup) = (0u64, 0u64);
    for &(k, seq) in samples {
        match last.iter_mut().find(|(p, _)| *p == k) {
            Some((_, prev)) => {
                if seq > *prev {
                    lost += seq - *prev - 1;
                    *prev = seq;
                } else {
                    dup += 1;
                }
            }
            None => last.push((k, seq)),
        }
    }
    (lost, dup)
}

// ---------------------------------------------------------------------------------------------
// the observer
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
struct ChairObs {
    /// when the campaign's observer read the state (its poll, and later still when the
    /// observer waits for the CPU)
    rx_ns: u64,
    /// when the actuator made the state ([`sent_ns`]): the stop times count from this
    sent_ns: u64,
    gate: Option<GateState>,
    valid: bool,
    speed_mps: f32,
    x_m: f64,
    y_m: f64,
    yaw_rad: f64,
    reason: u32,
}

#[derive(Debug, Clone)]
struct HealthObs {
    rx_ns: u64,
    services: Vec<(String, ServiceState, u32)>,
}

type PublisherKey = iceoryx2::identifiers::UniquePublisherId;

struct Probe {
    chair: iceoryx2::port::subscriber::Subscriber<ipc::Service, ChairState, ()>,
    drive: iceoryx2::port::subscriber::Subscriber<ipc::Service, DriveCommand, ()>,
    health: iceoryx2::port::subscriber::Subscriber<ipc::Service, SystemHealth, ()>,
    chair_obs: Vec<ChairObs>,
    drive_obs: Vec<(u64, PublisherKey, u64)>,
    health_obs: Vec<HealthObs>,
    // the node goes last: ports first
    _node: Node<ipc::Service>,
}

impl Probe {
    fn new(prefix: &str) -> anyhow::Result<Self> {
        let cfg = iox2_config(prefix)?;
        let node = NodeBuilder::new()
            .name(&"fault-campaign".try_into()?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("campaign node: {e:?}"))?;
        let chair = open_topic::<ChairState>(&node, &CHAIR_STATE)?
            .subscriber_builder()
            .buffer_size(CHAIR_STATE.subscriber_buffer)
            .create()
            .map_err(|e| anyhow::anyhow!("subscribe chair/state: {e:?}"))?;
        let drive = open_topic::<DriveCommand>(&node, &CONTROL_DRIVE)?
            .subscriber_builder()
            .buffer_size(CONTROL_DRIVE.subscriber_buffer)
            .create()
            .map_err(|e| anyhow::anyhow!("subscribe control/drive: {e:?}"))?;
        let health = open_topic::<SystemHealth>(&node, &SYSTEM_HEALTH)?
            .subscriber_builder()
            .buffer_size(SYSTEM_HEALTH.subscriber_buffer)
            .create()
            .map_err(|e| anyhow::anyhow!("subscribe system/health: {e:?}"))?;
        Ok(Self {
            chair,
            drive,
            health,
            chair_obs: Vec::new(),
            drive_obs: Vec::new(),
            health_obs: Vec::new(),
            _node: node,
        })
    }

    fn poll(&mut self) {
        let now = monotonic_ns();
        while let Ok(Some(s)) = self.chair.receive() {
            let c = *s;
            // a garbage fault of actuation breaks its states but leaves the gate state
            // readable: the stop is still seen
            self.chair_obs.push(ChairObs {
                rx_ns: now,
                sent_ns: sent_ns(c.header.stamp_ns, now),
                gate: GateState::from_code(c.gate_state),
                valid: c.validate().is_ok(),
                speed_mps: c.applied_speed_mps,
                x_m: c.x_m,
                y_m: c.y_m,
                yaw_rad: c.yaw_rad,
                reason: c.stop_reason,
            });
        }
        while let Ok(Some(s)) = self.drive.receive() {
            self.drive_obs.push((now, s.origin(), s.header.seq));
        }
        while let Ok(Some(s)) = self.health.receive() {
            let h = *s;
            if h.validate().is_err() {
                continue;
            }
            let services = h
                .entries()
                .iter()
                .map(|e| {
                    (
                        decode_name("name", &e.name).unwrap_or("").to_owned(),
                        ServiceState::from_code(e.state).unwrap_or(ServiceState::Failed),
                        e.pid,
                    )
                })
                .collect();
            self.health_obs.push(HealthObs {
                rx_ns: now,
                services,
            });
        }
    }

    /// Keeps memory bounded: forgets observations older than `before_ns`.
    fn forget_before(&mut self, before_ns: u64) {
        self.chair_obs.retain(|o| o.rx_ns >= before_ns);
        self.drive_obs.retain(|o| o.0 >= before_ns);
        let keep_last = self.health_obs.len().saturating_sub(1);
        let mut i = 0;
        self.health_obs.retain(|o| {
            i += 1;
            o.rx_ns >= before_ns || i > keep_last
        });
    }

    fn last_chair(&self) -> Option<&ChairObs> {
        self.chair_obs.last()
    }

    /// Driving without a break since `since_ns` ago, and the last state is fresh.
    fn driving_for(&self, now: u64, for_ns: u64) -> bool {
        let Some(last) = self.last_chair() else {
            return false;
        };
        if !(last.valid && last.gate == Some(GateState::Driving))
            || now.saturating_sub(last.rx_ns) > 60 * NS_PER_MS
        {
            return false;
        }
        let from = now.saturating_sub(for_ns);
        let window: Vec<&ChairObs> = self
            .chair_obs
            .iter()
            .filter(|o| o.rx_ns >= from.saturating_sub(100 * NS_PER_MS))
            .collect();
        window.first().is_some_and(|o| o.rx_ns <= from)
            && window
                .iter()
                .all(|o| o.valid && o.gate == Some(GateState::Driving))
    }

    fn service(&self, name: &str) -> Option<(ServiceState, u32)> {
        self.health_obs.last().and_then(|h| {
            h.services
                .iter()
                .find(|(n, _, _)| n == name)
                .map(|(_, s, p)| (*s, *p))
        })
    }

    fn all_running(&self) -> bool {
        self.health_obs.last().is_some_and(|h| {
            h.services
                .iter()
                .all(|(_, s, _)| *s == ServiceState::Running)
        })
    }
}

// ---------------------------------------------------------------------------------------------
// one run of the scenario
// ---------------------------------------------------------------------------------------------

struct EventsTail {
    path: PathBuf,
    pos: u64,
    events: Vec<Value>,
}

impl EventsTail {
    fn poll(&mut self) {
        let Ok(mut f) = std::fs::File::open(&self.path) else {
            return;
        };
        if f.seek(SeekFrom::Start(self.pos)).is_err() {
            return;
        }
        let mut reader = BufReader::new(f);
        let mut line = String::new();
        while let Ok(n) = reader.read_line(&mut line) {
            if n == 0 || !line.ends_with('\n') {
                break;
            }
            if let Ok(v) = serde_json::from_str::<Value>(&line) {
                self.events.push(v);
            }
            self.pos += n as u64;
            line.clear();
        }
    }

    fn find_after(&self, from: usize, pred: impl Fn(&Value) -> bool) -> Option<usize> {
        self.events
            .iter()
            .skip(from)
            .position(pred)
            .map(|i| i + from)
    }
}

fn event_kind(v: &Value) -> &str {
    v["event"].as_str().unwrap_or("")
}

struct ScenarioRun {
    prefix: String,
    child: Child,
    events: EventsTail,
    probe: Probe,
    run_start_ns: u64,
    injections: usize,
}

impl ScenarioRun {
    fn start(opts: &CampaignOptions, index: usize, extra: &[&str]) -> anyhow::Result<Self> {
        let prefix = format!(
            "fsc{}r{}x{:x}_",
            std::process::id(),
            index,
            monotonic_ns() & 0xff_ffff
        );
        // named by the prefix: a second campaign in the same folder never reads an older
        // run's log
        let events_path = opts
            .work_dir
            .join(format!("run{index:03}-{prefix}events.jsonl"));
        let log_path = opts
            .work_dir
            .join(format!("run{index:03}-{prefix}launcher.log"));
        let _ = std::fs::remove_file(&events_path);
        let log = std::fs::File::create(&log_path)
            .with_context(|| format!("create {}", log_path.display()))?;
        let mut cmd = Command::new(&opts.freespace_bin);
        cmd.arg("run")
            .arg("--config")
            .arg(&opts.config)
            .arg("--prefix")
            .arg(&prefix)
            .arg("--events")
            .arg(&events_path)
            .arg("--quiet")
            .arg("--fault-injection")
            .args(extra)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log);
        if let Some(s) = &opts.scenario {
            cmd.arg("--scenario").arg(s);
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("start {}", opts.freespace_bin.display()))?;
        let mut events = EventsTail {
            path: events_path,
            pos: 0,
            events: Vec::new(),
        };
        let t0 = monotonic_ns();
        let run_start_ns = loop {
            events.poll();
            if let Some(i) = events.find_after(0, |e| event_kind(e) == "run_started") {
                break events.events[i]["mono_ns"].as_u64().unwrap_or(t0);
            }
            if let Ok(Some(status)) = child.try_wait() {
                anyhow::bail!(
                    "the launcher exited ({status}) before the run started; see {}",
                    log_path.display()
                );
            }
            if monotonic_ns() - t0 > 30_000 * NS_PER_MS {
                let _ = child.kill();
                let _ = child.wait();
                anyhow::bail!(
                    "the run did not start within 30 s; see {}",
                    log_path.display()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let probe = Probe::new(&prefix)?;
        Ok(Self {
            prefix,
            child,
            events,
            probe,
            run_start_ns,
            injections: 0,
        })
    }

    fn probe(&mut self) -> &mut Probe {
        &mut self.probe
    }

    fn poll(&mut self) {
        self.probe.poll();
        self.events.poll();
    }

    /// Polls for `d`.
    fn watch(&mut self, d: Duration) {
        let until = monotonic_ns() + d.as_nanos() as u64;
        while monotonic_ns() < until {
            self.poll();
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Stops the launcher (SIGTERM; SIGKILL after 20 s) and lists the files it left.
    fn stop(self) -> RunRecord {
        let Self {
            prefix,
            mut child,
            probe,
            ..
        } = self;
        // the observer leaves first: its node's files are the run's too
        drop(probe);
        stop_child(prefix, &mut child)
    }
}

/// SIGTERM to the launcher, SIGKILL after 20 s; then the files its prefix left.
fn stop_child(prefix: String, child: &mut Child) -> RunRecord {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let t0 = monotonic_ns();
    let exit_code = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status.code(),
            Ok(None) if monotonic_ns() - t0 > 20_000 * NS_PER_MS => {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            Err(_) => break None,
        }
    };
    let files_left = leftover_files(&prefix, &search_roots());
    // what is left is reported, then removed: the next run must not inherit it
    let _ = service_runtime::cleanup::remove_files(&files_left);
    RunRecord {
        prefix,
        exit_code,
        files_left,
    }
}

// ---------------------------------------------------------------------------------------------
// the campaign
// ---------------------------------------------------------------------------------------------

struct Campaign<'a> {
    opts: &'a CampaignOptions,
    scenario: Scenario,
    /// the chair's body, as the run's referee judges it
    footprint: Footprint,
    rng: Rng,
    report: CampaignReport,
    runs_started: usize,
}

fn validate(opts: &CampaignOptions, cfg: &RunConfig) -> Result<(), CampaignError> {
    let range = |field, value: u64, min, max| {
        if (min..=max).contains(&value) {
            Ok(())
        } else {
            Err(CampaignError::OutOfRange {
                field,
                value,
                min,
                max,
            })
        }
    };
    range("trials", opts.trials as u64, 1, 1000)?;
    range("injections_per_run", opts.injections_per_run as u64, 1, 50)?;
    range("fault_hold_ms", opts.fault_hold_ms, 100, 10_000)?;
    range("drive_timeout_s", opts.drive_timeout_s, 5, 600)?;
    let known: Vec<&str> = cfg.services.iter().map(|s| s.name.as_str()).collect();
    let only_services = opts.only.iter().map(|(s, _)| s);
    for name in opts
        .services
        .iter()
        .chain(opts.cap_service.iter())
        .chain(only_services)
    {
        if !known.contains(&name.as_str()) {
            return Err(CampaignError::UnknownService {
                name: name.clone(),
                known: known.join(", "),
            });
        }
    }
    if opts.kinds.contains(&FaultKind::Resume)
        || opts.only.iter().any(|(_, k)| *k == FaultKind::Resume)
    {
        return Err(CampaignError::ResumeIsNotAFault);
    }
    Ok(())
}

/// Runs the campaign.
pub fn run_campaign(opts: &CampaignOptions) -> anyhow::Result<CampaignReport> {
    let cfg = RunConfig::load(&opts.config)?;
    validate(opts, &cfg)?;
    let (_, scenario) = run_scenario(&cfg, opts.scenario.as_deref())?
        .ok_or_else(|| CampaignError::NoScenario("[capture] source is not \"sim\"".into()))?;
    std::fs::create_dir_all(&opts.work_dir)
        .with_context(|| format!("create {}", opts.work_dir.display()))?;
    let services: Vec<String> = if opts.services.is_empty() {
        cfg.services.iter().map(|s| s.name.clone()).collect()
    } else {
        opts.services.clone()
    };
    let kinds: Vec<FaultKind> = if opts.kinds.is_empty() {
        CAMPAIGN_KINDS.to_vec()
    } else {
        opts.kinds.clone()
    };
    let started = monotonic_ns();
    let mut c = Campaign {
        opts,
        scenario: scenario.clone(),
        footprint: Footprint::from_config(&cfg.referee),
        rng: Rng::new(opts.seed),
        report: CampaignReport {
            scenario: scenario.info.name.clone(),
            load: (load_average(), String::new()),
            ..CampaignReport::default()
        },
        runs_started: 0,
    };
    let matrix: Vec<(String, FaultKind)> = if opts.only.is_empty() {
        services
            .iter()
            .flat_map(|s| kinds.iter().map(move |k| (s.clone(), *k)))
            .collect()
    } else {
        opts.only.clone()
    };
    let mut cells: Vec<(String, FaultKind)> = Vec::new();
    for _ in 0..opts.trials {
        cells.extend(matrix.iter().cloned());
    }
    let mut run: Option<ScenarioRun> = None;
    for (n, (service, kind)) in cells.iter().enumerate() {
        tracing::info!(
            trial = n + 1,
            of = cells.len(),
            service = %service,
            kind = kind.as_str(),
            "fault campaign"
        );
        let trial = c.trial_with_retries(&mut run, service, *kind)?;
        c.report.trials.push(trial);
    }
    if let Some(r) = run.take() {
        let record = r.stop();
        c.report.runs.push(record);
    }
    if let Some(service) = &opts.cap_service {
        let cap = c.restart_cap(service)?;
        c.report.cap = Some(cap);
    }
    if opts.launcher_death {
        let death = c.launcher_death(&cfg)?;
        c.report.launcher_death = Some(death);
    }
    c.report.duration_s = (monotonic_ns() - started) as f64 * 1e-9;
    c.report.load.1 = load_average();
    Ok(c.report)
}

impl Campaign<'_> {
    fn start_run(&mut self, extra: &[&str]) -> anyhow::Result<ScenarioRun> {
        let index = self.runs_started;
        self.runs_started += 1;
        ScenarioRun::start(self.opts, index, extra)
    }

    fn near_goal(&self, run: &ScenarioRun) -> bool {
        let (Some(goal), Some(last)) = (self.scenario.goal, run.probe.last_chair()) else {
            return false;
        };
        (goal.x_m - last.x_m).hypot(goal.y_m - last.y_m) < GOAL_MARGIN_M + goal.radius_m
    }

    /// Waits until the chair has driven for a while with every service running; false when
    /// it does not within the drive timeout (or gets near the goal).
    fn wait_driving(&self, run: &mut ScenarioRun) -> bool {
        let t0 = monotonic_ns();
        let timeout = self.opts.drive_timeout_s * 1_000 * NS_PER_MS;
        loop {
            run.poll();
            let now = monotonic_ns();
            if self.near_goal(run) || !run.alive() {
                return false;
            }
            let p = run.probe();
            if p.driving_for(now, DRIVING_BEFORE_NS) && p.all_running() {
                return true;
            }
            if now - t0 > timeout {
                return false;
            }
            p.forget_before(now.saturating_sub(5_000 * NS_PER_MS));
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn trial_with_retries(
        &mut self,
        slot: &mut Option<ScenarioRun>,
        service: &str,
        kind: FaultKind,
    ) -> anyhow::Result<Trial> {
        let mut fresh_runs = 0;
        loop {
            let needs_new = match slot.as_mut() {
                None => true,
                Some(r) => r.injections >= self.opts.injections_per_run || !r.alive(),
            };
            if needs_new {
                if let Some(r) = slot.take() {
                    let record = r.stop();
                    self.report.runs.push(record);
                }
                *slot = Some(self.start_run(&[])?);
                fresh_runs += 1;
            }
            let Some(run) = slot.as_mut() else {
                continue;
            };
            if self.wait_driving(run) {
                // a random moment while driving
                let delay = self.rng.below(800);
                run.watch(Duration::from_millis(delay));
                let now = monotonic_ns();
                if run.probe().driving_for(now, DRIVING_BEFORE_NS) {
                    run.injections += 1;
                    let index = self.runs_started - 1;
                    return Ok(self.inject(run, index, service, kind));
                }
                continue;
            }
            // no driving in this run any more: a fresh one, but not forever
            if let Some(r) = slot.take() {
                let record = r.stop();
                self.report.runs.push(record);
            }
            if fresh_runs >= 3 {
                return Ok(Trial {
                    error: Some("the chair did not drive in three fresh runs".into()),
                    ..Trial::new(service, kind, self.runs_started.saturating_sub(1))
                });
            }
        }
    }

    fn request(
        prefix: &str,
        kind: ControlKind,
        service: &str,
        fault: Option<FaultKind>,
    ) -> Result<(), String> {
        let req = control::build_request(kind, service, fault, None).map_err(|e| e.to_string())?;
        let resp = control::send(prefix, req, Duration::from_secs(3)).map_err(|e| e.to_string())?;
        if resp.ok == 1 {
            Ok(())
        } else {
            Err(resp.text().to_owned())
        }
    }

    fn inject(
        &mut self,
        run: &mut ScenarioRun,
        index: usize,
        service: &str,
        kind: FaultKind,
    ) -> Trial {
        let mut trial = Trial {
            driving_at_injection: true,
            speed_mps: run.probe().last_chair().map_or(0.0, |c| c.speed_mps),
            ..Trial::new(service, kind, index)
        };
        let old_pid = run.probe().service(service).map_or(0, |(_, p)| p);
        let events_from = run.events.events.len();
        let t_req = monotonic_ns();
        if let Err(e) = Self::request(&run.prefix, ControlKind::Fault, service, Some(kind)) {
            trial.error = Some(format!("fault request refused: {e}"));
            return trial;
        }
        // the injection time is the launcher's: when it sent the signal or the request
        let mut t_inj = t_req;
        let mut resumed = false;
        let mut stop_ns: Option<u64> = None;
        let mut restart_ns: Option<u64> = None;
        let mut drive_ns: Option<u64> = None;
        let deadline = t_req + TRIAL_WATCH_NS;
        let hold_ns = self.opts.fault_hold_ms * NS_PER_MS;
        let mut found_inj = false;
        loop {
            run.poll();
            let now = monotonic_ns();
            if !found_inj {
                if let Some(i) = run.events.find_after(events_from, |e| {
                    event_kind(e) == "fault_injected" && e["service"] == service
                }) {
                    t_inj = run.events.events[i]["mono_ns"].as_u64().unwrap_or(t_req);
                    found_inj = true;
                }
            }
            if !restarts(kind) && !resumed && now >= t_inj + hold_ns {
                if let Err(e) = Self::request(
                    &run.prefix,
                    ControlKind::Fault,
                    service,
                    Some(FaultKind::Resume),
                ) {
                    trial.error = Some(format!("resume refused: {e}"));
                }
                resumed = true;
            }
            let p = run.probe();
            if stop_ns.is_none() {
                stop_ns = first_stop(&p.chair_obs, t_inj, now).map(|(t, link)| {
                    trial.stop_by_link = link;
                    t
                });
            }
            if restart_ns.is_none() && restarts(kind) {
                restart_ns = p
                    .health_obs
                    .iter()
                    .filter(|h| h.rx_ns >= t_inj)
                    .find(|h| {
                        h.services.iter().any(|(n, s, pid)| {
                            n == service && *s == ServiceState::Running && *pid != old_pid
                        })
                    })
                    .map(|h| h.rx_ns);
            }
            if let (Some(stop), None) = (stop_ns, drive_ns) {
                drive_ns = p
                    .chair_obs
                    .iter()
                    .find(|o| o.rx_ns > stop && o.valid && o.gate == Some(GateState::Driving))
                    .map(|o| o.rx_ns);
            }
            let restarted = restart_ns.is_some() || !restarts(kind);
            if (drive_ns.is_some() && restarted && (resumed || restarts(kind))) || now > deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        if !found_inj {
            trial.error = Some("no fault_injected event in the launcher's log".into());
        }
        let run_start_ns = run.run_start_ns;
        let p = &run.probe;
        trial.stop_ms = stop_ns.map(|t| ms(t.saturating_sub(t_inj)));
        trial.restart_ms = restart_ns.map(|t| ms(t.saturating_sub(t_inj)));
        trial.drive_ms = drive_ns.map(|t| ms(t.saturating_sub(t_inj)));
        let t_scn = |rx: u64| rx.saturating_sub(run_start_ns) as f64 * 1e-9;
        let contact_obs: Vec<&ChairObs> = p
            .chair_obs
            .iter()
            .filter(|o| o.rx_ns + 1_000 * NS_PER_MS >= t_inj && o.valid)
            .collect();
        (trial.contact, trial.walked_into) =
            classify_contacts(&self.scenario, &self.footprint, &contact_obs, t_inj, t_scn);
        let window: Vec<(PublisherKey, u64)> = p
            .drive_obs
            .iter()
            .filter(|o| o.0 + 500 * NS_PER_MS >= t_inj)
            .map(|o| (o.1, o.2))
            .collect();
        let (lost, dup) = lost_and_duplicated(&window);
        trial.lost_commands = lost;
        trial.duplicated_commands = dup;
        trial.stop_reason = p
            .chair_obs
            .iter()
            .find(|o| o.rx_ns >= t_inj && o.gate != Some(GateState::Driving))
            .and_then(|o| ipc_types::StopReason::from_code(o.reason));
        tracing::info!(
            service,
            kind = kind.as_str(),
            stop_ms = ?trial.stop_ms,
            link = trial.stop_by_link,
            reason = trial.stop_reason.map_or("?", |r| r.as_str()),
            restart_ms = ?trial.restart_ms,
            drive_ms = ?trial.drive_ms,
            contact = ?trial.contact,
            walked_into = ?trial.walked_into,
            "trial done"
        );
        let now = monotonic_ns();
        run.probe()
            .forget_before(now.saturating_sub(2_000 * NS_PER_MS));
        trial
    }

    fn restart_cap(&mut self, service: &str) -> anyhow::Result<CapRecord> {
        let mut run = self.start_run(&[])?;
        let mut record = CapRecord {
            service: service.to_owned(),
            crashes: 0,
            failed: false,
            stayed_stopped: false,
            hold_ms: 0.0,
        };
        let t0 = monotonic_ns();
        let timeout = 120_000 * NS_PER_MS;
        let mut last_pid = 0;
        let mut failed_at: Option<u64> = None;
        while monotonic_ns() - t0 < timeout {
            run.poll();
            if let Some(i) = run.events.find_after(0, |e| {
                event_kind(e) == "service_failed" && e["service"] == service
            }) {
                failed_at = Some(run.events.events[i]["mono_ns"].as_u64().unwrap_or(0));
                break;
            }
            if let Some((ServiceState::Running, pid)) = run.probe().service(service) {
                let crash = Some(FaultKind::Crash);
                if pid != last_pid
                    && Self::request(&run.prefix, ControlKind::Fault, service, crash).is_ok()
                {
                    record.crashes += 1;
                    last_pid = pid;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if let Some(at) = failed_at {
            record.failed = true;
            let hold = Duration::from_secs(3);
            run.watch(hold);
            let p = run.probe();
            let drove = p
                .chair_obs
                .iter()
                .any(|o| o.rx_ns >= at && o.gate == Some(GateState::Driving));
            let failed_now = p
                .service(service)
                .is_some_and(|(s, _)| s == ServiceState::Failed);
            record.stayed_stopped = !drove && failed_now;
            record.hold_ms = ms(monotonic_ns().saturating_sub(at));
        }
        let r = run.stop();
        self.report.runs.push(r);
        Ok(record)
    }

    fn launcher_death(&mut self, cfg: &RunConfig) -> anyhow::Result<LauncherDeathRecord> {
        let mut run = self.start_run(&[])?;
        let drove = self.wait_driving(&mut run);
        let children = crate::orphans::read_run_record(&cfg.launcher.run_dir, &run.prefix)
            .map(|r| r.children)
            .unwrap_or_default();
        let t_kill = monotonic_ns();
        let _ = run.child.kill();
        let _ = run.child.wait();
        let mut record = LauncherDeathRecord {
            stop_ms: None,
            reason: String::new(),
            children_gone_ms: None,
            orphans_left: 0,
            files_before_cleanup: 0,
            files_after_cleanup: 0,
        };
        if !drove {
            record.reason = "the chair was not driving; launcher killed anyway".into();
        }
        let t_end = t_kill + 10_000 * NS_PER_MS;
        while monotonic_ns() < t_end {
            run.poll();
            let p = run.probe();
            if record.stop_ms.is_none() {
                if let Some((t, _)) = first_stop(&p.chair_obs, t_kill, monotonic_ns()) {
                    record.stop_ms = Some(ms(t - t_kill));
                    record.reason = p
                        .chair_obs
                        .iter()
                        .find(|o| o.rx_ns >= t_kill && o.gate != Some(GateState::Driving))
                        .and_then(|o| ipc_types::StopReason::from_code(o.reason))
                        .map_or("drive link timeout", |r| r.as_str())
                        .to_owned();
                }
            }
            if record.children_gone_ms.is_none()
                && children
                    .iter()
                    .all(|&pid| !crate::orphans::process_alive(pid))
            {
                record.children_gone_ms = Some(ms(monotonic_ns() - t_kill));
            }
            if record.stop_ms.is_some() && record.children_gone_ms.is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let ScenarioRun {
            prefix: dead_prefix,
            probe,
            ..
        } = run;
        drop(probe);
        record.orphans_left = children
            .iter()
            .filter(|&&pid| crate::orphans::process_alive(pid))
            .count();
        record.files_before_cleanup = leftover_files(&dead_prefix, &search_roots()).len();
        // the next launcher cleans up what the dead one left
        let next = self.start_run(&["--duration", "3"])?;
        let mut next = next;
        next.watch(Duration::from_millis(500));
        record.files_after_cleanup = leftover_files(&dead_prefix, &search_roots()).len();
        let r = next.stop();
        self.report.runs.push(r);
        let leftover = leftover_files(&dead_prefix, &search_roots());
        let _ = service_runtime::cleanup::remove_files(&leftover);
        self.report.runs.push(RunRecord {
            prefix: dead_prefix,
            exit_code: None,
            files_left: leftover,
        });
        Ok(record)
    }
}

/// The first stop after `t_inj`: a non-driving gate state, or a silence of `chair/state`
/// longer than the link timeout (then the last state before it plus the timeout). Times are
/// the states' [`ChairObs::sent_ns`]: when the actuator went to `stopping`, and for a
/// silence the last state the actuator made (its drive frame of the same cycle is the last
/// the link saw from that state on; the link's own last frame may be up to one 50 Hz period
/// later). `now` is the time of the observation, so a silence still going on counts once it
/// is long enough. A silence counts only when it began at most [`SILENCE_SLACK_NS`] before
/// the injection (the actuator's last state of a 50 Hz stream); one that began earlier is
/// the machine starving the actuator, not the fault, and the stop is then the gate's.
fn first_stop(obs: &[ChairObs], t_inj: u64, now: u64) -> Option<(u64, bool)> {
    let counts = |gap_start: u64| gap_start.saturating_add(SILENCE_SLACK_NS) >= t_inj;
    let mut prev = obs
        .iter()
        .rev()
        .find(|o| o.sent_ns < t_inj)
        .map_or(t_inj, |o| o.sent_ns);
    for o in obs.iter().filter(|o| o.sent_ns >= t_inj) {
        if o.sent_ns.saturating_sub(prev) > LINK_TIMEOUT_NS && counts(prev) {
            return Some((prev + LINK_TIMEOUT_NS, true));
        }
        if o.gate != Some(GateState::Driving) {
            return Some((o.sent_ns, false));
        }
        prev = o.sent_ns;
    }
    if now.saturating_sub(prev) > LINK_TIMEOUT_NS && counts(prev) {
        return Some((prev + LINK_TIMEOUT_NS, true));
    }
    None
}

// ---------------------------------------------------------------------------------------------
// the report
// ---------------------------------------------------------------------------------------------

/// The figures of one cell of the matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// the service
    pub service: String,
    /// the fault
    pub kind: FaultKind,
    /// trials with figures
    pub trials: usize,
    /// trials without figures (with the first error)
    pub errors: (usize, Option<String>),
    /// stop times, ms
    pub stop_ms: Vec<f64>,
    /// trials that never stopped
    pub not_stopped: usize,
    /// trials whose stop was the drive link's timeout
    pub link_stops: usize,
    /// trials in which the chair moved into an obstacle
    pub contacts: usize,
    /// trials in which a moving obstacle walked into the standing chair
    pub walked_into: usize,
    /// restart times, ms
    pub restart_ms: Vec<f64>,
    /// trials that should restart and did not
    pub not_restarted: usize,
    /// drive-again times, ms
    pub drive_ms: Vec<f64>,
    /// trials that did not drive again
    pub not_driving: usize,
    /// lost commands, all trials
    pub lost: u64,
    /// duplicated commands, all trials
    pub duplicated: u64,
}

impl Cell {
    /// Every trial stopped within the kind's target, with no contact.
    pub fn stop_target_met(&self) -> bool {
        self.trials > 0
            && self.not_stopped == 0
            && self.contacts == 0
            && self.stop_ms.iter().all(|&t| t <= stop_target_ms(self.kind))
    }

    /// Every trial restarted within 1 s and drove again within 2 s (kinds that restart).
    pub fn recovery_target_met(&self) -> bool {
        let restart_ok = !restarts(self.kind)
            || (self.not_restarted == 0 && self.restart_ms.iter().all(|&t| t <= RESTART_TARGET_MS));
        let drive_ok = !restarts(self.kind)
            || (self.not_driving == 0 && self.drive_ms.iter().all(|&t| t <= DRIVE_TARGET_MS));
        self.trials > 0 && restart_ok && drive_ok
    }
}

impl CampaignReport {
    /// The cells, in the order of the trials.
    pub fn cells(&self) -> Vec<Cell> {
        let mut order: Vec<(String, FaultKind)> = Vec::new();
        let mut by: HashMap<(String, u32), Cell> = HashMap::new();
        for t in &self.trials {
            let key = (t.service.clone(), t.kind as u32);
            let cell = by.entry(key).or_insert_with(|| {
                order.push((t.service.clone(), t.kind));
                Cell {
                    service: t.service.clone(),
                    kind: t.kind,
                    trials: 0,
                    errors: (0, None),
                    stop_ms: Vec::new(),
                    not_stopped: 0,
                    link_stops: 0,
                    contacts: 0,
                    walked_into: 0,
                    restart_ms: Vec::new(),
                    not_restarted: 0,
                    drive_ms: Vec::new(),
                    not_driving: 0,
                    lost: 0,
                    duplicated: 0,
                }
            });
            if t.error.is_some() && t.stop_ms.is_none() {
                cell.errors.0 += 1;
                if cell.errors.1.is_none() {
                    cell.errors.1 = t.error.clone();
                }
                continue;
            }
            cell.trials += 1;
            match t.stop_ms {
                Some(s) => cell.stop_ms.push(s),
                None => cell.not_stopped += 1,
            }
            cell.link_stops += usize::from(t.stop_by_link);
            cell.contacts += usize::from(t.contact.is_some());
            cell.walked_into += usize::from(t.walked_into.is_some());
            if restarts(t.kind) {
                match t.restart_ms {
                    Some(r) => cell.restart_ms.push(r),
                    None => cell.not_restarted += 1,
                }
            }
            match t.drive_ms {
                Some(d) => cell.drive_ms.push(d),
                None => cell.not_driving += 1,
            }
            cell.lost += t.lost_commands;
            cell.duplicated += t.duplicated_commands;
        }
        order
            .into_iter()
            .filter_map(|(s, k)| by.remove(&(s, k as u32)))
            .collect()
    }

    /// Files left by any run.
    pub fn files_left(&self) -> usize {
        self.runs.iter().map(|r| r.files_left.len()).sum()
    }

    /// The report as Markdown tables.
    pub fn markdown(&self) -> String {
        let f = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{x:.0}"));
        let mut out = String::new();
        let _ = writeln!(
            out,
            "Scenario `{}`; {} trials in {} runs, {:.0} s; load average {} at the start, {} at the end.\n",
            self.scenario,
            self.trials.len(),
            self.runs.len(),
            self.duration_s,
            self.load.0,
            self.load.1
        );
        let _ = writeln!(
            out,
            "| service | fault | trials | stop p50 ms | stop max ms | target ms | stopped, no contact | restart p50 ms | restart max ms | drive again p50 ms | drive again max ms | lost cmds | dup cmds | targets |"
        );
        let _ = writeln!(
            out,
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for c in self.cells() {
            let stopped = format!(
                "{}/{}{}{}{}",
                c.trials - c.not_stopped - c.contacts.min(c.trials - c.not_stopped),
                c.trials,
                if c.link_stops > 0 {
                    format!(" ({} by link timeout)", c.link_stops)
                } else {
                    String::new()
                },
                if c.contacts > 0 {
                    format!(", {} contact", c.contacts)
                } else {
                    String::new()
                },
                if c.walked_into > 0 {
                    format!(", {} walked into while standing", c.walked_into)
                } else {
                    String::new()
                }
            );
            let verdict = match (c.stop_target_met(), c.recovery_target_met()) {
                _ if c.trials == 0 => {
                    format!("no figures: {}", c.errors.1.clone().unwrap_or_default())
                }
                (true, true) => "met".into(),
                (false, true) => "stop not met".into(),
                (true, false) => "recovery not met".into(),
                (false, false) => "stop and recovery not met".into(),
            };
            let (restart_p50, restart_max) = if restarts(c.kind) {
                (
                    f(quantile(&c.restart_ms, 0.5)),
                    format!(
                        "{}{}",
                        f(quantile(&c.restart_ms, 1.0)),
                        if c.not_restarted > 0 {
                            format!(" ({} never)", c.not_restarted)
                        } else {
                            String::new()
                        }
                    ),
                )
            } else {
                ("n/a".into(), "n/a".into())
            };
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {:.0} | {} | {} | {} | {} | {}{} | {} | {} | {} |",
                c.service,
                c.kind.as_str(),
                c.trials,
                f(quantile(&c.stop_ms, 0.5)),
                f(quantile(&c.stop_ms, 1.0)),
                stop_target_ms(c.kind),
                stopped,
                restart_p50,
                restart_max,
                f(quantile(&c.drive_ms, 0.5)),
                f(quantile(&c.drive_ms, 1.0)),
                if c.not_driving > 0 {
                    format!(" ({} never)", c.not_driving)
                } else {
                    String::new()
                },
                c.lost,
                c.duplicated,
                verdict
            );
        }
        let _ = writeln!(out);
        let contacts: Vec<String> = self
            .trials
            .iter()
            .flat_map(|t| {
                let line = |what: &str, c: &Contact| {
                    format!(
                        "- {} {} (run {}): {what} {} at {:+.0} ms from the injection, applied speed {:.2} m/s",
                        t.service,
                        t.kind.as_str(),
                        t.run,
                        c.obstacle,
                        c.at_ms,
                        c.speed_mps
                    )
                };
                t.contact
                    .iter()
                    .map(move |c| line("the chair moved into", c))
                    .chain(
                        t.walked_into
                            .iter()
                            .map(move |c| line("the standing chair was walked into by", c)),
                    )
                    .collect::<Vec<_>>()
            })
            .collect();
        if !contacts.is_empty() {
            let _ = writeln!(out, "Contacts:\n");
            for c in contacts {
                let _ = writeln!(out, "{c}");
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(
            out,
            "Shared-memory files left after the runs: {} (in {} runs).\n",
            self.files_left(),
            self.runs.len()
        );
        for r in self.runs.iter().filter(|r| !r.files_left.is_empty()) {
            let names: Vec<String> = r
                .files_left
                .iter()
                .map(|p| p.display().to_string())
                .collect();
            let _ = writeln!(out, "- run `{}`: {}", r.prefix, names.join(", "));
        }
        if let Some(cap) = &self.cap {
            let _ = writeln!(
                out,
                "Restart cap: {} crashed {} times; failed: {}; the chair stayed stopped for the {:.0} ms watched after the failure: {}.\n",
                cap.service,
                cap.crashes,
                if cap.failed { "yes" } else { "no" },
                cap.hold_ms,
                if cap.stayed_stopped { "yes" } else { "no" }
            );
        }
        if let Some(d) = &self.launcher_death {
            let _ = writeln!(
                out,
                "Launcher killed (SIGKILL) while driving: actuator stopping after {} ms ({}); every child gone after {} ms; orphans left {}; files of the dead run {} before the next `freespace run`, {} after it started.\n",
                f(d.stop_ms),
                d.reason,
                f(d.children_gone_ms),
                d.orphans_left,
                d.files_before_cleanup,
                d.files_after_cleanup
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(rx_ms: u64, gate: GateState) -> ChairObs {
        ChairObs {
            rx_ns: rx_ms * NS_PER_MS,
            sent_ns: rx_ms * NS_PER_MS,
            gate: Some(gate),
            valid: true,
            speed_mps: 0.5,
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
            reason: 0,
        }
    }

    #[test]
    fn the_stop_is_the_first_non_driving_state_or_a_silence() {
        let ms_ = NS_PER_MS;
        let o = vec![
            obs(0, GateState::Driving),
            obs(20, GateState::Driving),
            obs(40, GateState::Driving),
            obs(60, GateState::Stopping),
        ];
        assert_eq!(first_stop(&o, 30 * ms_, 70 * ms_), Some((60 * ms_, false)));
        // silence after the injection: the last state + the link timeout
        let o = vec![obs(0, GateState::Driving), obs(20, GateState::Driving)];
        assert_eq!(first_stop(&o, 30 * ms_, 100 * ms_), None);
        assert_eq!(first_stop(&o, 30 * ms_, 200 * ms_), Some((120 * ms_, true)));
        let o = vec![obs(20, GateState::Driving), obs(300, GateState::Stopped)];
        assert_eq!(first_stop(&o, 30 * ms_, 400 * ms_), Some((120 * ms_, true)));
        // a silence that began long before the injection is a starved actuator, not the
        // fault: the stop is the gate's
        let o = vec![
            obs(0, GateState::Driving),
            obs(150, GateState::Driving),
            obs(170, GateState::Stopping),
        ];
        assert_eq!(
            first_stop(&o, 90 * ms_, 200 * ms_),
            Some((170 * ms_, false))
        );
    }

    #[test]
    fn stops_count_from_the_actuators_stamps_not_the_observers_reading() {
        let ms_ = NS_PER_MS;
        // read 14 ms late (a loaded observer): the silence began at the stamp
        let late = |stamp_ms: u64, gate| ChairObs {
            rx_ns: (stamp_ms + 14) * ms_,
            sent_ns: sent_ns(stamp_ms * ms_, (stamp_ms + 14) * ms_),
            ..obs(0, gate)
        };
        let o = vec![late(0, GateState::Driving), late(20, GateState::Driving)];
        assert_eq!(first_stop(&o, 30 * ms_, 200 * ms_), Some((120 * ms_, true)));
        let o = vec![late(20, GateState::Driving), late(40, GateState::Stopping)];
        assert_eq!(first_stop(&o, 30 * ms_, 100 * ms_), Some((40 * ms_, false)));
        // a stamp after the reading, or frozen long before it, is not believed
        assert_eq!(sent_ns(120 * ms_, 100 * ms_), 100 * ms_);
        assert_eq!(sent_ns(10 * ms_, 100 * ms_), 100 * ms_);
        assert_eq!(sent_ns(60 * ms_, 100 * ms_), 60 * ms_);
    }

    #[test]
    fn sequence_gaps_and_repeats_count_per_publisher() {
        let s = [
            (1u8, 5),
            (1, 6),
            (2, 0),
            (1, 8),
            (2, 1),
            (1, 8),
            (2, 1),
            (2, 4),
        ];
        assert_eq!(lost_and_duplicated(&s), (1 + 2, 2));
    }

    #[test]
    fn quantiles_use_the_nearest_rank() {
        let v = [30.0, 10.0, 20.0, 40.0];
        assert_eq!(quantile(&v, 0.5), Some(20.0));
        assert_eq!(quantile(&v, 1.0), Some(40.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn the_footprint_meets_a_wall_only_when_it_overlaps() {
        let text = r#"
[scenario]
name = "t"
[world]
[[world.walls]]
from = [-2.0, 1.05]
to = [12.0, 1.05]
thickness_m = 0.1
"#;
        let s = capture::scenario::parse_scenario(text, "test").expect("scenario");
        let chair = Footprint::from_config(&crate::config::RefereeSection::default());
        assert!(!footprint_contact(&s, &chair, (0.0, 0.0, 0.0), 0.0));
        assert!(footprint_contact(&s, &chair, (0.0, 0.8, 0.0), 0.0));
        // turned across the corridor, 1.10 m long: the front reaches the wall
        assert!(footprint_contact(
            &s,
            &chair,
            (0.0, 0.5, std::f64::consts::FRAC_PI_2),
            0.0
        ));
        // the referee's body: 0.85 m ahead of the base, 0.25 m behind it
        assert!(footprint_contact(
            &s,
            &chair,
            (0.0, 0.2, std::f64::consts::FRAC_PI_2),
            0.0
        ));
        assert!(!footprint_contact(
            &s,
            &chair,
            (0.0, 0.7, -std::f64::consts::FRAC_PI_2),
            0.0
        ));
    }

    fn at(t_s: f64, x_m: f64, y_m: f64, speed_mps: f32) -> ChairObs {
        ChairObs {
            rx_ns: (t_s * 1e9) as u64,
            sent_ns: (t_s * 1e9) as u64,
            x_m,
            y_m,
            speed_mps,
            ..obs(0, GateState::Driving)
        }
    }

    #[test]
    fn a_mover_walking_into_the_standing_chair_is_told_from_the_chair_moving_into_it() {
        let text = r#"
[scenario]
name = "t"
[world]
[[world.walls]]
name = "wall"
from = [-2.0, -1.05]
to = [12.0, -1.05]
thickness_m = 0.1
[[world.movers]]
name = "person"
size_m = [0.4, 0.5, 1.7]
from = [0.0, 2.0]
to = [0.0, -0.6]
speed_mps = 1.0
start_s = 0.0
"#;
        let s = capture::scenario::parse_scenario(text, "test").expect("scenario");
        let chair = Footprint::from_config(&crate::config::RefereeSection::default());
        let t_scn = |rx: u64| rx as f64 * 1e-9;
        let t_inj = 500 * NS_PER_MS;
        // standing at the origin: the person (0.5 m wide, walking -y at 1 m/s from y = 2)
        // reaches the footprint's left side (y = 0.32) at about t = 1.43 s
        let standing: Vec<ChairObs> = (0..10)
            .map(|i| at(1.0 + 0.1 * f64::from(i), 0.0, 0.0, 0.0))
            .collect();
        let refs: Vec<&ChairObs> = standing.iter().collect();
        let (moved, walked) = classify_contacts(&s, &chair, &refs, t_inj, t_scn);
        assert_eq!(moved, None);
        let walked = walked.expect("the person walked into the chair");
        assert_eq!(walked.obstacle, "'person' (world.movers[0])");
        assert!((walked.at_ms - 1000.0).abs() < 1.0, "{walked:?}");
        // moving towards the wall at y = -1.0 (footprint half width 0.32): the chair's doing
        let moving: Vec<ChairObs> = (0..8)
            .map(|i| at(0.1 * f64::from(i), 6.0, -0.5 - 0.05 * f64::from(i), 0.5))
            .collect();
        let refs: Vec<&ChairObs> = moving.iter().collect();
        let (moved, walked) = classify_contacts(&s, &chair, &refs, t_inj, t_scn);
        assert_eq!(walked, None);
        let moved = moved.expect("the chair moved into the wall");
        assert_eq!(moved.obstacle, "'wall' (world.walls[0])");
        // standing against the wall after driving into it is still the chair's contact
        let mut stuck = moving.clone();
        stuck.push(at(0.8, 6.0, -0.85, 0.0));
        let refs: Vec<&ChairObs> = stuck.iter().skip(7).collect();
        let (moved, walked) = classify_contacts(&s, &chair, &refs, t_inj, t_scn);
        assert!(moved.is_some() && walked.is_none());
    }

    #[test]
    fn cells_and_targets() {
        let t = |kind, stop, restart, drive| Trial {
            stop_ms: stop,
            restart_ms: restart,
            drive_ms: drive,
            ..Trial::new("stereo", kind, 0)
        };
        let report = CampaignReport {
            trials: vec![
                t(FaultKind::Crash, Some(40.0), Some(600.0), Some(1500.0)),
                t(FaultKind::Crash, Some(120.0), Some(700.0), Some(1600.0)),
                t(FaultKind::Garbage, Some(250.0), None, Some(1900.0)),
            ],
            ..CampaignReport::default()
        };
        let cells = report.cells();
        assert_eq!(cells.len(), 2);
        assert!(!cells[0].stop_target_met(), "120 ms > 100 ms");
        assert!(cells[0].recovery_target_met());
        assert!(cells[1].stop_target_met());
        assert!(cells[1].recovery_target_met(), "garbage needs no restart");
        let md = report.markdown();
        assert!(
            md.contains("| stereo | crash | 2 | 40 | 120 | 100 |"),
            "{md}"
        );
        assert!(md.contains("stop not met"), "{md}");
    }

    #[test]
    fn bad_options_are_refused_with_the_value() {
        let cfg_text = "[[service]]\nname = \"capture\"\nbin = \"/bin/true\"\nsection = \"\"\n";
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.toml");
        std::fs::write(&path, cfg_text).expect("write");
        let cfg = RunConfig::load(&path).expect("config");
        let mut opts = CampaignOptions {
            config: path,
            scenario: None,
            trials: 0,
            services: vec![],
            kinds: vec![],
            only: vec![],
            seed: 1,
            injections_per_run: 4,
            fault_hold_ms: 1000,
            cap_service: None,
            launcher_death: false,
            freespace_bin: PathBuf::from("freespace"),
            work_dir: dir.path().to_owned(),
            drive_timeout_s: 60,
        };
        assert_eq!(
            validate(&opts, &cfg).unwrap_err().to_string(),
            "trials = 0 must be in 1..=1000"
        );
        opts.trials = 1;
        opts.services = vec!["stero".into()];
        assert!(validate(&opts, &cfg)
            .unwrap_err()
            .to_string()
            .contains("\"stero\" is not in the config; services: capture"));
        opts.services.clear();
        opts.kinds = vec![FaultKind::Resume];
        assert_eq!(validate(&opts, &cfg), Err(CampaignError::ResumeIsNotAFault));
        opts.kinds.clear();
        opts.only = vec![("capture".into(), FaultKind::Resume)];
        assert_eq!(validate(&opts, &cfg), Err(CampaignError::ResumeIsNotAFault));
        opts.only = vec![("mapper".into(), FaultKind::Panic)];
        assert!(validate(&opts, &cfg)
            .unwrap_err()
            .to_string()
            .contains("\"mapper\" is not in the config"));
        opts.only = vec![("capture".into(), FaultKind::Panic)];
        assert_eq!(validate(&opts, &cfg), Ok(()));
    }
}
