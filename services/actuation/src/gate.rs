//! The safety gate: the last decision before the wheels. Any doubt means stop.
//!
//! Pure: no IPC, no clock. The service passes the newest command and health it holds, the time
//! `now_ns` and the step `dt_s`; the gate answers what to apply and why.
//!
//! # Rules
//!
//! A command is applied only if all of these hold:
//!
//! - it was received within the deadman period (`now - received_ns <= deadman`);
//! - its `header.source_stamp_ns` is non-zero and within the staleness limit of `now`;
//! - a `system/health` is present, was received within `health_fresh`, its header stamp is
//!   non-zero and within `health_fresh` of `now`, it is not shutting down, and every required
//!   service is running;
//! - its mode is `Auto` or `User` (`Stop` gives [`StopReason::CommandedStop`]);
//! - the actuator is not shutting down and the driver has not faulted;
//! - no invalid command arrived within the deadman period.
//!
//! When several fail, the reported reason is the first of: `Shutdown`, `DriverFault`,
//! `HealthStale`, `ServiceDown`, `StaleSource` (of the newest valid command), `Startup` (no
//! command, valid or invalid, ever received), `Deadman` (no command, valid or invalid, within
//! the deadman period), `InvalidCommand` (an invalid command within the deadman period, or the
//! newest valid command is older than the deadman period while invalid ones keep arriving),
//! `CommandedStop`.
//!
//! An applied command is clamped to the limits of its mode (`clamped = true` when it had to
//! be) and rate-limited: speed rises at most at `accel_mps2` and falls at most at
//! `decel_mps2`; yaw rate changes at most at `yaw_accel_radps2`. A change of direction first
//! slows to zero at `decel_mps2`.
//!
//! When not applying, speed ramps to zero at exactly `decel_mps2` and yaw rate at
//! `yaw_accel_radps2`: the state is `Stopping` while either is non-zero, `Stopped` once both
//! are; the reason is reported throughout. When the cause clears the gate drives again,
//! ramping up from wherever it is.
//!
//! # Time steps
//!
//! `dt_s` is the time since the previous step. Speeding up uses at most 0.1 s of it (a stalled
//! loop must not turn into a jump in speed); slowing down uses all of it up to 1 s, so a stop
//! is never slower than the deceleration limit in real time. A NaN, infinite or negative `dt_s`
//! never speeds up and slows down as if one nominal 20 ms period had passed.
//!
//! A NaN or infinite speed or yaw rate in a command, or an unknown mode, is treated as an
//! invalid command received at the command's `received_ns`. The gate never outputs NaN.

use ipc_types::{
    DriveCommand, DriveMode, GateState, StopReason, SystemHealth, DEADMAN_NS, HEALTH_FRESH_NS,
    MAX_SPEED_MPS, MAX_YAW_RATE_RADPS, NAME_CAPACITY, NS_PER_MS, STALENESS_NS,
};
use serde::Deserialize;

/// Largest part of `dt_s` used for speeding up, seconds.
const MAX_ACCEL_DT_S: f32 = 0.1;
/// Largest part of `dt_s` used for slowing down, seconds.
const MAX_DECEL_DT_S: f32 = 1.0;
/// The step assumed for slowing down when `dt_s` is not a usable number, seconds.
const NOMINAL_DT_S: f32 = 0.02;
/// Float slack when deciding that a ramp has reached its target.
const RAMP_EPS: f32 = 1e-6;

/// Limits and deadlines of the gate (the `[gate]` table of the actuation config).
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    /// a command older than this is not applied, ms
    pub deadman_ms: u64,
    /// a command whose source frame is older than this is not applied, ms
    pub staleness_ms: u64,
    /// `system/health` older than this counts as missing, ms
    pub health_fresh_ms: u64,
    /// forward speed limit in auto mode, m/s
    pub max_forward_auto_mps: f32,
    /// forward speed limit in user mode, m/s
    pub max_forward_user_mps: f32,
    /// reverse speed limit (a positive number), m/s
    pub max_reverse_mps: f32,
    /// yaw rate limit (both directions), rad/s
    pub max_yaw_rate_radps: f32,
    /// deceleration limit: slowing down, and every stop, m/s^2
    pub decel_mps2: f32,
    /// acceleration limit: speeding up, m/s^2
    pub accel_mps2: f32,
    /// yaw acceleration limit (both directions), rad/s^2
    pub yaw_accel_radps2: f32,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            deadman_ms: DEADMAN_NS / NS_PER_MS,
            staleness_ms: STALENESS_NS / NS_PER_MS,
            health_fresh_ms: HEALTH_FRESH_NS / NS_PER_MS,
            max_forward_auto_mps: 0.6,
            max_forward_user_mps: 1.0,
            max_reverse_mps: 0.3,
            max_yaw_rate_radps: 0.8,
            decel_mps2: 1.2,
            accel_mps2: 0.8,
            yaw_accel_radps2: 2.0,
        }
    }
}

fn check_ms(problems: &mut Vec<String>, name: &str, value: u64, min: u64, max: u64) {
    if !(min..=max).contains(&value) {
        problems.push(format!("{name} = {value} must be in {min}..={max}"));
    }
}

