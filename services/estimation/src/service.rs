//! The estimation service: `map/distance`, `chair/state` and `input/head` in (the head
//! optional only with `head_timeout_ms = 0`), `control/drive` out.
//!
//! One drive command goes out per new distance map (the [`Estimator`]'s decision), and
//! between maps the last decision is repeated at `rate_hz`, so the actuator's 100 ms
//! deadman never fires while the inputs are fresh. A repeat is sent only while the inputs
//! behind it are still fresh ([`hold`]): once the map's camera frame or the chair state is
//! older than the staleness limit, or before the first map, the command is a stop with
//! reason `StaleInputs`; a user-mode decision whose head stream went quiet becomes a stop
//! with reason `HeadLost`. With `head_timeout_ms` set (the default), a head stream that is
//! missing, lost or older than that stops the chair in every mode, also with `HeadLost`:
//! the user's only way to take over is the head, and a chair driving itself while that way
//! is broken (garbage, frozen stamps, a lost sensor) is a chair in doubt.
//!
//! Every sample is validated and its age checked (a dead publisher's unread samples are
//! still delivered); a bad one is skipped with a throttled error naming the problem, and
//! the staleness rule stops the chair if no good one follows. A bad `chair/state` (invalid,
//! or its stamp not advancing) stops the chair at once instead ([`take_chair_state`]): the
//! odometry every decision rests on is in doubt.

use std::path::{Path, PathBuf};
use std::time::Duration;

use ipc_types::{
    ChairState, DistanceMap, DriveCommand, DriveMode, DriveReason, HeadCommand, HeadQuality,
    Header, CHAIR_STATE, CONTROL_DRIVE, DEADMAN_NS, INPUT_HEAD, MAP_DISTANCE, MAP_LOCAL,
};
use serde::Deserialize;
use service_runtime::config::check_range;
use service_runtime::context::create_publisher_with_retry;
use service_runtime::{monotonic_ns, open_topic, ConfigError, ServiceContext, Throttle, Validate};

use crate::{EstimationConfig, EstimationError, Estimator, EstimatorOutput, Goal};

/// The config section.
pub const SECTION: &str = "estimation";
/// The subscriptions are polled at least this often.
const POLL_PERIOD: Duration = Duration::from_millis(2);

/// Where the autonomous mode drives to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalSource {
    /// the `[goal]` point of the run's scenario; straight ahead when there is no scenario
    /// or it has no goal
    #[default]
    Scenario,
    /// straight ahead of the chair, always
    StraightAhead,
    /// the direction of the user's last head command (semi-autonomous)
    UserDirection,
}

/// The `[estimation]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimationServiceConfig {
    /// the estimation stage (`[estimation.estimator]`, the keys of
    /// `estimation.sample.toml`); every field has a default. Its `staleness_limit_ms` is
    /// the one staleness limit of the service: older maps or chair states never give a
    /// drive command.
    #[serde(default)]
    pub estimator: EstimationConfig,
    /// drive commands per second between maps (each new map gives one at once), Hz
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// where the autonomous mode drives to
    #[serde(default)]
    pub goal: GoalSource,
    /// `goal = "scenario"` without the launcher's scenario (`FREESPACE_SCENARIO`): a
    /// scenario file whose `[goal]` to use, relative to the config file
    #[serde(default)]
    pub scenario: Option<PathBuf>,
    /// the head stream is required in every mode: no valid, un-lost `input/head` newer than
    /// this stops the chair (`HeadLost`), ms; 0 requires it only in user mode (for a run
    /// without the user-input service)
    #[serde(default = "default_head_timeout_ms")]
    pub head_timeout_ms: u64,
}

fn default_rate_hz() -> f64 {
    20.0
}

fn default_head_timeout_ms() -> u64 {
    150
}

impl Default for EstimationServiceConfig {
    fn default() -> Self {
        Self {
            estimator: EstimationConfig::default(),
            rate_hz: default_rate_hz(),
            goal: GoalSource::default(),
            scenario: None,
            head_timeout_ms: default_head_timeout_ms(),
        }
    }
}

/// The slowest command rate: two commands per deadman period, so one late command does not
/// stop the chair.
const MIN_RATE_HZ: f64 = 2.0e9 / DEADMAN_NS as f64;

impl Validate for EstimationServiceConfig {
    fn problems(&self) -> Vec<String> {
        let mut p: Vec<String> = self
            .estimator
            .validate()
            .into_iter()
            .map(|m| format!("estimator.{m}"))
            .collect();
        check_range(&mut p, "rate_hz", self.rate_hz, MIN_RATE_HZ, 200.0);
        if self.head_timeout_ms != 0 {
            check_range(&mut p, "head_timeout_ms", self.head_timeout_ms, 40, 1000);
        }
        if self.scenario.is_some() && self.goal != GoalSource::Scenario {
            p.push(format!(
                "scenario = {:?} is read only with goal = \"scenario\" (goal is {:?})",
                self.scenario.as_deref().unwrap_or(Path::new("")),
                self.goal
            ));
        }
        p
    }
}

