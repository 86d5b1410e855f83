//! `freespace run`: the executor around the [`Supervisor`] state machine.
//!
//! It spawns, signals and reaps the children, feeds heartbeats, exits and dead nodes into
//! the supervisor, carries out its actions, publishes `system/health`, serves control
//! requests, writes the events log, and on the way out leaves no shared memory behind.

use std::collections::HashMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use ipc_types::{
    decode_name, ChairState, ControlKind, ControlRequest, ControlResponse, DisparityFrameHeader,
    DistanceMap, DriveCommand, DriveMode, DriveReason, FaultKind, GateState, Header, Heartbeat,
    StereoFrameHeader, StopReason, SystemHealth, CHAIR_STATE, CONTROL_DRIVE, LAUNCHER_CONTROL,
    MAP_DISTANCE, MAX_SERVICES, NS_PER_MS, STEREO_DISPARITY, STEREO_FRAME, SYSTEM_HEALTH,
    SYSTEM_HEARTBEAT,
};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::{json, Value};
use service_runtime::{iox2_config, monotonic_ns, open_topic};

use crate::closed_loop::{q4_density, LoopStats};
use crate::config::RunConfig;
use crate::events::EventLog;
use crate::faults::FaultInjector;
use crate::orphans;
use crate::referee::{ChairSample, Footprint, Pose, Referee};
use crate::supervisor::{
    Action, ExitStatusInfo, Input, ServiceSpec, Sig, Supervisor, SupervisorEvent,
};
use crate::verdict::{RunVerdict, Series};
use service_runtime::cleanup::{fresh_prefix, remove_run_files, unexpected_leftovers};

/// Environment variable with the run's start (CLOCK_MONOTONIC ns), for scenario time.
pub const ENV_RUN_START_NS: &str = "FREESPACE_RUN_START_NS";
/// Environment variable with the chair's start pose `x_m,y_m,yaw_rad`.
pub const ENV_START_POSE: &str = "FREESPACE_START_POSE";
/// The supervision loop coming round this much later than its last turn means the launcher
/// did not run (it sleeps one `tick_ms` per turn): the supervisor is told of the stall.
const LAUNCHER_STALL_NS: u64 = 50 * NS_PER_MS;

/// What `freespace run` was asked to do.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// the config file
    pub config: PathBuf,
    /// scenario name or path (overrides `[capture.sim] scenario`)
    pub scenario: Option<String>,
    /// stop after this many seconds
    pub duration_s: Option<f64>,
    /// JSON-lines events log
    pub events: Option<PathBuf>,
    /// iceoryx2 prefix (default: a fresh one)
    pub prefix: Option<String>,
    /// no status line
    pub quiet: bool,
    /// write the verdict as JSON here
    pub json: Option<PathBuf>,
    /// write pictures, the time series and its plot into this folder
    pub out: Option<PathBuf>,
    /// turn on the service-assisted faults for this run (as `[launcher] fault_injection`)
    pub fault_injection: bool,
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// services that ended `failed`
    pub failed_services: Vec<String>,
    /// shared-memory files of the run found after shutdown (and removed)
    pub leftover_files: Vec<PathBuf>,
    /// the prefix the run used
    pub prefix: String,
    /// the verdict of a simulated run (none without a scenario)
    pub verdict: Option<RunVerdict>,
}

/// The address a running launcher leaves for `freespace status` and friends.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunFile {
    /// iceoryx2 prefix of the run
    pub prefix: String,
    /// the launcher's pid
    pub pid: u32,
    /// the config file
    pub config: PathBuf,
    /// pids of the live children (see [`crate::orphans`])
    #[serde(default)]
    pub children: Vec<u32>,
}

/// The file that names the most recent run in `run_dir`.
pub fn current_run_file(run_dir: &Path) -> PathBuf {
    run_dir.join("current.json")
}

struct ScenarioEnv {
    path: PathBuf,
    start_pose: String,
    scenario: capture::scenario::Scenario,
}

/// The scenario a run of `cfg` simulates (`scenario` overrides `[capture.sim] scenario`),
/// loaded, with its absolute path; `None` when the capture source is not the sim.
pub fn run_scenario(
    cfg: &RunConfig,
    scenario: Option<&str>,
) -> anyhow::Result<Option<(PathBuf, capture::scenario::Scenario)>> {
    let Some(capture) = &cfg.capture else {
        return Ok(None);
    };
    if capture.source != capture::service::SourceKind::Sim {
        return Ok(None);
    }
    let base = cfg.path.parent().unwrap_or(Path::new("."));
    let dir = base.join(&capture.sim.scenarios_dir);
    let name = scenario.unwrap_or(&capture.sim.scenario);
    let path = capture::scenario::resolve_scenario(name, &dir);
    let path = std::path::absolute(&path).unwrap_or(path);
    let scenario =
        capture::scenario::load_scenario(&path).with_context(|| format!("scenario {name:?}"))?;
    Ok(Some((path, scenario)))
}