/// `value` must be finite and in `(0, max]` (or `[0, max]` when `zero_ok`).
fn check_f32(problems: &mut Vec<String>, name: &str, value: f32, max: f32, zero_ok: bool) {
    let low_ok = if zero_ok { value >= 0.0 } else { value > 0.0 };
    if !value.is_finite() || !low_ok || value > max {
        let low = if zero_ok { "[0" } else { "(0" };
        problems.push(format!(
            "{name} = {value} must be finite and in {low}, {max}]"
        ));
    }
}

impl GateConfig {
    /// Checks every field; returns every problem at once, each naming the field and value.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut p = Vec::new();
        check_ms(&mut p, "deadman_ms", self.deadman_ms, 10, 1000);
        check_ms(&mut p, "staleness_ms", self.staleness_ms, 10, 5000);
        check_ms(&mut p, "health_fresh_ms", self.health_fresh_ms, 10, 5000);
        check_f32(
            &mut p,
            "max_forward_auto_mps",
            self.max_forward_auto_mps,
            MAX_SPEED_MPS,
            true,
        );
        check_f32(
            &mut p,
            "max_forward_user_mps",
            self.max_forward_user_mps,
            MAX_SPEED_MPS,
            true,
        );
        check_f32(
            &mut p,
            "max_reverse_mps",
            self.max_reverse_mps,
            MAX_SPEED_MPS,
            true,
        );
        check_f32(
            &mut p,
            "max_yaw_rate_radps",
            self.max_yaw_rate_radps,
            MAX_YAW_RATE_RADPS,
            true,
        );
        check_f32(&mut p, "decel_mps2", self.decel_mps2, 10.0, false);
        check_f32(&mut p, "accel_mps2", self.accel_mps2, 10.0, false);
        check_f32(
            &mut p,
            "yaw_accel_radps2",
            self.yaw_accel_radps2,
            50.0,
            false,
        );
        if p.is_empty() {
            Ok(())
        } else {
            Err(p)
        }
    }

    fn deadman_ns(&self) -> u64 {
        self.deadman_ms.saturating_mul(NS_PER_MS)
    }

    fn staleness_ns(&self) -> u64 {
        self.staleness_ms.saturating_mul(NS_PER_MS)
    }

    fn health_fresh_ns(&self) -> u64 {
        self.health_fresh_ms.saturating_mul(NS_PER_MS)
    }
}

/// The newest `system/health` the service holds, with the time it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthView {
    /// CLOCK_MONOTONIC ns when the actuator received it
    pub received_ns: u64,
    /// the message (already validated by the caller)
    pub health: SystemHealth,
}

/// The newest valid `control/drive` the service holds, with the time it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandView {
    /// CLOCK_MONOTONIC ns when the actuator received it
    pub received_ns: u64,
    /// the message; the caller has checked it with `DriveCommand::validate()`
    pub command: DriveCommand,
}

/// Everything the gate decides on, for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateInputs<'a> {
    /// CLOCK_MONOTONIC ns now
    pub now_ns: u64,
    /// the newest valid command, if any arrived yet
    pub command: Option<&'a CommandView>,
    /// the newest health, if any arrived yet
    pub health: Option<&'a HealthView>,
    /// when a command that failed validation arrived, if one did. The gate remembers the
    /// newest such time, so passing it once (in the step it happened) is enough.
    pub invalid_command_at_ns: Option<u64>,
    /// the actuator is shutting down
    pub shutting_down: bool,
    /// the drive driver reported an error
    pub driver_fault: bool,
}

/// What to apply, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateOutput {
    /// speed to apply, m/s (never NaN)
    pub speed_mps: f32,
    /// yaw rate to apply, rad/s, left positive (never NaN)
    pub yaw_rate_radps: f32,
    /// driving, stopping or stopped
    pub state: GateState,
    /// why not driving; `StopReason::None` while driving
    pub reason: StopReason,
    /// the first required service that is down, when `reason` is `ServiceDown`
    pub down_service: Option<[u8; NAME_CAPACITY]>,
    /// the applied command exceeded the limits of its mode and was clamped
    pub clamped: bool,
    /// `header.seq` of the command applied in this step (None when not driving)
    pub applied_command_seq: Option<u64>,
}

/// The gate. Holds the ramp state between steps.
#[derive(Debug, Clone)]
pub struct SafetyGate {
    cfg: GateConfig,
    speed_mps: f32,
    yaw_rate_radps: f32,
    ever_commanded: bool,
    last_invalid_ns: Option<u64>,
}

/// Moves `from` toward `to` by at most `step` (never overshooting).
fn move_toward(from: f32, to: f32, step: f32) -> f32 {
    if (to - from).abs() <= step + RAMP_EPS {
        to
    } else if to > from {
        from + step
    } else {
        from - step
    }
}

impl SafetyGate {
    /// A gate at rest. `cfg` should have passed [`GateConfig::validate`]; if it did not, the
    /// gate logs the problems and uses [`GateConfig::default`] (it never runs on a bad limit).
    pub fn new(cfg: GateConfig) -> Self {
        let cfg = match cfg.validate() {
            Ok(()) => cfg,
            Err(problems) => {
                tracing::error!(?problems, "invalid gate config; using the defaults");
                GateConfig::default()
            }
        };
        Self {
            cfg,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            ever_commanded: false,
            last_invalid_ns: None,
        }
    }

    /// The configuration in force.
    pub fn config(&self) -> &GateConfig {
        &self.cfg
    }