impl EstimationServiceConfig {
    /// Period of the repeated commands, ns.
    pub fn period_ns(&self) -> u64 {
        (1.0e9 / self.rate_hz) as u64
    }

    /// The head stream's timeout in every mode, ns; none where it is required only in user
    /// mode (`head_timeout_ms = 0`).
    pub fn head_timeout_ns(&self) -> Option<u64> {
        (self.head_timeout_ms != 0).then(|| self.head_timeout_ms * 1_000_000)
    }
}

/// Whether the head stream is broken at `now_ns` for a timeout of `limit_ns`: no valid head
/// command held, the newest older than the limit, or its sensor lost. (The service holds
/// only valid samples: garbage is dropped, so during garbage the held one ages.)
pub fn head_broken(head: Option<&HeadCommand>, now_ns: u64, limit_ns: u64) -> bool {
    head.is_none_or(|h| h.header.age_ns(now_ns) > limit_ns || h.quality == HeadQuality::Lost as u32)
}

/// A file the config names could not be used: a config error (exit code 78), since a
/// restart would not help.
fn file_problem(config_path: &Path, problem: impl std::fmt::Display) -> anyhow::Error {
    ConfigError::Invalid {
        path: config_path.to_owned(),
        section: SECTION.into(),
        problems: vec![problem.to_string()],
    }
    .into()
}

/// The scenario whose goal to use: `launcher_scenario` (the launcher's
/// `FREESPACE_SCENARIO`), else `scenario` relative to the config file.
pub fn scenario_path(
    cfg: &EstimationServiceConfig,
    config_path: &Path,
    launcher_scenario: Option<PathBuf>,
) -> Option<PathBuf> {
    if cfg.goal != GoalSource::Scenario {
        return None;
    }
    launcher_scenario.or_else(|| {
        let base = config_path.parent().unwrap_or(Path::new("."));
        cfg.scenario.as_ref().map(|s| base.join(s))
    })
}

/// The goal a scenario gives: its `[goal]` point in the world (odometry) frame, else
/// straight ahead.
pub fn goal_of_scenario(scenario: &capture::scenario::Scenario) -> Goal {
    match scenario.goal {
        Some(g) => Goal::PointInWorld {
            x_m: g.x_m,
            y_m: g.y_m,
        },
        None => Goal::StraightAhead,
    }
}

/// The goal of this run (see [`GoalSource`]); a scenario that does not load is a config
/// error.
pub fn resolve_goal(cfg: &EstimationServiceConfig, config_path: &Path) -> anyhow::Result<Goal> {
    let launcher_scenario = std::env::var_os(ipc_types::ENV_SCENARIO).map(PathBuf::from);
    match cfg.goal {
        GoalSource::StraightAhead => return Ok(Goal::StraightAhead),
        GoalSource::UserDirection => return Ok(Goal::UserDirection),
        GoalSource::Scenario => {}
    }
    let Some(path) = scenario_path(cfg, config_path, launcher_scenario) else {
        tracing::info!("no scenario: the autonomous goal is straight ahead");
        return Ok(Goal::StraightAhead);
    };
    let scenario =
        capture::scenario::load_scenario(&path).map_err(|e| file_problem(config_path, e))?;
    let goal = goal_of_scenario(&scenario);
    match goal {
        Goal::PointInWorld { x_m, y_m } => tracing::info!(
            scenario = %path.display(),
            x_m,
            y_m,
            "goal: the scenario's point"
        ),
        _ => tracing::info!(
            scenario = %path.display(),
            "the scenario has no [goal]: the autonomous goal is straight ahead"
        ),
    }
    Ok(goal)
}

/// What to publish when no new map has come for a command period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// the last decision again: every input behind it is still fresh
    Repeat,
    /// a stop, for this reason
    Stop(DriveReason),
}

/// Whether the last decision may be repeated at `now_ns`: not before the first map
/// (`last` none), not once its map's camera frame or the newest chair state is older than
/// `limit_ns` (a stop with `StaleInputs`), and not once the head stream is broken
/// ([`head_broken`]; a stop with `HeadLost`): in user mode for `limit_ns`, in every mode for
/// `head_timeout_ns` where that is set. A pure function: the service passes the newest
/// valid samples it holds.
pub fn hold(
    last: Option<&EstimatorOutput>,
    chair: Option<&ChairState>,
    head: Option<&HeadCommand>,
    now_ns: u64,
    limit_ns: u64,
    head_timeout_ns: Option<u64>,
) -> Hold {
    let Some(last) = last else {
        return Hold::Stop(DriveReason::StaleInputs);
    };
    let map_stale =
        last.source_stamp_ns == 0 || now_ns.saturating_sub(last.source_stamp_ns) > limit_ns;
    let chair_stale = chair.is_none_or(|c| c.header.age_ns(now_ns) > limit_ns);
    if map_stale || chair_stale {
        return Hold::Stop(DriveReason::StaleInputs);
    }
    if (last.mode == DriveMode::User && head_broken(head, now_ns, limit_ns))
        || head_timeout_ns.is_some_and(|t| head_broken(head, now_ns, t))
    {
        return Hold::Stop(DriveReason::HeadLost);
    }
    Hold::Repeat
}