fn scenario_env(cfg: &RunConfig, opts: &RunOptions) -> anyhow::Result<Option<ScenarioEnv>> {
    Ok(
        run_scenario(cfg, opts.scenario.as_deref())?.map(|(path, scenario)| {
            let p = scenario.start;
            ScenarioEnv {
                path,
                start_pose: format!("{},{},{}", p.x_m, p.y_m, p.yaw_rad),
                scenario,
            }
        }),
    )
}

fn sig_of(s: Sig) -> Signal {
    match s {
        Sig::Term => Signal::SIGTERM,
        Sig::Kill => Signal::SIGKILL,
        Sig::Stop => Signal::SIGSTOP,
        Sig::Cont => Signal::SIGCONT,
    }
}

fn send_signal(pid: u32, signal: Signal) -> Result<(), nix::Error> {
    kill(Pid::from_raw(pid as i32), signal)
}

/// Turns a supervisor event into a log line with the service's name instead of its index.
fn event_json(ev: &SupervisorEvent, names: &[String]) -> (String, Value) {
    let mut v = serde_json::to_value(ev)
        .unwrap_or_else(|e| json!({"event": "unserializable", "error": e.to_string()}));
    let kind = v
        .get("event")
        .and_then(Value::as_str)
        .unwrap_or("unknown")
        .to_owned();
    if let Some(obj) = v.as_object_mut() {
        obj.remove("event");
        if let Some(idx) = obj.get("service").and_then(Value::as_u64) {
            let name = names.get(idx as usize).cloned().unwrap_or_default();
            obj.insert("service".into(), json!(name));
        }
    }
    (kind, v)
}

/// The executor's side of the run.
struct Executor {
    cfg: RunConfig,
    prefix: String,
    names: Vec<String>,
    children: HashMap<u32, (usize, Child)>,
    supervisor: Supervisor,
    events: EventLog,
    scenario: Option<ScenarioEnv>,
    run_start_ns: u64,
    iox_cfg: Config,
    /// health must go out now (a death, a hang), not at the next period
    publish_now: bool,
    /// `freespace fault`: signals, and service-assisted faults when the run enables them
    faults: FaultInjector,
    /// this run's record in the run dir, with the live children (see [`crate::orphans`])
    record: RunFile,
}