    fn note_invalid(&mut self, at_ns: u64) {
        self.ever_commanded = true;
        self.last_invalid_ns = Some(self.last_invalid_ns.map_or(at_ns, |t| t.max(at_ns)));
    }

    /// Decides one step. See the module docs for the rules.
    pub fn step(&mut self, inputs: &GateInputs, dt_s: f32) -> GateOutput {
        let now = inputs.now_ns;
        let (dt_accel, dt_decel) = if dt_s.is_finite() && dt_s >= 0.0 {
            (dt_s.min(MAX_ACCEL_DT_S), dt_s.min(MAX_DECEL_DT_S))
        } else {
            (0.0, NOMINAL_DT_S)
        };

        if let Some(t) = inputs.invalid_command_at_ns {
            self.note_invalid(t);
        }
        // A command with a non-finite value or an unknown mode is an invalid command.
        let mut command = None;
        if let Some(view) = inputs.command {
            let c = &view.command;
            match DriveMode::from_code(c.mode) {
                Some(mode) if c.speed_mps.is_finite() && c.yaw_rate_radps.is_finite() => {
                    self.ever_commanded = true;
                    command = Some((view, mode));
                }
                _ => self.note_invalid(view.received_ns),
            }
        }

        let cfg = &self.cfg;
        let age = |stamp: u64| now.saturating_sub(stamp);
        let deadman = cfg.deadman_ns();
        let cmd_fresh = command.is_some_and(|(v, _)| age(v.received_ns) <= deadman);
        let invalid_fresh = self.last_invalid_ns.is_some_and(|t| age(t) <= deadman);
        let source_ok = command.is_none_or(|(v, _)| {
            let s = v.command.header.source_stamp_ns;
            s != 0 && age(s) <= cfg.staleness_ns()
        });
        let fresh = cfg.health_fresh_ns();
        let health_ok = inputs.health.is_some_and(|h| {
            let stamp = h.health.header.stamp_ns;
            age(h.received_ns) <= fresh && stamp != 0 && age(stamp) <= fresh
        });
        let health_shutdown = inputs.health.is_some_and(|h| h.health.shutting_down != 0);
        let down = inputs
            .health
            .and_then(|h| h.health.first_required_down().map(|s| s.name));

        let mut down_service = None;
        let reason = if inputs.shutting_down || health_shutdown {
            StopReason::Shutdown
        } else if inputs.driver_fault {
            StopReason::DriverFault
        } else if !health_ok {
            StopReason::HealthStale
        } else if let Some(name) = down {
            down_service = Some(name);
            StopReason::ServiceDown
        } else if !source_ok {
            StopReason::StaleSource
        } else if !self.ever_commanded {
            StopReason::Startup
        } else if !cmd_fresh && !invalid_fresh {
            StopReason::Deadman
        } else if invalid_fresh || !cmd_fresh {
            StopReason::InvalidCommand
        } else if command.is_some_and(|(_, m)| m == DriveMode::Stop) {
            StopReason::CommandedStop
        } else {
            StopReason::None
        };

        let mut clamped = false;
        let mut applied_command_seq = None;
        let apply = match command {
            Some((view, mode)) if reason == StopReason::None => Some((view, mode)),
            _ => None,
        };
        if let Some((view, mode)) = apply {
            let forward = if mode == DriveMode::User {
                cfg.max_forward_user_mps
            } else {
                cfg.max_forward_auto_mps
            };
            let want_v = view.command.speed_mps;
            let want_w = view.command.yaw_rate_radps;
            let target_v = want_v.clamp(-cfg.max_reverse_mps, forward);
            let target_w = want_w.clamp(-cfg.max_yaw_rate_radps, cfg.max_yaw_rate_radps);
            clamped = target_v != want_v || target_w != want_w;
            applied_command_seq = Some(view.command.header.seq);

            let v = self.speed_mps;
            let slowing = (v > 0.0 && target_v < v) || (v < 0.0 && target_v > v);
            self.speed_mps = if slowing {
                // Never cross zero in a slowing step; the next step speeds up the other way.
                let floor = if v > 0.0 {
                    target_v.max(0.0)
                } else {
                    target_v.min(0.0)
                };
                move_toward(v, floor, cfg.decel_mps2 * dt_decel)
            } else {
                move_toward(v, target_v, cfg.accel_mps2 * dt_accel)
            };
            let w = self.yaw_rate_radps;
            let w_slowing = (w > 0.0 && target_w < w) || (w < 0.0 && target_w > w);
            let w_dt = if w_slowing { dt_decel } else { dt_accel };
            self.yaw_rate_radps = move_toward(w, target_w, cfg.yaw_accel_radps2 * w_dt);
        } else {
            self.speed_mps = move_toward(self.speed_mps, 0.0, cfg.decel_mps2 * dt_decel);
            self.yaw_rate_radps =
                move_toward(self.yaw_rate_radps, 0.0, cfg.yaw_accel_radps2 * dt_decel);
        }
        // Belt and braces: the arithmetic above cannot make NaN from validated limits.
        if !self.speed_mps.is_finite() {
            self.speed_mps = 0.0;
        }
        if !self.yaw_rate_radps.is_finite() {
            self.yaw_rate_radps = 0.0;
        }

        let state = if apply.is_some() {
            GateState::Driving
        } else if self.speed_mps != 0.0 || self.yaw_rate_radps != 0.0 {
            GateState::Stopping
        } else {
            GateState::Stopped
        };
        GateOutput {
            speed_mps: self.speed_mps,
            yaw_rate_radps: self.yaw_rate_radps,
            state,
            reason,
            down_service,
            clamped,
            applied_command_seq,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use ipc_types::{encode_name, Header, ServiceHealth, ServiceState};

    const MS: u64 = NS_PER_MS;
    const DT: f32 = 0.02;
    const T0: u64 = 10_000 * MS;

    fn command(mode: DriveMode, speed: f32, yaw: f32, now: u64) -> CommandView {
        CommandView {
            received_ns: now,
            command: DriveCommand {
                header: Header::new(1, now, now),
                mode: mode as u32,
                speed_mps: speed,
                yaw_rate_radps: yaw,
                p_user: 0.0,
                p_pass: 1.0,
                reason: 0,
                ..Default::default()
            },
        }
    }

    fn health(now: u64) -> HealthView {
        let mut h = SystemHealth {
            header: Header::new(1, now, 0),
            service_count: 2,
            ..Default::default()
        };
        for (i, name) in ["capture", "estimation"].into_iter().enumerate() {
            h.services[i] = ServiceHealth {
                name: encode_name(name),
                state: ServiceState::Running as u32,
                required: 1,
                ..Default::default()
            };
        }
        HealthView {
            received_ns: now,
            health: h,
        }
    }

    fn inputs<'a>(
        now: u64,
        c: Option<&'a CommandView>,
        h: Option<&'a HealthView>,
    ) -> GateInputs<'a> {
        GateInputs {
            now_ns: now,
            command: c,
            health: h,
            invalid_command_at_ns: None,
            shutting_down: false,
            driver_fault: false,
        }
    }