/// Which inputs are stale or missing, for the log: the map (by its camera frame's
/// `source_stamp_ns`, 0 when there is none yet) and the chair state.
pub fn stale_inputs_text(
    map_source_ns: u64,
    chair: Option<&ChairState>,
    now_ns: u64,
    limit_ns: u64,
) -> String {
    let ms = |ns: u64| ns / 1_000_000;
    let mut parts = Vec::new();
    if map_source_ns == 0 {
        parts.push("no distance map yet".to_owned());
    } else if now_ns.saturating_sub(map_source_ns) > limit_ns {
        parts.push(format!(
            "the map's camera frame is {} ms old",
            ms(now_ns.saturating_sub(map_source_ns))
        ));
    }
    match chair {
        None => parts.push("no chair state yet".to_owned()),
        Some(c) if c.header.age_ns(now_ns) > limit_ns => parts.push(format!(
            "the chair state is {} ms old",
            ms(c.header.age_ns(now_ns))
        )),
        Some(_) => {}
    }
    if parts.is_empty() {
        parts.push("the inputs could not be used".to_owned());
    }
    format!("{} (limit {} ms)", parts.join(", "), ms(limit_ns))
}

/// A stop built from nothing, for when a command fails validation (valid by construction
/// for any `stamp_ns` > 0).
fn plain_stop(seq: u64, stamp_ns: u64) -> DriveCommand {
    DriveCommand {
        header: Header::new(seq, stamp_ns.max(1), 0),
        mode: DriveMode::Stop as u32,
        speed_mps: 0.0,
        yaw_rate_radps: 0.0,
        p_user: 0.0,
        p_pass: 0.0,
        reason: DriveReason::StaleInputs as u32,
        ..DriveCommand::default()
    }
}

/// The newest valid sample of a stream, by its stamp.
fn keep_newest<T: Copy>(slot: &mut Option<T>, sample: T, stamp_of: impl Fn(&T) -> u64) {
    if slot
        .as_ref()
        .is_none_or(|s| stamp_of(s) <= stamp_of(&sample))
    {
        *slot = Some(sample);
    }
}

/// Why a `chair/state` sample was not taken ([`take_chair_state`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChairStateProblem {
    /// It fails its validation.
    #[error("{0}")]
    Invalid(#[from] ipc_types::MessageError),
    /// Its stamp is not after the newest before it: the actuator's stream is frozen or
    /// replayed (one publisher stamps every state with its monotonic clock).
    #[error("stamp_ns {stamp_ns} is not after the last state's {held_ns} (frozen or replayed)")]
    NotAdvancing {
        /// the sample's stamp
        stamp_ns: u64,
        /// the newest stamp before it
        held_ns: u64,
    },
}

/// The newest good `chair/state`, and the newest stamp any valid state carried (a
/// high-water mark that survives the state being dropped).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ChairSlot {
    /// the state decisions use; none before the first and after a bad one
    pub state: Option<ChairState>,
    /// the newest stamp of a valid state so far, ns (0: none yet)
    pub newest_stamp_ns: u64,
}

/// Takes one `chair/state` sample into `slot`. A sample that fails validation, or whose
/// stamp is not after every stamp before it, empties the slot instead: the actuator that
/// sends it is broken, the odometry is in doubt, and with no chair state every decision is a
/// stop (`StaleInputs`) until a good state arrives, at once rather than when the last good
/// one has grown stale. A frozen stream stays refused for as long as it is frozen (the
/// high-water mark is kept).
pub fn take_chair_state(slot: &mut ChairSlot, sample: ChairState) -> Result<(), ChairStateProblem> {
    let stamp_ns = sample.header.stamp_ns;
    let advancing = if slot.newest_stamp_ns != 0 && stamp_ns <= slot.newest_stamp_ns {
        Err(ChairStateProblem::NotAdvancing {
            stamp_ns,
            held_ns: slot.newest_stamp_ns,
        })
    } else {
        Ok(())
    };
    let checked = sample
        .validate()
        .map_err(ChairStateProblem::from)
        .and(advancing);
    match checked {
        Ok(()) => {
            slot.state = Some(sample);
            slot.newest_stamp_ns = stamp_ns;
        }
        Err(_) => slot.state = None,
    }
    checked
}

/// Throttled logs, one per kind of problem.
#[derive(Debug, Default)]
struct Logs {
    bad_map: Throttle,
    stale_map: Throttle,
    out_of_order: Throttle,
    bad_chair: Throttle,
    bad_head: Throttle,
    failed: Throttle,
    not_sent: Throttle,
    local_not_sent: Throttle,
}