impl Executor {
    fn spawn(&mut self, service: usize, bin: &Path) -> Result<u32, String> {
        let entry = &self.cfg.services[service];
        let mut cmd = Command::new(bin);
        cmd.arg("--config")
            .arg(&self.cfg.path)
            .args(&entry.args)
            .env(ipc_types::ENV_IOX2_PREFIX, &self.prefix)
            .env(ipc_types::ENV_SERVICE_NAME, &entry.name)
            .env(ipc_types::ENV_CONFIG, &self.cfg.path)
            .env(ENV_RUN_START_NS, self.run_start_ns.to_string())
            .env(
                ipc_types::ENV_FAULT_INJECTION,
                if self.faults.enabled() { "1" } else { "0" },
            )
            .stdin(Stdio::null())
            // Own process group: a Ctrl-C in the terminal reaches only the launcher, which
            // then stops the children in order (no restart race).
            .process_group(0);
        if let Some(s) = &self.scenario {
            cmd.env(ipc_types::ENV_SCENARIO, &s.path)
                .env(ENV_START_POSE, &s.start_pose);
        }
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                // If the launcher dies, every child gets SIGTERM: the actuator ramps the chair
                // to a stop and no stage runs unsupervised.
                nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from)
            });
        }
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", bin.display()))?;
        let pid = child.id();
        self.children.insert(pid, (service, child));
        self.write_record();
        Ok(pid)
    }

    /// Rewrites the run's record with the live children, so a next launcher can clean up
    /// after this one if it dies.
    fn write_record(&mut self) {
        let mut pids: Vec<u32> = self.children.keys().copied().collect();
        pids.sort_unstable();
        self.record.children = pids;
        if let Err(e) = orphans::write_run_record(&self.cfg.launcher.run_dir, &self.record) {
            tracing::warn!(error = %e, "run record not written");
        }
    }

    fn cleanup_dead_nodes(&self, pid: Option<u32>) -> usize {
        let mut dead = Vec::new();
        let r = Node::<ipc::Service>::list(&self.iox_cfg, |state| {
            if let NodeState::Dead(view) = state {
                let node_pid = view
                    .details()
                    .as_ref()
                    .map(|d| d.process_id().value() as u32);
                if pid.is_none() || node_pid == pid {
                    dead.push(view);
                }
            }
            CallbackProgression::Continue
        });
        if let Err(e) = r {
            tracing::warn!(error = ?e, "cannot list iceoryx2 nodes");
        }
        let mut removed = 0;
        for view in dead {
            match view.try_remove_stale_resources() {
                Ok(()) => removed += 1,
                Err(e) => tracing::warn!(error = ?e, "stale iceoryx2 resources not removed"),
            }
        }
        removed
    }

    fn dead_node_pids(&self) -> Vec<u32> {
        let mut pids = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.iox_cfg, |state| {
            if let NodeState::Dead(view) = state {
                if let Some(d) = view.details().as_ref() {
                    pids.push(d.process_id().value() as u32);
                }
            }
            CallbackProgression::Continue
        });
        pids
    }

    /// Carries out actions; returns true when health must be published now.
    fn execute(&mut self, actions: Vec<Action>, now_ns: u64) -> bool {
        let mut publish = false;
        let mut queue: std::collections::VecDeque<Action> = actions.into();
        while let Some(action) = queue.pop_front() {
            match action {
                Action::Spawn { service, bin, .. } => {
                    let input = match self.spawn(service, &bin) {
                        Ok(pid) => Input::Spawned { service, pid },
                        Err(error) => {
                            tracing::error!(service = %self.names[service], %error, "spawn failed");
                            Input::SpawnFailed { service, error }
                        }
                    };
                    queue.extend(self.supervisor.handle(input, monotonic_ns()));
                }
                Action::Signal {
                    pid,
                    signal,
                    service,
                } => {
                    if let Err(e) = send_signal(pid, sig_of(signal)) {
                        tracing::debug!(service = %self.names[service], pid, ?signal, error = %e, "signal not delivered");
                    }
                }
                Action::CleanupDeadNodes { pid, .. } => {
                    self.cleanup_dead_nodes(Some(pid));
                }
                Action::PublishHealth => publish = true,
                Action::Event(ev) => {
                    let (kind, fields) = event_json(&ev, &self.names);
                    let quiet_exit = matches!(&ev, SupervisorEvent::ServiceExited { status, .. }
                        if self.supervisor.is_shutting_down() && status.is_success());
                    match &ev {
                        SupervisorEvent::ServiceExited { .. } if quiet_exit => {
                            tracing::info!(event = %kind, details = %fields, "service event")
                        }
                        SupervisorEvent::ServiceExited { .. }
                        | SupervisorEvent::ServiceHung { .. }
                        | SupervisorEvent::ServiceFailed { .. }
                        | SupervisorEvent::SpawnFailed { .. }
                        | SupervisorEvent::SwapFailed { .. } => {
                            tracing::warn!(event = %kind, details = %fields, "service event")
                        }
                        _ => tracing::info!(event = %kind, details = %fields, "service event"),
                    }
                    self.events.emit(now_ns, &kind, fields);
                }
            }
        }
        publish
    }

    fn reap(&mut self) -> Vec<Input> {
        let mut inputs = Vec::new();
        let mut gone = Vec::new();
        for (&pid, (service, child)) in self.children.iter_mut() {
            match child.try_wait() {
                Ok(Some(status)) => {
                    let status = match (status.code(), status.signal()) {
                        (Some(c), _) => ExitStatusInfo::Code(c),
                        (None, Some(s)) => ExitStatusInfo::Signal(s),
                        (None, None) => ExitStatusInfo::Code(-1),
                    };
                    inputs.push(Input::Exited {
                        service: *service,
                        pid,
                        status,
                    });
                    gone.push(pid);
                }
                Ok(None) => {}
                Err(e) => tracing::warn!(pid, error = %e, "waitpid failed"),
            }
        }
        let changed = !gone.is_empty();
        for pid in gone {
            self.children.remove(&pid);
        }
        if changed {
            self.write_record();
        }
        inputs
    }

    fn health_message(&self, seq: u64, now_ns: u64) -> SystemHealth {
        let mut h = SystemHealth {
            header: Header::new(seq, now_ns, 0),
            service_count: 0,
            shutting_down: u32::from(self.supervisor.is_shutting_down()),
            ..Default::default()
        };
        for (i, e) in self
            .supervisor
            .health(now_ns)
            .iter()
            .take(MAX_SERVICES)
            .enumerate()
        {
            h.services[i] = e.to_wire();
            h.service_count = i as u32 + 1;
        }
        h
    }

    fn status_json(&self, now_ns: u64) -> Value {
        let services: Vec<Value> = self
            .supervisor
            .health(now_ns)
            .iter()
            .map(|e| {
                json!({
                    "name": e.name,
                    "state": e.state.as_str(),
                    "required": e.required,
                    "pid": e.pid,
                    "restarts": e.restarts,
                    "heartbeat_age_ms": if e.last_heartbeat_ns == 0 { Value::Null } else { json!(now_ns.saturating_sub(e.last_heartbeat_ns) / NS_PER_MS) },
                })
            })
            .collect();
        json!({"prefix": self.prefix, "uptime_s": now_ns.saturating_sub(self.run_start_ns) as f64 * 1e-9, "services": services})
    }

    fn handle_control(
        &mut self,
        req: &ControlRequest,
        now_ns: u64,
        stop: &mut bool,
    ) -> ControlResponse {
        let Some(kind) = ControlKind::from_code(req.kind) else {
            return ControlResponse::new(false, &format!("unknown request kind {}", req.kind));
        };
        let service_name = decode_name("service", &req.service).unwrap_or("");
        let service = self.supervisor.service_index(service_name);
        let need_service = || {
            ControlResponse::new(
                false,
                &format!(
                    "no service {service_name:?}; services: {}",
                    self.names.join(", ")
                ),
            )
        };
        match kind {
            ControlKind::Status => {
                ControlResponse::new(true, &self.status_json(now_ns).to_string())
            }
            ControlKind::Stop => {
                *stop = true;
                ControlResponse::new(true, "stopping the run")
            }
            ControlKind::Restart => {
                let Some(service) = service else {
                    return need_service();
                };
                let actions = self
                    .supervisor
                    .handle(Input::RestartRequest { service }, now_ns);
                if self.execute(actions, now_ns) {
                    self.publish_now = true;
                }
                ControlResponse::new(true, &format!("restarting {service_name}"))
            }
            ControlKind::Swap => {
                let Some(service) = service else {
                    return need_service();
                };
                let bin = decode_name("bin_path", &req.bin_path).unwrap_or("");
                let path = PathBuf::from(bin);
                if !path.is_file() {
                    return ControlResponse::new(false, &format!("binary {bin:?} does not exist"));
                }
                let actions = self
                    .supervisor
                    .handle(Input::SwapRequest { service, bin: path }, now_ns);
                if self.execute(actions, now_ns) {
                    self.publish_now = true;
                }
                ControlResponse::new(true, &format!("swapping {service_name} to {bin}"))
            }
            ControlKind::Fault => {
                let Some(service) = service else {
                    return need_service();
                };
                let Some(fault) = FaultKind::from_code(req.fault) else {
                    return ControlResponse::new(
                        false,
                        &format!("unknown fault kind {}", req.fault),
                    );
                };
                let pid = self
                    .supervisor
                    .health(now_ns)
                    .get(service)
                    .and_then(|e| e.pid);
                let Some(pid) = pid else {
                    return ControlResponse::new(
                        false,
                        &format!("{service_name} has no running process"),
                    );
                };
                let name = fault.as_str();
                match self.faults.inject(service_name, pid, fault, monotonic_ns()) {
                    Ok(text) => {
                        self.events.emit(
                            monotonic_ns(),
                            "fault_injected",
                            json!({"service": service_name, "kind": name, "pid": pid}),
                        );
                        tracing::warn!(service = service_name, pid, kind = name, "fault injected");
                        ControlResponse::new(true, &text)
                    }
                    Err(e) => ControlResponse::new(false, &e.to_string()),
                }
            }
        }
    }
}

