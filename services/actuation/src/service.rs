//! The actuation service: `control/drive` and `system/health` in, the safety gate, the
//! driver, `chair/state` out at 50 Hz.

use std::time::Duration;

use anyhow::Context;
use ipc_types::{
    ChairState, DriveCommand, GateState, Header, StopReason, SystemHealth, CHAIR_STATE,
    CHAIR_STATE_PERIOD_NS, CONTROL_DRIVE, SYSTEM_HEALTH,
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

fn default_loop_hz() -> f64 {
    100.0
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

    let mut driver = open_driver(cfg, start)?;
    let mut gate = SafetyGate::new(cfg.gate.clone());
    let period = Duration::from_secs_f64(1.0 / cfg.loop_hz);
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
    let mut last_published: Option<(GateState, StopReason)> = None;
    let mut last_applied_seq = u64::MAX;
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
        if let Err(e) = driver.apply(out.speed_mps, out.yaw_rate_radps, now) {
            if !driver_fault {
                tracing::error!(error = %e, driver = driver.name(), "drive link failed; stopping");
            }
            driver_fault = true;
        }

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
        // 50 Hz, and at once on every change of state or reason.
        let due = now.saturating_sub(last_state_ns) >= CHAIR_STATE_PERIOD_NS;
        if due || last_published != Some((out.state, out.reason)) {
            let pose = driver.odometry();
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
                x_m: pose.x_m,
                y_m: pose.y_m,
                yaw_rad: pose.yaw_rad,
                applied_command_seq: last_applied_seq,
                down_service: out.down_service.unwrap_or([0; ipc_types::NAME_CAPACITY]),
            };
            let mut state = state;
            ctx.tamper(&mut state);
            match state_pub.send_copy(state) {
                Ok(_) => {
                    state_seq += 1;
                    last_state_ns = now;
                    last_published = Some((out.state, out.reason));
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
        if !ctx.cycle(period) {
            tracing::info!("shutdown requested: ramping the chair to a stop");
            shutting_down = true;
            shutdown_started_ns = monotonic_ns();
        }
    }
    driver.neutral().context("send the drive to neutral")?;
    Ok(())
}