/// Runs the estimation stage until SIGTERM/SIGINT.
pub fn run(
    ctx: &mut ServiceContext,
    cfg: &EstimationServiceConfig,
    config_path: &Path,
) -> anyhow::Result<()> {
    let goal = resolve_goal(cfg, config_path)?;
    let mut est =
        Estimator::new(cfg.estimator.clone()).map_err(|e| anyhow::anyhow!("estimator: {e}"))?;
    est.set_goal(goal);
    let limit_ns = cfg.estimator.staleness_limit_ns();
    let head_timeout_ns = cfg.head_timeout_ns();
    let period_ns = cfg.period_ns();

    let node = ctx.node();
    let map_svc = open_topic::<DistanceMap>(node, &MAP_DISTANCE)?;
    let maps = map_svc
        .subscriber_builder()
        .buffer_size(MAP_DISTANCE.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", MAP_DISTANCE.name))?;
    let chair_svc = open_topic::<ChairState>(node, &CHAIR_STATE)?;
    let chairs = chair_svc
        .subscriber_builder()
        .buffer_size(CHAIR_STATE.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", CHAIR_STATE.name))?;
    let head_svc = open_topic::<HeadCommand>(node, &INPUT_HEAD)?;
    let heads = head_svc
        .subscriber_builder()
        .buffer_size(INPUT_HEAD.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", INPUT_HEAD.name))?;
    let drive_svc = open_topic::<DriveCommand>(node, &CONTROL_DRIVE)?;
    let publisher = create_publisher_with_retry(node, || {
        drive_svc
            .publisher_builder()
            .max_loaned_samples(CONTROL_DRIVE.publisher_loaned)
            .create()
    })
    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", CONTROL_DRIVE.name))?;
    // the fused local map, for observers: nothing waits for it, and it is skipped (never
    // the decision) when it cannot be sent
    let local_svc = open_topic::<ipc_types::LocalMap>(node, &MAP_LOCAL)?;
    let local_publisher = create_publisher_with_retry(node, || {
        local_svc
            .publisher_builder()
            .max_loaned_samples(MAP_LOCAL.publisher_loaned)
            .create()
    })
    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", MAP_LOCAL.name))?;
    let mut local_seq = 0u64;
    tracing::info!(
        rate_hz = cfg.rate_hz,
        staleness_limit_ms = cfg.estimator.staleness_limit_ms,
        decision = ?cfg.estimator.decision_mode,
        "estimation running"
    );

    let mut chair_slot = ChairSlot::default();
    let mut head: Option<HeadCommand> = None;
    let mut last: Option<EstimatorOutput> = None;
    let mut last_state: Option<(DriveMode, DriveReason)> = None;
    let mut seq = 0u64;
    let mut next_hold_ns = monotonic_ns();
    let mut logs = Logs::default();

    // Sends one decision; the next repeat is due a period later.
    let faults = ctx.faults();
    let mut send = |out: &EstimatorOutput,
                    chair: Option<&ChairState>,
                    now: u64,
                    logs: &mut Logs,
                    next_hold_ns: &mut u64| {
        let mut cmd = out.to_drive_command(seq, now.max(1));
        if let Err(e) = cmd.validate() {
            tracing::error!(error = %e, ?cmd, "drive command invalid; sending a stop instead");
            cmd = plain_stop(seq, now);
        }
        faults.tamper(&mut cmd);
        match publisher.send_copy(cmd) {
            Ok(_) => seq += 1,
            Err(e) => {
                if let Some(held) = logs.not_sent.ready(now) {
                    tracing::error!(error = ?e, held, "control/drive not sent");
                }
            }
        }
        let state = (out.mode, out.reason);
        if last_state != Some(state) {
            match (out.mode, out.reason) {
                (DriveMode::Stop, DriveReason::StaleInputs) => tracing::warn!(
                    "commanding stop: {}",
                    stale_inputs_text(out.source_stamp_ns, chair, now, limit_ns)
                ),
                (mode, reason) => {
                    if last_state == Some((DriveMode::Stop, DriveReason::StaleInputs)) {
                        tracing::info!(mode = mode.as_str(), ?reason, "inputs fresh: deciding");
                    }
                    tracing::debug!(
                        mode = mode.as_str(),
                        ?reason,
                        speed_mps = out.speed_mps,
                        yaw_rate_radps = out.yaw_rate_radps,
                        "drive decision changed"
                    );
                }
            }
            last_state = Some(state);
        }
        tracing::trace!(
            seq,
            mode = out.mode.as_str(),
            speed_mps = out.speed_mps,
            "control/drive"
        );
        *next_hold_ns = now.saturating_add(period_ns);
    };

    loop {
        let now = monotonic_ns();
        // the chair state and the head first: a map decides with the newest of both
        loop {
            match chairs.receive() {
                Ok(Some(s)) => {
                    if let Err(problem) = take_chair_state(&mut chair_slot, *s) {
                        if let Some(held) = logs.bad_chair.ready(now) {
                            tracing::error!(
                                held,
                                "chair state rejected: {problem}; no chair state until a good \
                                 one: stopping"
                            );
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "chair/state receive failed");
                    break;
                }
            }
        }
        loop {
            match heads.receive() {
                Ok(Some(s)) => match s.validate() {
                    Ok(()) => keep_newest(&mut head, *s, |h| h.header.stamp_ns),
                    Err(e) => {
                        if let Some(held) = logs.bad_head.ready(now) {
                            tracing::error!(held, "head command rejected: {e}");
                        }
                    }
                },
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "input/head receive failed");
                    break;
                }
            }
        }

        // every new map, in order: one decision each
        loop {
            let sample = match maps.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "map/distance receive failed");
                    break;
                }
            };
            let now = monotonic_ns();
            let map: &DistanceMap = &sample;
            if let Err(e) = map.validate() {
                if let Some(held) = logs.bad_map.ready(now) {
                    tracing::error!(held, seq = map.header.seq, "distance map rejected: {e}");
                }
                continue;
            }
            let src = map.header.source_stamp_ns;
            let age_ns = map.header.source_age_ns(now);
            if age_ns > limit_ns {
                // (a dead publisher's unread sample, or a stage falling behind): it tells
                // nothing new; the repeat rule stops the chair if nothing fresher comes
                if let Some(held) = logs.stale_map.ready(now) {
                    tracing::warn!(
                        held,
                        age_ms = age_ns / 1_000_000,
                        limit_ms = cfg.estimator.staleness_limit_ms,
                        "skipped a stale distance map"
                    );
                }
                continue;
            }
            let chair = chair_slot.state;
            let out = if let Some(c) = chair.as_ref() {
                match est.step(map, c, head.as_ref(), now) {
                    Ok(out) => out,
                    Err(e @ EstimationError::OutOfOrder { .. }) => {
                        if let Some(held) = logs.out_of_order.ready(now) {
                            tracing::warn!(held, "skipped a distance map: {e}");
                        }
                        continue;
                    }
                    Err(e) => {
                        if let Some(held) = logs.failed.ready(now) {
                            tracing::error!(held, "estimation failed on a map; stopping: {e}");
                        }
                        est.stop_output(DriveReason::StaleInputs, src)
                    }
                }
            } else {
                // no chair state yet (the stop's log says so)
                est.stop_output(DriveReason::StaleInputs, src)
            };
            drop(sample);
            // the head stream is required in every mode: broken, the decision is a stop
            let out = match head_timeout_ns {
                Some(t) if out.mode != DriveMode::Stop && head_broken(head.as_ref(), now, t) => {
                    est.stop_output(DriveReason::HeadLost, src)
                }
                _ => out,
            };
            send(&out, chair.as_ref(), now, &mut logs, &mut next_hold_ns);
            last = Some(out);
            match local_publisher.loan() {
                Ok(mut sample) => {
                    if est.local_map_message_into(&mut sample) {
                        sample.header = Header::new(local_seq, monotonic_ns().max(src), src);
                        match sample.send() {
                            Ok(_) => local_seq += 1,
                            Err(e) => {
                                if let Some(held) = logs.local_not_sent.ready(now) {
                                    tracing::warn!(error = ?e, held, "map/local not sent");
                                }
                            }
                        }
                    }
                }
                Err(e) => {
                    if let Some(held) = logs.local_not_sent.ready(now) {
                        tracing::warn!(error = ?e, held, "map/local not loaned");
                    }
                }
            }
        }

        // between maps: repeat the last decision while its inputs are fresh, else stop
        let now = monotonic_ns();
        if now >= next_hold_ns {
            let chair = chair_slot.state;
            let held = hold(
                last.as_ref(),
                chair.as_ref(),
                head.as_ref(),
                now,
                limit_ns,
                head_timeout_ns,
            );
            let out = match held {
                Hold::Repeat => {
                    last.unwrap_or_else(|| est.stop_output(DriveReason::StaleInputs, 0))
                }
                Hold::Stop(reason) => {
                    est.stop_output(reason, last.as_ref().map_or(0, |l| l.source_stamp_ns))
                }
            };
            send(&out, chair.as_ref(), now, &mut logs, &mut next_hold_ns);
        }

        let until_hold = Duration::from_nanos(next_hold_ns.saturating_sub(monotonic_ns()));
        if !ctx.cycle(until_hold.min(POLL_PERIOD)) {
            return Ok(());
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::eval::chair_at;
    use ipc_types::HeadWindow;

    const MS: u64 = 1_000_000;
    const LIMIT: u64 = 250 * MS;

    fn parse(text: &str) -> EstimationServiceConfig {
        toml::from_str(text).unwrap()
    }

    fn decision(mode: DriveMode, reason: DriveReason, src: u64) -> EstimatorOutput {
        let est = Estimator::new(EstimationConfig::default()).unwrap();
        EstimatorOutput {
            mode,
            speed_mps: if mode == DriveMode::Stop { 0.0 } else { 0.4 },
            reason,
            ..est.stop_output(reason, src)
        }
    }

    fn head_at(stamp_ns: u64, quality: HeadQuality) -> HeadCommand {
        HeadCommand {
            header: Header::new(0, stamp_ns, 0),
            raw_voltage_v: [2.5, 2.5],
            window: HeadWindow::Command as u32,
            quality: quality as u32,
            forward_cmd: 0.5,
            ..HeadCommand::default()
        }
    }

    #[test]
    fn an_empty_section_takes_every_default_and_is_valid() {
        let cfg = parse("");
        assert_eq!(cfg, EstimationServiceConfig::default());
        assert!(cfg.problems().is_empty());
        assert_eq!(cfg.period_ns(), 50 * MS);
        assert_eq!(cfg.goal, GoalSource::Scenario);
    }

    #[test]
    fn the_shipped_config_section_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/freespace.toml");
        let cfg: EstimationServiceConfig = service_runtime::load_section(&path, SECTION).unwrap();
        assert!(cfg.rate_hz >= MIN_RATE_HZ);
        assert_eq!(cfg.goal, GoalSource::Scenario);
    }

    #[test]
    fn every_problem_is_listed_with_its_field() {
        let cfg = parse(
            "rate_hz = 5.0\ngoal = \"straight_ahead\"\nscenario = \"s.toml\"\n\
             [estimator]\npass_threshold = 2.0\nstaleness_limit_ms = 0\n",
        );
        let p = cfg.problems();
        assert_eq!(p.len(), 4, "{p:#?}");
        assert!(p.iter().any(|s| s.starts_with("rate_hz = 5 must be in 20")));
        assert!(p.iter().any(|s| s.starts_with("estimator.pass_threshold")));
        assert!(p
            .iter()
            .any(|s| s.starts_with("estimator.staleness_limit_ms: 0")));
        assert!(p
            .iter()
            .any(|s| s.starts_with("scenario = \"s.toml\" is read only")));
        let nan = parse("rate_hz = nan\n");
        assert_eq!(nan.problems().len(), 1);
    }

    #[test]
    fn unknown_keys_are_errors_at_both_levels() {
        let top = toml::from_str::<EstimationServiceConfig>("rate = 20.0\n").unwrap_err();
        assert!(top.to_string().contains("rate"), "{top}");
        let inner =
            toml::from_str::<EstimationServiceConfig>("[estimator]\nbogus_m = 1.0\n").unwrap_err();
        assert!(inner.to_string().contains("bogus_m"), "{inner}");
    }

    #[test]
    fn the_goal_comes_from_the_launchers_scenario_else_the_configured_one() {
        let cfg = parse("scenario = \"worlds/a.toml\"\n");
        let config = Path::new("/etc/freespace/freespace.toml");
        assert_eq!(
            scenario_path(&cfg, config, Some(PathBuf::from("/run/b.toml"))),
            Some(PathBuf::from("/run/b.toml"))
        );
        assert_eq!(
            scenario_path(&cfg, config, None),
            Some(PathBuf::from("/etc/freespace/worlds/a.toml"))
        );
        assert_eq!(scenario_path(&parse(""), config, None), None);
        let straight = parse("goal = \"straight_ahead\"\n");
        assert_eq!(
            scenario_path(&straight, config, Some(PathBuf::from("/run/b.toml"))),
            None
        );
    }

    #[test]
    fn a_scenario_goal_is_a_point_in_the_world_and_none_is_straight_ahead() {
        let with = capture::scenario::parse_scenario(
            "[scenario]\nname = \"g\"\n[goal]\nx_m = 6.0\ny_m = 0.3\n",
            "with",
        )
        .unwrap();
        assert_eq!(
            goal_of_scenario(&with),
            Goal::PointInWorld { x_m: 6.0, y_m: 0.3 }
        );
        let without = capture::scenario::parse_scenario("[scenario]\nname = \"n\"\n", "n").unwrap();
        assert_eq!(goal_of_scenario(&without), Goal::StraightAhead);
    }

    #[test]
    fn resolve_goal_reads_the_configured_scenario_and_a_bad_one_is_a_config_error() {
        // (the launcher's variable is not set in unit tests)
        if std::env::var_os(ipc_types::ENV_SCENARIO).is_some() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("freespace.toml");
        std::fs::write(
            dir.path().join("g.toml"),
            "[scenario]\nname = \"g\"\n[goal]\nx_m = 4.0\ny_m = -1.0\n",
        )
        .unwrap();
        let cfg = parse("scenario = \"g.toml\"\n");
        assert_eq!(
            resolve_goal(&cfg, &config).unwrap(),
            Goal::PointInWorld {
                x_m: 4.0,
                y_m: -1.0
            }
        );
        assert_eq!(
            resolve_goal(&parse("goal = \"user_direction\"\n"), &config).unwrap(),
            Goal::UserDirection
        );
        let missing = parse("scenario = \"nope.toml\"\n");
        let err = resolve_goal(&missing, &config).unwrap_err();
        assert_eq!(
            service_runtime::exit_code(&Err(err)),
            service_runtime::EXIT_CONFIG
        );
    }

    #[test]
    fn nothing_is_repeated_before_the_first_map() {
        let chair = chair_at(0.0, 0.0, 0.0, 1000 * MS);
        assert_eq!(
            hold(None, Some(&chair), None, 1001 * MS, LIMIT, None),
            Hold::Stop(DriveReason::StaleInputs)
        );
    }

    #[test]
    fn a_drive_decision_is_repeated_only_while_its_map_and_the_chair_state_are_fresh() {
        let src = 1000 * MS;
        let auto = decision(DriveMode::Auto, DriveReason::Freespace, src);
        let fresh_chair = |now: u64| chair_at(0.0, 0.0, 0.0, now - 10 * MS);
        let now = src + LIMIT;
        assert_eq!(
            hold(Some(&auto), Some(&fresh_chair(now)), None, now, LIMIT, None),
            Hold::Repeat
        );
        // the map's frame is one nanosecond past the limit
        let now = src + LIMIT + 1;
        assert_eq!(
            hold(Some(&auto), Some(&fresh_chair(now)), None, now, LIMIT, None),
            Hold::Stop(DriveReason::StaleInputs)
        );
        // the chair state is stale, or missing
        let now = src + 100 * MS;
        let old_chair = chair_at(0.0, 0.0, 0.0, now - LIMIT - 1);
        assert_eq!(
            hold(Some(&auto), Some(&old_chair), None, now, LIMIT, None),
            Hold::Stop(DriveReason::StaleInputs)
        );
        assert_eq!(
            hold(Some(&auto), None, None, now, LIMIT, None),
            Hold::Stop(DriveReason::StaleInputs)
        );
        // a decision without a source frame is never repeated
        let unsourced = decision(DriveMode::Auto, DriveReason::Freespace, 0);
        assert_eq!(
            hold(
                Some(&unsourced),
                Some(&fresh_chair(now)),
                None,
                now,
                LIMIT,
                None
            ),
            Hold::Stop(DriveReason::StaleInputs)
        );
    }

    #[test]
    fn a_user_decision_is_repeated_only_while_the_head_stream_lives() {
        let src = 1000 * MS;
        let user = decision(DriveMode::User, DriveReason::UserCommand, src);
        let now = src + 60 * MS;
        let chair = chair_at(0.0, 0.0, 0.0, now - 5 * MS);
        let good = head_at(now - 20 * MS, HeadQuality::Good);
        assert_eq!(
            hold(Some(&user), Some(&chair), Some(&good), now, LIMIT, None),
            Hold::Repeat
        );
        for head in [
            None,
            Some(head_at(now - 20 * MS, HeadQuality::Lost)),
            Some(head_at(now - LIMIT - 1, HeadQuality::Good)),
        ] {
            assert_eq!(
                hold(Some(&user), Some(&chair), head.as_ref(), now, LIMIT, None),
                Hold::Stop(DriveReason::HeadLost),
                "{head:?}"
            );
        }
        // in auto mode the head matters only where it is required in every mode
        let auto = decision(DriveMode::Auto, DriveReason::Freespace, src);
        assert_eq!(
            hold(Some(&auto), Some(&chair), None, now, LIMIT, None),
            Hold::Repeat
        );
    }

    #[test]
    fn a_required_head_stream_stops_the_chair_in_every_mode_once_broken() {
        const TIMEOUT: u64 = 150 * MS;
        let src = 1000 * MS;
        let now = src + 60 * MS;
        let chair = chair_at(0.0, 0.0, 0.0, now - 5 * MS);
        let auto = decision(DriveMode::Auto, DriveReason::Freespace, src);
        let fresh = head_at(now - 20 * MS, HeadQuality::Good);
        assert_eq!(
            hold(
                Some(&auto),
                Some(&chair),
                Some(&fresh),
                now,
                LIMIT,
                Some(TIMEOUT)
            ),
            Hold::Repeat
        );
        // garbage is dropped, so the newest valid one ages past the timeout; frozen stamps
        // age the same way; a lost sensor says so itself
        for head in [
            None,
            Some(head_at(now - TIMEOUT - 1, HeadQuality::Good)),
            Some(head_at(now - 20 * MS, HeadQuality::Lost)),
        ] {
            for d in [
                &auto,
                &decision(DriveMode::User, DriveReason::UserCommand, src),
            ] {
                assert_eq!(
                    hold(
                        Some(d),
                        Some(&chair),
                        head.as_ref(),
                        now,
                        LIMIT,
                        Some(TIMEOUT)
                    ),
                    Hold::Stop(DriveReason::HeadLost),
                    "{head:?} {:?}",
                    d.mode
                );
            }
        }
        // the timeout, not the staleness limit: 200 ms is fresh for maps, not for the head
        let aging = head_at(now - 200 * MS, HeadQuality::Good);
        assert!(head_broken(Some(&aging), now, TIMEOUT));
        assert!(!head_broken(Some(&aging), now, LIMIT));
    }

    #[test]
    fn a_broken_chair_state_stream_empties_the_slot_at_once() {
        let mut slot = ChairSlot::default();
        let good = chair_at(0.0, 0.0, 0.0, 100 * MS);
        assert_eq!(take_chair_state(&mut slot, good), Ok(()));
        assert_eq!(slot.state, Some(good));
        let newer = chair_at(0.1, 0.0, 0.0, 120 * MS);
        assert_eq!(take_chair_state(&mut slot, newer), Ok(()));
        // garbage (a NaN pose): no chair state, so the next hold is a stop
        let mut bad = chair_at(0.2, 0.0, 0.0, 140 * MS);
        bad.x_m = f64::NAN;
        assert!(matches!(
            take_chair_state(&mut slot, bad),
            Err(ChairStateProblem::Invalid(_))
        ));
        assert_eq!(slot.state, None);
        let out = decision(DriveMode::Auto, DriveReason::Freespace, 130 * MS);
        assert_eq!(
            hold(Some(&out), slot.state.as_ref(), None, 150 * MS, LIMIT, None),
            Hold::Stop(DriveReason::StaleInputs)
        );
        // a good one again is taken
        let next = chair_at(0.2, 0.0, 0.0, 160 * MS);
        assert_eq!(take_chair_state(&mut slot, next), Ok(()));
        assert_eq!(slot.state, Some(next));
        // frozen stamps (the same stamp again, again and again): refused every time, so
        // the stream cannot flicker back to driving while it stays frozen
        for _ in 0..3 {
            let frozen = chair_at(0.3, 0.0, 0.0, 160 * MS);
            assert_eq!(
                take_chair_state(&mut slot, frozen),
                Err(ChairStateProblem::NotAdvancing {
                    stamp_ns: 160 * MS,
                    held_ns: 160 * MS
                })
            );
            assert_eq!(slot.state, None);
        }
        let text = take_chair_state(&mut slot, chair_at(0.0, 0.0, 0.0, 110 * MS))
            .unwrap_err()
            .to_string();
        assert!(text.contains("not after the last state's"), "{text}");
        // advancing again: taken
        assert_eq!(
            take_chair_state(&mut slot, chair_at(0.0, 0.0, 0.0, 180 * MS)),
            Ok(())
        );
        assert!(slot.state.is_some());
    }

    #[test]
    fn the_head_timeout_is_on_by_default_and_checked() {
        let cfg = parse("rate_hz = 20.0\n");
        assert_eq!(cfg.head_timeout_ns(), Some(150 * MS));
        let off = parse("head_timeout_ms = 0\n");
        assert_eq!(off.head_timeout_ns(), None);
        assert!(off.problems().is_empty());
        let bad = parse("head_timeout_ms = 5\n");
        assert!(
            bad.problems().iter().any(|p| p.contains("head_timeout_ms")),
            "{:?}",
            bad.problems()
        );
    }

    #[test]
    fn the_stale_inputs_text_names_each_stale_or_missing_input() {
        let now = 2000 * MS;
        let fresh = chair_at(0.0, 0.0, 0.0, now - 10 * MS);
        let old = chair_at(0.0, 0.0, 0.0, now - 300 * MS);
        assert_eq!(
            stale_inputs_text(0, None, now, LIMIT),
            "no distance map yet, no chair state yet (limit 250 ms)"
        );
        assert_eq!(
            stale_inputs_text(now - 281 * MS, Some(&fresh), now, LIMIT),
            "the map's camera frame is 281 ms old (limit 250 ms)"
        );
        assert_eq!(
            stale_inputs_text(now - 20 * MS, Some(&old), now, LIMIT),
            "the chair state is 300 ms old (limit 250 ms)"
        );
        assert_eq!(
            stale_inputs_text(now - 20 * MS, Some(&fresh), now, LIMIT),
            "the inputs could not be used (limit 250 ms)"
        );
    }

    #[test]
    fn the_plain_stop_is_a_valid_stop() {
        for stamp in [0, 1, u64::MAX] {
            let c = plain_stop(7, stamp);
            assert!(c.validate().is_ok(), "{c:?}");
            assert_eq!(c.mode, DriveMode::Stop as u32);
        }
    }

    #[test]
    fn only_a_newer_sample_replaces_the_kept_one() {
        let mut slot = None;
        keep_newest(&mut slot, (5u64, 'a'), |s| s.0);
        keep_newest(&mut slot, (3u64, 'b'), |s| s.0);
        assert_eq!(slot, Some((5, 'a')));
        keep_newest(&mut slot, (9u64, 'c'), |s| s.0);
        assert_eq!(slot, Some((9, 'c')));
    }
}