/// Runs the services of `opts.config` until Ctrl-C, SIGTERM, `freespace stop`, or the
/// duration ends.
pub fn run(opts: &RunOptions) -> anyhow::Result<RunOutcome> {
    let cfg = RunConfig::load(&opts.config)?;
    let scenario = scenario_env(&cfg, opts)?;
    let mut problems = Vec::new();
    let mut specs = Vec::new();
    for s in &cfg.services {
        match cfg.resolve_bin(&s.bin) {
            Ok(bin) => specs.push(ServiceSpec {
                name: s.name.clone(),
                bin,
                policy: s.policy.clone(),
            }),
            Err(e) => problems.push(format!("service {:?}: {e}", s.name)),
        }
    }
    if !problems.is_empty() {
        anyhow::bail!("cannot start the run:\n  - {}", problems.join("\n  - "));
    }
    let prefix = opts.prefix.clone().unwrap_or_else(fresh_prefix);
    let iox_cfg = iox2_config(&prefix)?;
    let node = NodeBuilder::new()
        .name(&"launcher".try_into()?)
        .config(&iox_cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("create the launcher's iceoryx2 node: {e:?}"))?;

    let hb_svc = open_topic::<Heartbeat>(&node, &SYSTEM_HEARTBEAT)?;
    let hb_sub = hb_svc
        .subscriber_builder()
        .buffer_size(SYSTEM_HEARTBEAT.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe heartbeats: {e:?}"))?;
    let health_svc = open_topic::<SystemHealth>(&node, &SYSTEM_HEALTH)?;
    let health_pub = health_svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("publish health: {e:?}"))?;
    let state_svc = open_topic::<ChairState>(&node, &CHAIR_STATE)?;
    let state_sub = state_svc
        .subscriber_builder()
        .buffer_size(CHAIR_STATE.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe chair/state: {e:?}"))?;
    // Read-only views of the pipeline for the referee, the status line and the latency
    // figures. control/drive and map/distance are opened with the services' own sizing;
    // the slice topics are only opened once their publishers made them.
    let drive_svc = open_topic::<DriveCommand>(&node, &CONTROL_DRIVE)?;
    let drive_sub = drive_svc
        .subscriber_builder()
        .buffer_size(CONTROL_DRIVE.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe control/drive: {e:?}"))?;
    let map_svc = open_topic::<DistanceMap>(&node, &MAP_DISTANCE)?;
    let map_sub = map_svc
        .subscriber_builder()
        .buffer_size(MAP_DISTANCE.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe map/distance: {e:?}"))?;
    let mut frame_view: Option<SliceView<u8, StereoFrameHeader>> = None;
    let mut disparity_view: Option<SliceView<u16, DisparityFrameHeader>> = None;
    let control_svc = node
        .service_builder(&LAUNCHER_CONTROL.try_into()?)
        .request_response::<ControlRequest, ControlResponse>()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("open {LAUNCHER_CONTROL}: {e:?}"))?;
    let control = control_svc
        .server_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("control server: {e:?}"))?;

    let fault_injection = opts.fault_injection || cfg.launcher.fault_injection;
    let faults = FaultInjector::new(&node, fault_injection)?;
    if fault_injection {
        tracing::warn!("fault injection is on for this run: services obey fault requests");
    }

    let stop_flag = Arc::new(AtomicBool::new(false));
    {
        let flag = Arc::clone(&stop_flag);
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
            .context("install the Ctrl-C / SIGTERM handler")?;
    }

    std::fs::create_dir_all(&cfg.launcher.run_dir)
        .with_context(|| format!("create run dir {}", cfg.launcher.run_dir.display()))?;
    // a launcher that died left its children's pids and its files: clean them up first
    for dead in orphans::clean_dead_runs(&cfg.launcher.run_dir, std::process::id()) {
        tracing::warn!("{dead}");
    }
    let run_file = RunFile {
        prefix: prefix.clone(),
        pid: std::process::id(),
        config: cfg.path.clone(),
        children: Vec::new(),
    };
    orphans::write_run_record(&cfg.launcher.run_dir, &run_file).with_context(|| {
        format!(
            "write {}",
            orphans::run_record_path(&cfg.launcher.run_dir, &prefix).display()
        )
    })?;
    let current = current_run_file(&cfg.launcher.run_dir);
    std::fs::write(&current, serde_json::to_string(&run_file)?)
        .with_context(|| format!("write {}", current.display()))?;

    let events = EventLog::open(opts.events.as_deref())
        .with_context(|| format!("open events log {:?}", opts.events))?;
    let names: Vec<String> = specs.iter().map(|s| s.name.clone()).collect();
    let mut referee = scenario
        .as_ref()
        .map(|s| Referee::new(s.scenario.clone(), Footprint::from_config(&cfg.referee)));
    let scenario_label = scenario
        .as_ref()
        .map(|s| format!("{} ({})", s.scenario.info.name, s.path.display()));
    let through = scenario.as_ref().and_then(|s| {
        let c = s.scenario.criteria()?;
        let name = c.through?;
        s.scenario.passage(&name).cloned()
    });
    let mut series = Series::new(through);
    let mut last_drive: Option<DriveCommand> = None;
    let mut snapshots = opts.out.as_ref().map(|dir| {
        let mapping = cfg
            .mapping
            .as_ref()
            .map(|m| m.map.clone())
            .unwrap_or_default();
        crate::verdict::Snapshots::new(dir, mapping)
    });
    let run_start_ns = monotonic_ns();
    let mut stats = LoopStats::new(run_start_ns);
    let mut ex = Executor {
        supervisor: Supervisor::new(specs),
        cfg,
        prefix: prefix.clone(),
        names,
        children: HashMap::new(),
        events,
        scenario,
        run_start_ns,
        iox_cfg,
        publish_now: false,
        faults,
        record: run_file,
    };
    tracing::info!(prefix = %prefix, services = %ex.names.join(", "), "run starting");
    ex.events.emit(
        run_start_ns,
        "run_started",
        json!({"prefix": prefix, "config": ex.cfg.path}),
    );

    let tick = Duration::from_millis(ex.cfg.launcher.tick_ms);
    let health_period_ns = ex.cfg.launcher.health_period_ms * NS_PER_MS;
    let scan_period_ns = ex.cfg.launcher.node_scan_period_ms * NS_PER_MS;
    let deadline_ns = opts
        .duration_s
        .map(|s| run_start_ns + (s.max(0.0) * 1e9) as u64);
    let status_line = ex.cfg.launcher.status_line && !opts.quiet;
    let mut health_seq = 0u64;
    let mut last_health_ns = 0u64;
    let mut last_scan_ns = 0u64;
    let mut last_status_ns = run_start_ns;
    let mut shutdown_started: Option<u64> = None;
    let mut last_gate: Option<(GateState, StopReason, Option<DriveReason>)> = None;
    let mut last_chair: Option<ChairState> = None;
    let mut last_open_try_ns = 0u64;
    let mut verdict_logged = false;

    let actions = ex.supervisor.handle(Input::Start, monotonic_ns());
    ex.publish_now |= ex.execute(actions, monotonic_ns());

    let mut last_loop_ns = monotonic_ns();
    loop {
        let now = monotonic_ns();
        let mut inputs = Vec::new();
        // the loop sleeps one tick; coming round far later means this process (and, most
        // likely, the whole machine) did not run: the services could not beat either
        let gap_ns = now.saturating_sub(last_loop_ns);
        if gap_ns > LAUNCHER_STALL_NS {
            tracing::warn!(
                gap_ms = gap_ns / NS_PER_MS,
                "the launcher did not run for a while; heartbeat clocks moved on"
            );
            ex.events.emit(
                now,
                "launcher_stalled",
                json!({"gap_ms": gap_ns / NS_PER_MS}),
            );
            inputs.push(Input::Stalled {
                since_ns: last_loop_ns,
                stall_ns: gap_ns,
            });
        }
        last_loop_ns = now;
        inputs.extend(ex.reap());
        loop {
            match hb_sub.receive() {
                Ok(Some(sample)) => {
                    let hb = *sample;
                    if let Err(e) = hb.validate() {
                        tracing::warn!(error = %e, "rejected heartbeat");
                        continue;
                    }
                    let name = decode_name("service", &hb.service).unwrap_or("");
                    if let Some(service) = ex.supervisor.service_index(name) {
                        inputs.push(Input::Heartbeat {
                            service,
                            pid: hb.pid,
                            seq: hb.header.seq,
                        });
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "heartbeat receive failed");
                    break;
                }
            }
        }
        if now.saturating_sub(last_scan_ns) >= scan_period_ns {
            last_scan_ns = now;
            for pid in ex.dead_node_pids() {
                if let Some((service, _)) = ex.children.get(&pid) {
                    inputs.push(Input::DeadNode {
                        service: *service,
                        pid,
                    });
                }
            }
        }
        let stop_requested =
            stop_flag.load(Ordering::SeqCst) || deadline_ns.is_some_and(|d| now >= d);
        while let Ok(Some(active)) = control.receive() {
            let mut stop = false;
            let resp = ex.handle_control(&active, now, &mut stop);
            if let Err(e) = active.send_copy(resp) {
                tracing::warn!(error = ?e, "control response not sent");
            }
            if stop {
                stop_flag.store(true, Ordering::SeqCst);
            }
        }
        let decided = referee.as_ref().is_some_and(|r| r.verdict().is_decided());
        if decided && !verdict_logged {
            verdict_logged = true;
            if let Some(r) = &referee {
                let (kind, v) = (
                    "verdict",
                    serde_json::to_value(r.verdict()).unwrap_or(Value::Null),
                );
                ex.events.emit(now, kind, v);
                tracing::info!(verdict = ?r.verdict(), "the referee decided; stopping the run");
            }
        }
        let stop_requested = stop_requested || decided;
        if stop_requested && shutdown_started.is_none() {
            tracing::info!("stopping the run");
            shutdown_started = Some(now);
            // what happens while the services stop is not part of the run's figures
            stats.freeze();
            inputs.push(Input::Shutdown);
        }
        inputs.push(Input::Tick);
        for input in inputs {
            let actions = ex.supervisor.handle(input, monotonic_ns());
            ex.publish_now |= ex.execute(actions, monotonic_ns());
        }

        let now = monotonic_ns();
        if ex.publish_now || now.saturating_sub(last_health_ns) >= health_period_ns {
            let msg = ex.health_message(health_seq, now);
            match health_pub.send_copy(msg) {
                Ok(_) => {
                    health_seq += 1;
                    last_health_ns = now;
                    ex.publish_now = false;
                }
                Err(e) => tracing::warn!(error = ?e, "system/health not sent"),
            }
        }

        if now.saturating_sub(last_open_try_ns) >= 200 * NS_PER_MS
            && (frame_view.is_none() || disparity_view.is_none())
        {
            last_open_try_ns = now;
            if frame_view.is_none() {
                frame_view = SliceView::open(&node, &STEREO_FRAME, &prefix);
            }
            if disparity_view.is_none() {
                disparity_view = SliceView::open(&node, &STEREO_DISPARITY, &prefix);
            }
        }
        if let Some(v) = &frame_view {
            while let Ok(Some(sample)) = v.sub.receive() {
                let h = sample.user_header().header;
                stats.frame(h.seq, h.stamp_ns, now);
            }
        }
        if let Some(v) = &disparity_view {
            while let Ok(Some(sample)) = v.sub.receive() {
                let h = sample.user_header().header;
                stats.disparity(h.stamp_ns, h.source_stamp_ns);
                if let Some(d) = q4_density(sample.payload()) {
                    stats.disparity_density(d);
                }
            }
        }
        while let Ok(Some(sample)) = map_sub.receive() {
            if sample.validate().is_err() {
                continue;
            }
            stats.map(sample.header.stamp_ns, sample.header.source_stamp_ns);
            if let Some(u) = sample.unknown_share() {
                stats.map_unknown_share(u);
            }
            if let Some(c) = &last_chair {
                series.map(
                    sample.header.stamp_ns.saturating_sub(run_start_ns) as f64 * 1e-9,
                    &sample,
                    Pose {
                        x_m: c.x_m,
                        y_m: c.y_m,
                        yaw_rad: c.yaw_rad,
                    },
                );
            }
        }
        while let Ok(Some(sample)) = drive_sub.receive() {
            let d = *sample;
            if d.validate().is_err() {
                continue;
            }
            stats.drive(d.header.seq, d.header.stamp_ns, d.header.source_stamp_ns);
            series.drive(
                d.header.stamp_ns.saturating_sub(run_start_ns) as f64 * 1e-9,
                &d,
            );
            last_drive = Some(d);
        }
        stats.expire(now);

        while let Ok(Some(sample)) = state_sub.receive() {
            let s = *sample;
            if s.validate().is_err() {
                continue;
            }
            stats.chair_state(
                s.header.stamp_ns,
                s.header.source_stamp_ns,
                s.applied_command_seq,
            );
            let t_s = s.header.stamp_ns.saturating_sub(run_start_ns) as f64 * 1e-9;
            series.chair(t_s, &s);
            if let Some(r) = referee.as_mut() {
                let before = (r.report().stops.len(), r.report().crossings.len());
                let sample = ChairSample {
                    t_s,
                    pose: Pose {
                        x_m: s.x_m,
                        y_m: s.y_m,
                        yaw_rad: s.yaw_rad,
                    },
                    speed_mps: f64::from(s.applied_speed_mps),
                    gate: GateState::from_code(s.gate_state).unwrap_or(GateState::Stopped),
                    stop_reason: StopReason::from_code(s.stop_reason).unwrap_or(StopReason::None),
                    // why estimation sent the command the gate last had (chair/state)
                    drive_reason: DriveReason::from_code(s.command_reason),
                };
                if let Err(e) = r.observe(&sample) {
                    tracing::warn!(error = %e, "chair state not judged");
                }
                if let Some(snaps) = snapshots.as_mut() {
                    let rep = r.report();
                    if t_s > 1.0 && rep.stops.len() > before.0 && !snaps.has("first-stop") {
                        snaps.want("first-stop");
                    }
                    for c in &rep.crossings[before.1..] {
                        snaps.want(&format!("crossed-{}", c.passage));
                    }
                }
            }
            let gate = GateState::from_code(s.gate_state).unwrap_or(GateState::Stopped);
            let reason = StopReason::from_code(s.stop_reason).unwrap_or(StopReason::None);
            let command_reason = DriveReason::from_code(s.command_reason);
            if last_gate != Some((gate, reason, command_reason)) {
                let down = decode_name("down_service", &s.down_service).unwrap_or("");
                ex.events.emit(
                    s.header.stamp_ns,
                    "actuator_state",
                    json!({"state": gate.as_str(), "reason": reason.as_str(), "command_reason": command_reason.map(DriveReason::as_str), "speed_mps": s.applied_speed_mps, "down_service": down}),
                );
                last_gate = Some((gate, reason, command_reason));
            }
            last_chair = Some(s);
        }

        if let Some(snaps) = snapshots.as_mut() {
            if now.saturating_sub(run_start_ns) > 3_000_000_000 && !snaps.has("start") {
                snaps.want("start");
            }
            if decided && !snaps.has("end") {
                snaps.want("end");
            }
            snaps.take_wanted(&prefix);
        }

        if status_line && now.saturating_sub(last_status_ns) >= 1_000_000_000 {
            last_status_ns = now;
            eprintln!(
                "{}",
                status_text(&ex, last_chair.as_ref(), last_drive.as_ref(), &stats, now)
            );
        }

        if let Some(started) = shutdown_started {
            if ex.supervisor.is_finished() {
                break;
            }
            if now.saturating_sub(started) > ex.cfg.launcher.shutdown_timeout_ms * NS_PER_MS {
                tracing::error!("shutdown timed out; killing the remaining children");
                for (pid, (_, child)) in ex.children.iter_mut() {
                    let _ = send_signal(*pid, Signal::SIGCONT);
                    let _ = child.kill();
                    let _ = child.wait();
                }
                ex.children.clear();
                break;
            }
        }
        std::thread::sleep(tick);
    }

    // Final health: everything stopped (a leftover subscriber sees the run end).
    let now = monotonic_ns();
    let restarts: u32 = ex.supervisor.health(now).iter().map(|e| e.restarts).sum();
    let verdict = referee.as_mut().map(|r| {
        r.finish(now.saturating_sub(run_start_ns) as f64 * 1e-9);
        RunVerdict::new(
            scenario_label.clone().unwrap_or_default(),
            r,
            &stats,
            restarts,
        )
    });
    let _ = health_pub.send_copy(ex.health_message(health_seq, now));
    let failed_services: Vec<String> = ex
        .supervisor
        .health(now)
        .iter()
        .filter(|e| e.state == ipc_types::ServiceState::Failed)
        .map(|e| e.name.clone())
        .collect();
    ex.cleanup_dead_nodes(None);
    ex.events.emit(
        now,
        "run_stopped",
        json!({"failed_services": failed_services}),
    );
    if let (Some(v), Some(path)) = (&verdict, &opts.json) {
        let text = serde_json::to_string_pretty(v)?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("write the verdict to {}", path.display()))?;
    }
    if let Some(snaps) = snapshots.as_mut() {
        snaps.join();
    }
    if let Some(dir) = &opts.out {
        series
            .write(dir)
            .with_context(|| format!("write the time series into {}", dir.display()))?;
        std::fs::write(dir.join("latency.csv"), stats.latency_csv(run_start_ns))
            .with_context(|| format!("write latency.csv into {}", dir.display()))?;
    }
    let _ = std::fs::remove_file(&current);
    drop(frame_view);
    drop(disparity_view);
    drop(drive_sub);
    drop(drive_svc);
    drop(map_sub);
    drop(map_svc);
    let _ = std::fs::remove_file(orphans::run_record_path(&ex.cfg.launcher.run_dir, &prefix));
    drop(control);
    drop(control_svc);
    drop(state_sub);
    drop(state_svc);
    drop(health_pub);
    drop(health_svc);
    drop(hb_sub);
    drop(hb_svc);
    drop(node);
    let (found, failed) = remove_run_files(&prefix);
    let leftovers = unexpected_leftovers(&found);
    if !leftovers.is_empty() {
        let names: Vec<String> = leftovers.iter().map(|f| f.display().to_string()).collect();
        tracing::warn!(files = %names.join(", "), "shared-memory files of the run were left behind; removed them");
    }
    for (f, e) in failed {
        tracing::error!(file = %f.display(), error = %e, "cannot remove a shared-memory file of the run");
    }
    Ok(RunOutcome {
        failed_services,
        leftover_files: leftovers,
        prefix,
        verdict,
    })
}