    fn gate() -> SafetyGate {
        SafetyGate::new(GateConfig::default())
    }

    /// Drives the gate at 50 Hz with fresh inputs until it reaches `speed` (or 10 s pass).
    fn drive_to(g: &mut SafetyGate, mode: DriveMode, speed: f32, now: &mut u64) -> GateOutput {
        let mut out = None;
        for _ in 0..500 {
            *now += 20 * MS;
            let c = command(mode, speed, 0.0, *now);
            let h = health(*now);
            let o = g.step(&inputs(*now, Some(&c), Some(&h)), DT);
            out = Some(o);
            if (o.speed_mps - speed).abs() < 1e-6 {
                break;
            }
        }
        out.unwrap()
    }

    #[test]
    fn default_config_is_valid_and_deserializes() {
        assert_eq!(GateConfig::default().validate(), Ok(()));
        let cfg: GateConfig = toml::from_str("decel_mps2 = 2.0").unwrap();
        assert_eq!(cfg.decel_mps2, 2.0);
        assert_eq!(cfg.deadman_ms, 100);
        assert!(toml::from_str::<GateConfig>("decel = 2.0").is_err());
    }

    #[test]
    fn validate_reports_every_problem() {
        let cfg = GateConfig {
            deadman_ms: 0,
            staleness_ms: 100_000,
            decel_mps2: 0.0,
            accel_mps2: f32::NAN,
            max_forward_user_mps: 5.0,
            max_yaw_rate_radps: -1.0,
            ..GateConfig::default()
        };
        let problems = cfg.validate().unwrap_err();
        assert_eq!(problems.len(), 6, "{problems:?}");
        assert!(problems.contains(&"deadman_ms = 0 must be in 10..=1000".to_string()));
        assert!(problems.iter().any(|p| p.starts_with("decel_mps2 = 0 ")));
        assert!(problems.iter().any(|p| p.starts_with("accel_mps2 = NaN ")));
        assert!(problems
            .iter()
            .any(|p| p.starts_with("max_forward_user_mps = 5 ")));
    }

    #[test]
    fn invalid_config_falls_back_to_defaults() {
        let g = SafetyGate::new(GateConfig {
            decel_mps2: f32::NAN,
            ..GateConfig::default()
        });
        assert_eq!(g.config(), &GateConfig::default());
    }

