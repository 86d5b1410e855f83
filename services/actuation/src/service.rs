//! The actuation service: `control/drive` and `system/health` in, the safety gate, the
//! driver, `chair/state` out at 50 Hz and at once when a new command reaches the gate.
//!
//! Between two gate steps (`loop_hz`) the loop looks for a new drive command every
//! [`COMMAND_POLL`] and applies it at once, so a command waits about a millisecond for the
//! driver, not up to a whole period.
//!
//! If the actuator panics, its last words (run by the runtime's panic hook right before the
//! process aborts, see `service_runtime::panic`) put the drive in neutral and publish one
//! `stopping` state with reason `actuator_panic`: the chair stops at the panic, not 100 ms
//! later at the drive link's timeout. When the panic came from inside the driver (the driver
//! is busy) they do nothing and the link's timeout stops the chair.

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::time::Duration;

use anyhow::Context;
use ipc_types::{
    ChairState, DriveCommand, DriveReason, GateState, Header, StopReason, SystemHealth,
    CHAIR_STATE, CHAIR_STATE_PERIOD_NS, CONTROL_DRIVE, SYSTEM_HEALTH,
};
use serde::Deserialize;
use service_runtime::config::check_range;
use service_runtime::context::create_publisher_with_retry;
use service_runtime::{monotonic_ns, open_topic, ServiceContext, Throttle, Validate};

use crate::drivers::serial::{SerialDriverConfig, SerialJoystickDriver};
use crate::drivers::sim::SimDrive;
use crate::drivers::{DriveDriver, Pose2};
use crate::gate::{CommandView, GateConfig, GateInputs, HealthView, SafetyGate};

/// Environment variable with the start pose of the simulated chair, `x_m,y_m,yaw_rad`
/// (the launcher sets it from the scenario).
pub const ENV_START_POSE: &str = "FREESPACE_START_POSE";

/// Which drive the actuator commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriverKind {
    /// the simulated chair (unicycle kinematics)
    Sim,
    /// the serial joystick emulator
    Serial,
}

/// The `[actuation]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuationConfig {
    /// `sim` or `serial`
    pub driver: DriverKind,
    /// gate and driver loop rate, Hz (chair/state goes out at 50 Hz regardless)
    #[serde(default = "default_loop_hz")]
    pub loop_hz: f64,
    /// the safety gate
    #[serde(default)]
    pub gate: GateConfig,
    /// the serial joystick emulator (needed when `driver = "serial"`)
    #[serde(default)]
    pub serial: Option<SerialDriverConfig>,
    /// start pose of the simulated chair, `[x_m, y_m, yaw_rad]` (the scenario's start
    /// overrides it when the launcher runs a scenario)
    #[serde(default)]
    pub sim_start: [f64; 3],
}

/// The gate and driver loop rate when the config does not set one, Hz.
pub const DEFAULT_LOOP_HZ: f64 = 100.0;

fn default_loop_hz() -> f64 {
    DEFAULT_LOOP_HZ
}

impl Validate for ActuationConfig {
    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        check_range(&mut p, "loop_hz", self.loop_hz, 50.0, 1000.0);
        if let Err(gate) = self.gate.validate() {
            p.extend(gate.into_iter().map(|g| format!("gate.{g}")));
        }
        match (self.driver, &self.serial) {
            (DriverKind::Serial, None) => {
                p.push("driver = \"serial\" needs an [actuation.serial] section".into())
            }
            (_, Some(serial)) => {
                if let Err(s) = serial.validate() {
                    p.extend(s.into_iter().map(|s| format!("serial.{s}")));
                }
            }
            _ => {}
        }
        if self.sim_start.iter().any(|v| !v.is_finite()) {
            p.push(format!("sim_start = {:?} must be finite", self.sim_start));
        }
        p
    }
}