/// A subscriber of a slice topic the launcher only reads (never creates).
struct SliceView<
    T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static,
    H: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static,
> {
    sub: iceoryx2::port::subscriber::Subscriber<ipc::Service, [T], H>,
    _topic: service_runtime::context::SliceTopic<T, H>,
}

impl<
        T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend,
        H: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend,
    > SliceView<T, H>
{
    fn open(node: &Node<ipc::Service>, qos: &ipc_types::TopicQos, prefix: &str) -> Option<Self> {
        let deadline = std::time::Instant::now();
        match crate::snapshot::open_run_topic::<T, H>(node, qos, prefix, deadline) {
            Ok(Some(topic)) => match crate::snapshot::subscribe(&topic, qos, prefix) {
                Ok(sub) => Some(Self { sub, _topic: topic }),
                Err(e) => {
                    tracing::debug!(error = %e, "not watching {}", qos.name);
                    None
                }
            },
            Ok(None) => None,
            Err(e) => {
                tracing::debug!(error = %e, "not watching {}", qos.name);
                None
            }
        }
    }
}

fn status_text(
    ex: &Executor,
    chair: Option<&ChairState>,
    drive: Option<&DriveCommand>,
    stats: &LoopStats,
    now_ns: u64,
) -> String {
    let t = now_ns.saturating_sub(ex.run_start_ns) as f64 * 1e-9;
    let mode = drive
        .and_then(|d| DriveMode::from_code(d.mode))
        .map_or("-", DriveMode::as_str);
    let chair_text = match chair {
        Some(c) => {
            let gate = GateState::from_code(c.gate_state).unwrap_or(GateState::Stopped);
            let state = if gate == GateState::Driving {
                String::new()
            } else {
                let reason = StopReason::from_code(c.stop_reason).unwrap_or(StopReason::None);
                // a commanded stop says why estimation asked for it (unknown_ahead, ...)
                let why = match DriveReason::from_code(c.command_reason) {
                    Some(d) if reason == StopReason::CommandedStop => format!(": {}", d.as_str()),
                    _ => String::new(),
                };
                format!(" [{} {}{why}]", gate.as_str(), reason.as_str())
            };
            format!(
                "{:+.2} m/s {:+.2} rad/s{state}",
                c.applied_speed_mps, c.applied_yaw_rate_radps
            )
        }
        None => "no chair state".into(),
    };
    let (p_pass, p_user) = drive.map_or(("-".into(), "-".into()), |d| {
        (format!("{:.2}", d.p_pass), format!("{:.2}", d.p_user))
    });
    let e2e = stats
        .recent_end_to_end_ms()
        .map_or("-".into(), |v| format!("{v:.0} ms"));
    let health = ex.supervisor.health(now_ns);
    let restarts: u32 = health.iter().map(|e| e.restarts).sum();
    let down: Vec<String> = health
        .iter()
        .filter(|e| e.state != ipc_types::ServiceState::Running)
        .map(|e| format!("{} {}", e.name, e.state.as_str()))
        .collect();
    let down = if down.is_empty() {
        String::new()
    } else {
        format!(" | {}", down.join(", "))
    };
    format!(
        "[{t:6.1} s] {mode:<4} {chair_text} | P(pass) {p_pass} P(user) {p_user} | {} fps | e2e {e2e} | restarts {restarts}{down}",
        stats.recent_rate_hz()
    )
}