    #[test]
    fn applies_a_good_command_with_accel_ramp() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.5, 0.0, T0);
        let h = health(T0);
        let o = g.step(&inputs(T0, Some(&c), Some(&h)), DT);
        assert_eq!(o.state, GateState::Driving);
        assert_eq!(o.reason, StopReason::None);
        assert_eq!(o.applied_command_seq, Some(1));
        assert!(!o.clamped);
        assert!((o.speed_mps - 0.8 * DT).abs() < 1e-6, "{}", o.speed_mps);
        let mut now = T0;
        let o = drive_to(&mut g, DriveMode::Auto, 0.5, &mut now);
        assert!((o.speed_mps - 0.5).abs() < 1e-6);
        // 0.5 m/s at 0.8 m/s^2 takes 0.625 s: 32 steps of 20 ms.
        assert!((31..=32).contains(&((now - T0) / (20 * MS))));
    }

    #[test]
    fn startup_until_a_command_arrives() {
        let mut g = gate();
        let h = health(T0);
        let o = g.step(&inputs(T0, None, Some(&h)), DT);
        assert_eq!(
            (o.state, o.reason),
            (GateState::Stopped, StopReason::Startup)
        );
        assert_eq!(o.speed_mps, 0.0);
        assert_eq!(o.applied_command_seq, None);
    }

    #[test]
    fn deadman_after_the_period_and_not_before() {
        let mut g = gate();
        let mut now = T0;
        drive_to(&mut g, DriveMode::Auto, 0.4, &mut now);
        let c = command(DriveMode::Auto, 0.4, 0.0, now);
        let at = |dt_ns: u64, g: &mut SafetyGate| {
            let h = health(now + dt_ns);
            g.step(&inputs(now + dt_ns, Some(&c), Some(&h)), 0.0)
        };
        assert_eq!(at(100 * MS, &mut g).reason, StopReason::None);
        let o = at(100 * MS + 1, &mut g);
        assert_eq!(
            (o.state, o.reason),
            (GateState::Stopping, StopReason::Deadman)
        );
        // With no command view at all after commands were seen: still deadman.
        let h = health(now + 200 * MS);
        let o = g.step(&inputs(now + 200 * MS, None, Some(&h)), 0.0);
        assert_eq!(o.reason, StopReason::Deadman);
    }

    #[test]
    fn stale_source_zero_source_and_limit() {
        let mut g = gate();
        let h = health(T0);
        let mut c = command(DriveMode::Auto, 0.3, 0.0, T0);
        c.command.header.source_stamp_ns = T0 - 250 * MS;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::None
        );
        c.command.header.source_stamp_ns = T0 - 250 * MS - 1;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::StaleSource
        );
        c.command.header.source_stamp_ns = 0;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::StaleSource
        );
    }

    #[test]
    fn health_missing_stale_or_badly_stamped() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.3, 0.0, T0);
        assert_eq!(
            g.step(&inputs(T0, Some(&c), None), DT).reason,
            StopReason::HealthStale
        );
        let mut h = health(T0 - 300 * MS);
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::None
        );
        h.received_ns = T0 - 300 * MS - 1;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::HealthStale
        );
        // Received just now, but its own stamp is old (a replayed or delayed sample).
        let mut h = health(T0);
        h.health.header.stamp_ns = T0 - 301 * MS;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::HealthStale
        );
        h.health.header.stamp_ns = 0;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::HealthStale
        );
    }

    #[test]
    fn service_down_names_the_service() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.3, 0.0, T0);
        let mut h = health(T0);
        h.health.services[1].state = ServiceState::Hung as u32;
        let o = g.step(&inputs(T0, Some(&c), Some(&h)), DT);
        assert_eq!(o.reason, StopReason::ServiceDown);
        assert_eq!(o.down_service, Some(encode_name("estimation")));
        // A service that is not required may be down.
        h.health.services[1].required = 0;
        let o = g.step(&inputs(T0, Some(&c), Some(&h)), DT);
        assert_eq!((o.reason, o.down_service), (StopReason::None, None));
    }

    #[test]
    fn health_shutting_down_and_actuator_shutdown() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.3, 0.0, T0);
        let mut h = health(T0);
        h.health.shutting_down = 1;
        assert_eq!(
            g.step(&inputs(T0, Some(&c), Some(&h)), DT).reason,
            StopReason::Shutdown
        );
        let h = health(T0);
        let mut i = inputs(T0, Some(&c), Some(&h));
        i.shutting_down = true;
        assert_eq!(g.step(&i, DT).reason, StopReason::Shutdown);
    }

    #[test]
    fn driver_fault_stops() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.3, 0.0, T0);
        let h = health(T0);
        let mut i = inputs(T0, Some(&c), Some(&h));
        i.driver_fault = true;
        assert_eq!(g.step(&i, DT).reason, StopReason::DriverFault);
    }

    #[test]
    fn commanded_stop() {
        let mut g = gate();
        let mut now = T0;
        drive_to(&mut g, DriveMode::User, 0.5, &mut now);
        now += 20 * MS;
        let c = command(DriveMode::Stop, 0.5, 0.3, now);
        let h = health(now);
        let o = g.step(&inputs(now, Some(&c), Some(&h)), DT);
        assert_eq!(
            (o.state, o.reason),
            (GateState::Stopping, StopReason::CommandedStop)
        );
        assert!((o.speed_mps - (0.5 - 1.2 * DT)).abs() < 1e-6);
        assert_eq!(o.applied_command_seq, None);
    }

    #[test]
    fn invalid_command_within_deadman_stops_then_clears() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.3, 0.0, T0);
        let h = health(T0);
        let mut i = inputs(T0, Some(&c), Some(&h));
        i.invalid_command_at_ns = Some(T0);
        assert_eq!(g.step(&i, DT).reason, StopReason::InvalidCommand);
        // Remembered: still within the deadman period without passing it again.
        let t = T0 + 100 * MS;
        let c = command(DriveMode::Auto, 0.3, 0.0, t);
        let h = health(t);
        assert_eq!(
            g.step(&inputs(t, Some(&c), Some(&h)), DT).reason,
            StopReason::InvalidCommand
        );
        let t = T0 + 100 * MS + 1;
        let c = command(DriveMode::Auto, 0.3, 0.0, t);
        let h = health(t);
        let o = g.step(&inputs(t, Some(&c), Some(&h)), DT);
        assert_eq!((o.state, o.reason), (GateState::Driving, StopReason::None));
    }

    #[test]
    fn only_invalid_commands_is_invalid_not_startup_or_deadman() {
        let mut g = gate();
        let h = health(T0);
        let mut i = inputs(T0, None, Some(&h));
        i.invalid_command_at_ns = Some(T0);
        assert_eq!(g.step(&i, DT).reason, StopReason::InvalidCommand);
        let t = T0 + 200 * MS;
        let h = health(t);
        assert_eq!(
            g.step(&inputs(t, None, Some(&h)), DT).reason,
            StopReason::Deadman
        );
    }

    #[test]
    fn nan_inf_and_unknown_mode_are_invalid_commands() {
        for (speed, yaw, mode) in [
            (f32::NAN, 0.0, DriveMode::Auto as u32),
            (0.2, f32::INFINITY, DriveMode::Auto as u32),
            (f32::NEG_INFINITY, 0.0, DriveMode::User as u32),
            (0.2, 0.0, 9),
        ] {
            let mut g = gate();
            let mut now = T0;
            drive_to(&mut g, DriveMode::Auto, 0.4, &mut now);
            now += 20 * MS;
            let mut c = command(DriveMode::Auto, speed, yaw, now);
            c.command.mode = mode;
            let h = health(now);
            let o = g.step(&inputs(now, Some(&c), Some(&h)), DT);
            assert_eq!(o.reason, StopReason::InvalidCommand, "{speed} {yaw} {mode}");
            assert_eq!(o.state, GateState::Stopping);
            assert!(o.speed_mps.is_finite() && o.yaw_rate_radps.is_finite());
        }
    }

    #[test]
    fn reason_priority() {
        // Start with every cause present, and remove them one by one from the top: the
        // reported reason must walk down the priority list.
        let t = T0;
        let mut c = command(DriveMode::Stop, 0.3, 0.0, t - 150 * MS);
        c.command.header.source_stamp_ns = 0;
        let mut h_down = health(t);
        h_down.health.services[0].state = ServiceState::Failed as u32;
        let h_ok = health(t);
        let stale_h = health(t - 400 * MS);
        let mut i = GateInputs {
            now_ns: t,
            command: Some(&c),
            health: Some(&stale_h),
            invalid_command_at_ns: Some(t),
            shutting_down: true,
            driver_fault: true,
        };
        let mut g = gate();
        assert_eq!(g.step(&i, DT).reason, StopReason::Shutdown);
        i.shutting_down = false;
        assert_eq!(g.step(&i, DT).reason, StopReason::DriverFault);
        i.driver_fault = false;
        assert_eq!(g.step(&i, DT).reason, StopReason::HealthStale);
        i.health = Some(&h_down);
        assert_eq!(g.step(&i, DT).reason, StopReason::ServiceDown);
        i.health = Some(&h_ok);
        assert_eq!(g.step(&i, DT).reason, StopReason::StaleSource);
        let mut c2 = c;
        c2.command.header.source_stamp_ns = t - 150 * MS;
        i.command = Some(&c2);
        // The command is 150 ms old, but an invalid one arrived just now: the stream is
        // alive but talking nonsense.
        assert_eq!(g.step(&i, DT).reason, StopReason::InvalidCommand);
        // A fresh gate whose invalid command is also old: deadman.
        let mut g2 = gate();
        i.invalid_command_at_ns = Some(t - 150 * MS);
        assert_eq!(g2.step(&i, DT).reason, StopReason::Deadman);
        // Deadman outranks an invalid command only when that, too, is old; with a fresh
        // command the invalid one within the deadman period wins over commanded stop.
        let mut c3 = c2;
        c3.received_ns = t;
        i.command = Some(&c3);
        i.invalid_command_at_ns = Some(t - 50 * MS);
        assert_eq!(gate().step(&i, DT).reason, StopReason::InvalidCommand);
        i.invalid_command_at_ns = None;
        assert_eq!(gate().step(&i, DT).reason, StopReason::CommandedStop);
        // Startup ranks below the health reasons.
        let mut g3 = gate();
        assert_eq!(
            g3.step(&inputs(t, None, None), DT).reason,
            StopReason::HealthStale
        );
        assert_eq!(
            g3.step(&inputs(t, None, Some(&h_ok)), DT).reason,
            StopReason::Startup
        );
        let mut s = inputs(t, None, Some(&h_ok));
        s.shutting_down = true;
        assert_eq!(g3.step(&s, DT).reason, StopReason::Shutdown);
    }

    #[test]
    fn exact_ramp_from_0_6_to_zero_in_half_a_second() {
        let mut g = gate();
        let mut now = T0;
        let o = drive_to(&mut g, DriveMode::Auto, 0.6, &mut now);
        assert!((o.speed_mps - 0.6).abs() < 1e-6);
        let mut steps = 0;
        let mut prev = o.speed_mps;
        loop {
            now += 20 * MS;
            let h = health(now);
            let o = g.step(&inputs(now, None, Some(&h)), DT);
            steps += 1;
            assert_eq!(o.reason, StopReason::Deadman);
            let drop = prev - o.speed_mps;
            if o.speed_mps > 0.0 {
                assert!(
                    (drop - 1.2 * DT).abs() < 1e-5,
                    "step {steps}: dropped {drop}"
                );
                assert_eq!(o.state, GateState::Stopping);
            } else {
                assert!(drop <= 1.2 * DT + 1e-5);
                assert_eq!(o.state, GateState::Stopped);
                break;
            }
            prev = o.speed_mps;
            assert!(steps < 100);
        }
        // 0.5 s = 25 steps of 20 ms; floats may need one more step.
        assert!((25..=26).contains(&steps), "{steps}");
        // Stopped holds, with the reason.
        now += 20 * MS;
        let h = health(now);
        let o = g.step(&inputs(now, None, Some(&h)), DT);
        assert_eq!(
            (o.state, o.reason, o.speed_mps),
            (GateState::Stopped, StopReason::Deadman, 0.0)
        );
    }

    #[test]
    fn yaw_ramps_at_yaw_accel() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.0, 0.8, T0);
        let h = health(T0);
        let o = g.step(&inputs(T0, Some(&c), Some(&h)), DT);
        assert!((o.yaw_rate_radps - 2.0 * DT).abs() < 1e-6);
        let mut now = T0;
        for _ in 0..30 {
            now += 20 * MS;
            let c = command(DriveMode::Auto, 0.0, 0.8, now);
            let h = health(now);
            g.step(&inputs(now, Some(&c), Some(&h)), DT);
        }
        now += 20 * MS;
        let h = health(now);
        let mut i = inputs(now, None, Some(&h));
        i.driver_fault = true;
        let o = g.step(&i, DT);
        assert!((o.yaw_rate_radps - (0.8 - 2.0 * DT)).abs() < 1e-6);
        assert_eq!(o.state, GateState::Stopping);
    }

    #[test]
    fn clamps_to_the_limits_of_the_mode() {
        let mut now = T0;
        let mut g = gate();
        let o = drive_to(&mut g, DriveMode::Auto, 0.9, &mut now);
        assert!((o.speed_mps - 0.6).abs() < 1e-6 && o.clamped);
        let mut g = gate();
        let o = drive_to(&mut g, DriveMode::User, 1.5, &mut now);
        assert!((o.speed_mps - 1.0).abs() < 1e-6 && o.clamped);
        let mut g = gate();
        let o = drive_to(&mut g, DriveMode::User, -1.0, &mut now);
        assert!((o.speed_mps + 0.3).abs() < 1e-6 && o.clamped);
        let mut g = gate();
        for _ in 0..100 {
            now += 20 * MS;
            let c = command(DriveMode::Auto, 0.0, -2.5, now);
            let h = health(now);
            g.step(&inputs(now, Some(&c), Some(&h)), DT);
        }
        let c = command(DriveMode::Auto, 0.0, -2.5, now);
        let h = health(now);
        let o = g.step(&inputs(now, Some(&c), Some(&h)), DT);
        assert!((o.yaw_rate_radps + 0.8).abs() < 1e-6 && o.clamped);
        let c = command(DriveMode::Auto, 0.1, 0.0, now);
        assert!(!g.step(&inputs(now, Some(&c), Some(&h)), DT).clamped);
    }

    #[test]
    fn slowing_while_driving_uses_decel_and_reversal_passes_zero() {
        let mut g = gate();
        let mut now = T0;
        drive_to(&mut g, DriveMode::User, 0.9, &mut now);
        now += 20 * MS;
        let c = command(DriveMode::User, -0.2, 0.0, now);
        let h = health(now);
        let o = g.step(&inputs(now, Some(&c), Some(&h)), DT);
        assert_eq!(o.state, GateState::Driving);
        assert!((o.speed_mps - (0.9 - 1.2 * DT)).abs() < 1e-6);
        let mut saw_zero = false;
        for _ in 0..200 {
            now += 20 * MS;
            let c = command(DriveMode::User, -0.2, 0.0, now);
            let h = health(now);
            let o = g.step(&inputs(now, Some(&c), Some(&h)), DT);
            saw_zero |= o.speed_mps == 0.0;
        }
        assert!(saw_zero);
        let c = command(DriveMode::User, -0.2, 0.0, now);
        let h = health(now);
        assert!((g.step(&inputs(now, Some(&c), Some(&h)), DT).speed_mps + 0.2).abs() < 1e-6);
    }

    #[test]
    fn resumes_driving_when_the_cause_clears() {
        let mut g = gate();
        let mut now = T0;
        drive_to(&mut g, DriveMode::Auto, 0.5, &mut now);
        for _ in 0..5 {
            now += 20 * MS;
            let h = health(now);
            g.step(&inputs(now, None, Some(&h)), DT);
        }
        now += 20 * MS;
        let c = command(DriveMode::Auto, 0.5, 0.0, now);
        let h = health(now);
        let before = 0.5 - 5.0 * 1.2 * DT;
        let o = g.step(&inputs(now, Some(&c), Some(&h)), DT);
        assert_eq!((o.state, o.reason), (GateState::Driving, StopReason::None));
        assert!(
            (o.speed_mps - (before + 0.8 * DT)).abs() < 1e-5,
            "{}",
            o.speed_mps
        );
    }

    #[test]
    fn bad_and_huge_dt() {
        let mut g = gate();
        let c = command(DriveMode::Auto, 0.6, 0.0, T0);
        let h = health(T0);
        // A stalled loop does not turn into a jump in speed.
        let o = g.step(&inputs(T0, Some(&c), Some(&h)), 5.0);
        assert!((o.speed_mps - 0.08).abs() < 1e-6);
        let o = g.step(&inputs(T0, Some(&c), Some(&h)), f32::NAN);
        assert!((o.speed_mps - 0.08).abs() < 1e-6);
        // Stopping with a bad dt still progresses, by one nominal period.
        let mut i = inputs(T0, Some(&c), Some(&h));
        i.driver_fault = true;
        let o = g.step(&i, -1.0);
        assert!((o.speed_mps - (0.08 - 1.2 * 0.02)).abs() < 1e-6);
        let o = g.step(&i, 3.0);
        assert_eq!((o.speed_mps, o.state), (0.0, GateState::Stopped));
    }

    /// xorshift64*: deterministic randomness for the property test.
    struct XorShift(u64);
    impl XorShift {
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        fn unit(&mut self) -> f32 {
            (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
        }
        fn chance(&mut self, p: f32) -> bool {
            self.unit() < p
        }
        fn range(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * self.unit()
        }
    }

    #[test]
    fn random_sequences_respect_limits_and_ramps() {
        let cfg = GateConfig::default();
        let max_fwd = cfg.max_forward_user_mps;
        for seed in 1..=40u64 {
            let mut rng = XorShift(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let mut g = gate();
            let mut now = T0;
            let mut cmd = None;
            let mut hv = Some(health(now));
            let mut prev = (0.0f32, 0.0f32);
            for _ in 0..3_000 {
                let dt_ns = if rng.chance(0.02) {
                    (rng.range(0.0, 0.5) * 1e9) as u64
                } else {
                    20 * MS
                };
                now += dt_ns;
                let dt_s = if rng.chance(0.01) {
                    f32::NAN
                } else {
                    dt_ns as f32 * 1e-9
                };
                if rng.chance(0.9) {
                    let mode = match (rng.next_u64() % 10) as u32 {
                        0 => DriveMode::Stop as u32,
                        1..=5 => DriveMode::Auto as u32,
                        6..=8 => DriveMode::User as u32,
                        _ => 7,
                    };
                    let special = [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30];
                    let speed = if rng.chance(0.02) {
                        special[(rng.next_u64() % 4) as usize]
                    } else {
                        rng.range(-2.0, 2.0)
                    };
                    let yaw = if rng.chance(0.02) {
                        f32::NAN
                    } else {
                        rng.range(-3.5, 3.5)
                    };
                    let mut c = command(DriveMode::Auto, speed, yaw, now);
                    c.command.mode = mode;
                    if rng.chance(0.05) {
                        c.command.header.source_stamp_ns = now.saturating_sub(400 * MS);
                    }
                    cmd = Some(c);
                }
                if rng.chance(0.8) {
                    let mut h = health(now);
                    if rng.chance(0.03) {
                        h.health.services[0].state = ServiceState::Hung as u32;
                    }
                    hv = Some(h);
                } else if rng.chance(0.02) {
                    hv = None;
                }
                let i = GateInputs {
                    now_ns: now,
                    command: cmd.as_ref(),
                    health: hv.as_ref(),
                    invalid_command_at_ns: rng.chance(0.01).then_some(now),
                    shutting_down: rng.chance(0.005),
                    driver_fault: rng.chance(0.005),
                };
                let o = g.step(&i, dt_s);
                assert!(o.speed_mps.is_finite() && o.yaw_rate_radps.is_finite());
                assert!(
                    o.speed_mps <= max_fwd + 1e-6 && o.speed_mps >= -cfg.max_reverse_mps - 1e-6
                );
                assert!(o.yaw_rate_radps.abs() <= cfg.max_yaw_rate_radps + 1e-6);
                let dt_dec = if dt_s.is_finite() {
                    dt_s.min(1.0)
                } else {
                    0.02
                };
                let dt_acc = if dt_s.is_finite() { dt_s.min(0.1) } else { 0.0 };
                if o.state == GateState::Driving {
                    assert_eq!(o.reason, StopReason::None);
                    // Speeding up at most at accel, slowing at most at decel.
                    if o.speed_mps.abs() > prev.0.abs() {
                        assert!(o.speed_mps.abs() - prev.0.abs() <= cfg.accel_mps2 * dt_acc + 1e-5);
                    }
                    assert!(
                        (o.speed_mps - prev.0).abs() <= cfg.decel_mps2 * dt_dec.max(dt_acc) + 1e-5
                    );
                } else {
                    assert_ne!(o.reason, StopReason::None);
                    assert!(
                        o.speed_mps.abs() <= prev.0.abs(),
                        "speed rose while {:?}",
                        o.state
                    );
                    assert!(o.yaw_rate_radps.abs() <= prev.1.abs());
                    // Exactly decel: either the full step or reaching zero.
                    let drop = prev.0.abs() - o.speed_mps.abs();
                    assert!(drop <= cfg.decel_mps2 * dt_dec + 1e-5);
                    if o.speed_mps != 0.0 {
                        assert!((drop - cfg.decel_mps2 * dt_dec).abs() < 1e-4, "drop {drop}");
                    }
                    assert_eq!(
                        o.state == GateState::Stopped,
                        o.speed_mps == 0.0 && o.yaw_rate_radps == 0.0
                    );
                }
                prev = (o.speed_mps, o.yaw_rate_radps);
            }
        }
    }
}