/// Parses `x_m,y_m,yaw_rad`.
pub fn parse_pose(text: &str) -> Result<Pose2, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let values: Result<Vec<f64>, _> = parts.iter().map(|s| s.parse::<f64>()).collect();
    match values {
        Ok(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => Ok(Pose2 {
            x_m: v[0],
            y_m: v[1],
            yaw_rad: v[2],
        }),
        _ => Err(format!(
            "pose {text:?} is not three finite numbers x_m,y_m,yaw_rad"
        )),
    }
}

fn open_driver(cfg: &ActuationConfig, start: Pose2) -> anyhow::Result<Box<dyn DriveDriver>> {
    Ok(match cfg.driver {
        DriverKind::Sim => Box::new(SimDrive::new(start)),
        DriverKind::Serial => {
            let serial = cfg
                .serial
                .as_ref()
                .context("driver = \"serial\" needs an [actuation.serial] section")?;
            Box::new(
                SerialJoystickDriver::open(serial).context("open the serial joystick emulator")?,
            )
        }
    })
}

/// Runs the actuator until SIGTERM/SIGINT; on the way out it ramps the chair to a stop and
/// sends the driver to neutral.
pub fn run(ctx: &mut ServiceContext, cfg: &ActuationConfig) -> anyhow::Result<()> {
    let node = ctx.node();
    let drive_svc = open_topic::<DriveCommand>(node, &CONTROL_DRIVE)?;
    let drive_sub = drive_svc
        .subscriber_builder()
        .buffer_size(CONTROL_DRIVE.subscriber_buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", CONTROL_DRIVE.name))?;
    let health_svc = open_topic::<SystemHealth>(node, &SYSTEM_HEALTH)?;
    let health_sub = health_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", SYSTEM_HEALTH.name))?;
    let state_svc = open_topic::<ChairState>(node, &CHAIR_STATE)?;

    // A restarted actuator continues the odometry where the last one left it (the chair did
    // not teleport): chair/state keeps one sample of history.
    let mut start = match std::env::var(ENV_START_POSE) {
        Ok(text) => parse_pose(&text).map_err(|e| anyhow::anyhow!("{ENV_START_POSE}: {e}"))?,
        Err(_) => Pose2 {
            x_m: cfg.sim_start[0],
            y_m: cfg.sim_start[1],
            yaw_rad: cfg.sim_start[2],
        },
    };
    if let Ok(history) = state_svc.subscriber_builder().create() {
        while let Ok(Some(sample)) = history.receive() {
            if sample.validate().is_ok() {
                start = Pose2 {
                    x_m: sample.x_m,
                    y_m: sample.y_m,
                    yaw_rad: sample.yaw_rad,
                };
                tracing::info!(
                    x_m = start.x_m,
                    y_m = start.y_m,
                    "continuing odometry of the previous actuator"
                );
            }
        }
    }
    let state_pub = create_publisher_with_retry(node, || {
        state_svc
            .publisher_builder()
            .max_loaned_samples(CHAIR_STATE.publisher_loaned)
            .create()
    })
    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", CHAIR_STATE.name))?;

    let driver = Rc::new(RefCell::new(open_driver(cfg, start)?));
    let state_pub = Rc::new(state_pub);
    let last_state: Rc<Cell<Option<ChairState>>> = Rc::new(Cell::new(None));
    service_runtime::panic::set_last_words({
        let (driver, state_pub, last_state) = (
            Rc::clone(&driver),
            Rc::clone(&state_pub),
            Rc::clone(&last_state),
        );
        move || {
            panic_stop(&driver, last_state.get(), monotonic_ns(), |state| {
                let _ = state_pub.send_copy(state);
            });
        }
    });
    let mut gate = SafetyGate::new(cfg.gate.clone());
    let period = Duration::from_secs_f64(1.0 / cfg.loop_hz);
    let period_ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX);
    let mut command: Option<CommandView> = None;
    let mut health: Option<HealthView> = None;
    let mut invalid_at: Option<u64> = None;
    let mut driver_fault = false;
    let mut shutting_down = false;
    let mut shutdown_started_ns = 0u64;
    let mut last_ns = monotonic_ns();
    let mut last_state_ns = 0u64;
    let mut state_seq = 0u64;
    let mut last_reported: Option<(GateState, StopReason)> = None;
    let mut last_published: Option<(GateState, StopReason, u32)> = None;
    let mut last_applied_seq = u64::MAX;
    let mut last_command_seq: Option<u64> = None;
    let mut bad_command_log = Throttle::default();
    let mut bad_health_log = Throttle::default();

    loop {
        let now = monotonic_ns();
        let dt_s = (now.saturating_sub(last_ns)) as f32 * 1e-9;
        last_ns = now;

        loop {
            match drive_sub.receive() {
                Ok(Some(sample)) => {
                    let cmd = *sample;
                    match cmd.validate() {
                        Ok(()) => {
                            command = Some(CommandView {
                                // Age counts from creation, not arrival: a dead publisher's
                                // unread samples arrive late and must not look fresh.
                                received_ns: cmd.header.stamp_ns.min(now),
                                command: cmd,
                            })
                        }
                        Err(e) => {
                            invalid_at = Some(now);
                            if let Some(skipped) = bad_command_log.ready(now) {
                                tracing::error!(error = %e, seq = cmd.header.seq, skipped, "rejected drive command");
                            }
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "control/drive receive failed");
                    break;
                }
            }
        }
        loop {
            match health_sub.receive() {
                Ok(Some(sample)) => {
                    let h = *sample;
                    match h.validate() {
                        Ok(()) => {
                            health = Some(HealthView {
                                received_ns: h.header.stamp_ns.min(now),
                                health: h,
                            })
                        }
                        Err(e) => {
                            if let Some(skipped) = bad_health_log.ready(now) {
                                tracing::error!(error = %e, skipped, "rejected system/health");
                            }
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "system/health receive failed");
                    break;
                }
            }
        }

        let out = gate.step(
            &GateInputs {
                now_ns: now,
                command: command.as_ref(),
                health: health.as_ref(),
                invalid_command_at_ns: invalid_at,
                shutting_down,
                driver_fault,
            },
            dt_s,
        );
        {
            let mut driver = driver.borrow_mut();
            if let Err(e) = driver.apply(out.speed_mps, out.yaw_rate_radps, now) {
                if !driver_fault {
                    tracing::error!(error = %e, driver = driver.name(), "drive link failed; stopping");
                }
                driver_fault = true;
            }
        }

        // A new command is reported at once, so chair/state's stamp is when it reached the
        // driver (applied, or acted on as a stop): the end-to-end latency ends there.
        let command_seq = command.as_ref().map(|c| c.command.header.seq);
        let new_command = command_seq.is_some() && command_seq != last_command_seq;
        last_command_seq = command_seq;
        if let Some(seq) = out.applied_command_seq {
            last_applied_seq = seq;
        }
        if last_reported != Some((out.state, out.reason)) {
            match out.state {
                GateState::Driving => tracing::info!("driving"),
                s => tracing::info!(
                    state = s.as_str(),
                    reason = out.reason.as_str(),
                    command_age_ms = command
                        .as_ref()
                        .map(|c| now.saturating_sub(c.received_ns) / 1_000_000),
                    source_age_ms = command
                        .as_ref()
                        .map(|c| now.saturating_sub(c.command.header.source_stamp_ns) / 1_000_000),
                    loop_dt_ms = dt_s * 1e3,
                    "not driving"
                ),
            }
            last_reported = Some((out.state, out.reason));
        }
        // why estimation sent the newest valid command (`StaleInputs` before the first)
        let command_reason = command
            .as_ref()
            .map_or(DriveReason::StaleInputs as u32, |c| {
                DriveReason::from_code(c.command.reason).unwrap_or(DriveReason::StaleInputs) as u32
            });
        // 50 Hz, and at once on every change of state or reason and on every new command.
        let due = now.saturating_sub(last_state_ns) >= CHAIR_STATE_PERIOD_NS;
        let published = (out.state, out.reason, command_reason);
        if due || new_command || last_published != Some(published) {
            let pose = driver.borrow().odometry();
            let state = ChairState {
                header: Header::new(
                    state_seq,
                    now,
                    command
                        .as_ref()
                        .map_or(0, |c| c.command.header.source_stamp_ns.min(now)),
                ),
                applied_speed_mps: out.speed_mps,
                applied_yaw_rate_radps: out.yaw_rate_radps,
                gate_state: out.state as u32,
                stop_reason: out.reason as u32,
                command_reason,
                reserved: 0,
                x_m: pose.x_m,
                y_m: pose.y_m,
                yaw_rad: pose.yaw_rad,
                applied_command_seq: last_applied_seq,
                down_service: out.down_service.unwrap_or([0; ipc_types::NAME_CAPACITY]),
            };
            last_state.set(Some(state));
            let mut state = state;
            ctx.tamper(&mut state);
            match state_pub.send_copy(state) {
                Ok(_) => {
                    state_seq += 1;
                    last_state_ns = now;
                    last_published = Some(published);
                }
                Err(e) => tracing::warn!(error = ?e, "chair/state not sent"),
            }
        }

        if shutting_down {
            let waited = now.saturating_sub(shutdown_started_ns);
            if out.state == GateState::Stopped || waited > 3_000_000_000 {
                break;
            }
            std::thread::sleep(period);
            ctx.beat(monotonic_ns());
            continue;
        }
        if !wait_for_step(
            ctx,
            || matches!(drive_sub.has_samples(), Ok(true)),
            now + period_ns,
        ) {
            tracing::info!("shutdown requested: ramping the chair to a stop");
            shutting_down = true;
            shutdown_started_ns = monotonic_ns();
        }
    }
    service_runtime::panic::clear_last_words();
    driver
        .borrow_mut()
        .neutral()
        .context("send the drive to neutral")?;
    Ok(())
}

/// The actuator's last words (see the module docs): the drive to neutral, then `send` the
/// [`panic_state`] after `last` (nothing to send before the first state went out). Returns
/// whether the drive is in neutral: not when the driver is busy (the panic came from inside
/// it) or refused; the drive link's timeout then stops the chair.
pub fn panic_stop(
    driver: &RefCell<Box<dyn DriveDriver>>,
    last: Option<ChairState>,
    now_ns: u64,
    send: impl FnOnce(ChairState),
) -> bool {
    let Ok(mut d) = driver.try_borrow_mut() else {
        return false;
    };
    if d.neutral().is_err() {
        return false;
    }
    if let Some(prev) = last {
        send(panic_state(&prev, d.odometry(), now_ns));
    }
    true
}

/// How often the actuator looks for a new drive command between two gate steps.
pub const COMMAND_POLL: Duration = Duration::from_millis(2);

/// Sleeps until `next_step_ns` (CLOCK_MONOTONIC), waking early when a drive command is
/// waiting: a new command reaches the driver within [`COMMAND_POLL`] of its arrival, not
/// up to a whole gate period later. The gate still steps at least every period. False when
/// a stop was requested (SIGINT / SIGTERM).
fn wait_for_step(
    ctx: &ServiceContext,
    command_waiting: impl Fn() -> bool,
    next_step_ns: u64,
) -> bool {
    loop {
        let left_ns = next_step_ns.saturating_sub(monotonic_ns());
        if left_ns == 0 {
            return true;
        }
        if !ctx.cycle(Duration::from_nanos(left_ns).min(COMMAND_POLL)) {
            return false;
        }
        if command_waiting() {
            return true;
        }
    }
}

/// The state a panicking actuator publishes after it put the drive in neutral: the last
/// state it published, one sequence number on, stamped `now_ns`, `stopping` with reason
/// `actuator_panic`, nothing applied, the driver's pose.
pub fn panic_state(prev: &ChairState, pose: Pose2, now_ns: u64) -> ChairState {
    ChairState {
        header: Header::new(
            prev.header.seq.wrapping_add(1),
            now_ns.max(prev.header.stamp_ns),
            prev.header.source_stamp_ns,
        ),
        applied_speed_mps: 0.0,
        applied_yaw_rate_radps: 0.0,
        gate_state: GateState::Stopping as u32,
        stop_reason: StopReason::ActuatorPanic as u32,
        x_m: pose.x_m,
        y_m: pose.y_m,
        yaw_rad: pose.yaw_rad,
        ..*prev
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use ipc_types::NS_PER_MS;

    fn driving_state() -> ChairState {
        ChairState {
            header: Header::new(41, 1_000 * NS_PER_MS, 990 * NS_PER_MS),
            applied_speed_mps: 0.5,
            applied_yaw_rate_radps: 0.1,
            gate_state: GateState::Driving as u32,
            stop_reason: StopReason::None as u32,
            command_reason: 0,
            reserved: 0,
            x_m: 1.0,
            y_m: 2.0,
            yaw_rad: 0.3,
            applied_command_seq: 17,
            down_service: [0; ipc_types::NAME_CAPACITY],
        }
    }

    #[test]
    fn the_panic_state_is_a_valid_stopping_state_after_the_last_one() {
        let pose = Pose2 {
            x_m: 1.5,
            y_m: 2.0,
            yaw_rad: 0.3,
        };
        let s = panic_state(&driving_state(), pose, 1_010 * NS_PER_MS);
        assert!(s.validate().is_ok(), "{:?}", s.validate());
        assert_eq!(s.header.seq, 42);
        assert_eq!(s.header.stamp_ns, 1_010 * NS_PER_MS);
        assert_eq!(
            GateState::from_code(s.gate_state),
            Some(GateState::Stopping)
        );
        assert_eq!(
            StopReason::from_code(s.stop_reason),
            Some(StopReason::ActuatorPanic)
        );
        assert_eq!((s.applied_speed_mps, s.x_m), (0.0, 1.5));
        assert_eq!(s.applied_command_seq, 17);
    }

    #[test]
    fn last_words_put_the_drive_in_neutral_unless_it_is_busy() {
        let start = Pose2::default();
        let driver: RefCell<Box<dyn DriveDriver>> = RefCell::new(Box::new(SimDrive::new(start)));
        driver.borrow_mut().apply(0.5, 0.0, NS_PER_MS).unwrap();
        driver.borrow_mut().apply(0.5, 0.0, 20 * NS_PER_MS).unwrap();
        let mut sent = Vec::new();
        {
            let _busy = driver.borrow_mut();
            assert!(!panic_stop(&driver, Some(driving_state()), 0, |s| sent.push(s)));
        }
        assert!(sent.is_empty(), "a busy driver: nothing is claimed");
        assert!(panic_stop(
            &driver,
            Some(driving_state()),
            2_000 * NS_PER_MS,
            |s| { sent.push(s) }
        ));
        assert_eq!(sent.len(), 1);
        assert_eq!(sent[0].stop_reason, StopReason::ActuatorPanic as u32);
        // in neutral: the simulated chair does not move on (at 0.5 m/s it would have gone
        // 0.25 m in the half second)
        let before = driver.borrow().odometry();
        driver
            .borrow_mut()
            .apply(0.0, 0.0, 520 * NS_PER_MS)
            .unwrap();
        let after = driver.borrow().odometry();
        assert_eq!(before, after);
        // before the first state went out: neutral, nothing to send
        let mut none = Vec::new();
        assert!(panic_stop(&driver, None, 0, |s| none.push(s)));
        assert!(none.is_empty());
    }
}
