//! The simulated chair: unicycle kinematics in the odometry frame.
//!
//! [`DriveDriver::apply`] sets the chair's speed and yaw rate; the pose integrates them
//! between calls (zero-order hold: what was applied at one call holds until the next; the
//! first call integrates nothing). Each interval is integrated exactly as a circular arc.
//!
//! # Braking when commands stop
//!
//! Like the real drive behind the serial joystick emulator, the sim chair does not keep
//! driving on a stale command: once no `apply` has come for more than
//! [`SimDriveConfig::hold_ns`] (100 ms, the far end's link timeout), it brakes on its own,
//! speed at [`SimDriveConfig::decel_mps2`] and yaw rate at
//! [`SimDriveConfig::yaw_decel_radps2`], to rest. [`SimDrive::coast_to`] advances the sim to
//! a time without a new command (so the service, or a test, can watch it brake); `apply`
//! does the same before it takes its new command.
//!
//! This model is also what bounds a long gap between calls: a gap of any length moves the
//! chair at most `v * hold + v^2 / (2 * decel)`, so no separate clamp on `dt` is needed
//! (gaps longer than the hold are logged at DEBUG).

use super::{check_finite, DriveDriver, DriverError, Pose2};
use ipc_types::NS_PER_MS;
use std::f64::consts::PI;

/// Substep of the braking integration, ns.
const BRAKE_SUBSTEP_NS: u64 = NS_PER_MS;

/// How the sim chair brakes when commands stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimDriveConfig {
    /// deceleration when braking on its own, m/s^2
    pub decel_mps2: f32,
    /// yaw deceleration when braking on its own, rad/s^2
    pub yaw_decel_radps2: f32,
    /// silence after the last `apply` before braking starts, ns
    pub hold_ns: u64,
}

impl Default for SimDriveConfig {
    fn default() -> Self {
        Self {
            decel_mps2: 1.2,
            yaw_decel_radps2: 2.0,
            hold_ns: 100 * NS_PER_MS,
        }
    }
}

/// The simulated chair.
#[derive(Debug, Clone)]
pub struct SimDrive {
    cfg: SimDriveConfig,
    pose: Pose2,
    speed_mps: f64,
    yaw_rate_radps: f64,
    /// time the pose is integrated to (None before the first call)
    t_ns: Option<u64>,
    /// time of the last `apply`
    last_apply_ns: Option<u64>,
}

/// Normalises an angle to `(-pi, pi]`.
fn wrap_angle(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// Brakes `v` toward zero at `decel` for `h_s`; returns (new value, mean over the interval).
fn brake(v: f64, decel: f64, h_s: f64) -> (f64, f64) {
    let step = decel * h_s;
    if v.abs() <= step {
        // reaches zero after tau = |v| / decel
        let tau = if decel > 0.0 { v.abs() / decel } else { 0.0 };
        let mean = if h_s > 0.0 { v * tau / 2.0 / h_s } else { 0.0 };
        (0.0, mean)
    } else {
        let nv = v - step * v.signum();
        (nv, (v + nv) / 2.0)
    }
}

impl SimDrive {
    /// A chair at rest at `start`, braking with the default [`SimDriveConfig`].
    pub fn new(start: Pose2) -> Self {
        Self::with_config(start, SimDriveConfig::default())
    }

    /// A chair at rest at `start`. Non-finite or negative decelerations are replaced by the
    /// defaults (the sim always brakes).
    pub fn with_config(start: Pose2, cfg: SimDriveConfig) -> Self {
        let d = SimDriveConfig::default();
        let usable = |v: f32| v.is_finite() && v > 0.0;
        let cfg = SimDriveConfig {
            decel_mps2: if usable(cfg.decel_mps2) {
                cfg.decel_mps2
            } else {
                d.decel_mps2
            },
            yaw_decel_radps2: if usable(cfg.yaw_decel_radps2) {
                cfg.yaw_decel_radps2
            } else {
                d.yaw_decel_radps2
            },
            hold_ns: cfg.hold_ns,
        };
        Self {
            cfg,
            pose: Pose2 {
                yaw_rad: wrap_angle(start.yaw_rad),
                ..start
            },
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            t_ns: None,
            last_apply_ns: None,
        }
    }

    /// The chair's current speed (m/s) and yaw rate (rad/s).
    pub fn velocity(&self) -> (f32, f32) {
        (self.speed_mps as f32, self.yaw_rate_radps as f32)
    }

    /// Advances the sim to `now_ns` without a new command: the last command holds for
    /// [`SimDriveConfig::hold_ns`] after it was applied, then the chair brakes to rest.
    /// A `now_ns` before the sim's time is ignored.
    pub fn coast_to(&mut self, now_ns: u64) {
        let Some(mut t) = self.t_ns else {
            self.t_ns = Some(now_ns);
            return;
        };
        if now_ns <= t {
            return;
        }
        let brake_at = self
            .last_apply_ns
            .map_or(t, |a| a.saturating_add(self.cfg.hold_ns));
        // Constant phase up to the start of braking.
        let t1 = now_ns.min(brake_at.max(t));
        if t1 > t {
            self.arc(self.speed_mps, self.yaw_rate_radps, (t1 - t) as f64 * 1e-9);
            t = t1;
        }
        // Braking phase, in small substeps until at rest.
        let decel = f64::from(self.cfg.decel_mps2);
        let yaw_decel = f64::from(self.cfg.yaw_decel_radps2);
        while t < now_ns && (self.speed_mps != 0.0 || self.yaw_rate_radps != 0.0) {
            let h = (now_ns - t).min(BRAKE_SUBSTEP_NS);
            let h_s = h as f64 * 1e-9;
            let (v, v_mean) = brake(self.speed_mps, decel, h_s);
            let (w, w_mean) = brake(self.yaw_rate_radps, yaw_decel, h_s);
            self.arc(v_mean, w_mean, h_s);
            self.speed_mps = v;
            self.yaw_rate_radps = w;
            t += h;
        }
        self.t_ns = Some(now_ns);
    }

    /// Moves along a circular arc at constant `v`, `w` for `dt_s`.
    fn arc(&mut self, v: f64, w: f64, dt_s: f64) {
        let yaw = self.pose.yaw_rad;
        if w.abs() < 1e-9 {
            self.pose.x_m += v * yaw.cos() * dt_s;
            self.pose.y_m += v * yaw.sin() * dt_s;
        } else {
            let yaw1 = yaw + w * dt_s;
            self.pose.x_m += v / w * (yaw1.sin() - yaw.sin());
            self.pose.y_m -= v / w * (yaw1.cos() - yaw.cos());
            self.pose.yaw_rad = wrap_angle(yaw1);
        }
    }
}

impl DriveDriver for SimDrive {
    /// Integrates up to `now_ns` (braking if the previous command is older than the hold),
    /// then takes the new speed and yaw rate. A non-finite value is refused with
    /// [`DriverError::NotFinite`]; the chair then keeps its previous command and brakes
    /// after the hold, as if the command had not come.
    fn apply(
        &mut self,
        speed_mps: f32,
        yaw_rate_radps: f32,
        now_ns: u64,
    ) -> Result<(), DriverError> {
        if let (Some(t), Some(a)) = (self.t_ns, self.last_apply_ns) {
            let gap = now_ns.saturating_sub(t.max(a));
            if gap > self.cfg.hold_ns {
                tracing::debug!(
                    gap_ms = gap / NS_PER_MS,
                    "sim drive: gap between commands, braked"
                );
            }
        }
        self.coast_to(now_ns);
        check_finite(speed_mps, yaw_rate_radps)?;
        self.speed_mps = f64::from(speed_mps);
        self.yaw_rate_radps = f64::from(yaw_rate_radps);
        self.last_apply_ns = Some(self.t_ns.unwrap_or(now_ns).max(now_ns));
        Ok(())
    }

    fn odometry(&self) -> Pose2 {
        self.pose
    }

    fn name(&self) -> &'static str {
        "sim"
    }

    /// Stops at once (the sim has no link to lose).
    fn neutral(&mut self) -> Result<(), DriverError> {
        self.speed_mps = 0.0;
        self.yaw_rate_radps = 0.0;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::gate::{CommandView, GateConfig, GateInputs, HealthView, SafetyGate};
    use ipc_types::{DriveCommand, DriveMode, GateState, Header, SystemHealth};

    const MS: u64 = NS_PER_MS;

    #[test]
    fn first_call_integrates_nothing() {
        let mut s = SimDrive::new(Pose2 {
            x_m: 1.0,
            y_m: 2.0,
            yaw_rad: 0.5,
        });
        s.apply(1.0, 0.3, 5_000 * MS).unwrap();
        assert_eq!(
            s.odometry(),
            Pose2 {
                x_m: 1.0,
                y_m: 2.0,
                yaw_rad: 0.5
            }
        );
        assert_eq!(s.name(), "sim");
    }

    #[test]
    fn straight_line() {
        let mut s = SimDrive::new(Pose2::default());
        let mut t = 1_000 * MS;
        for _ in 0..=100 {
            s.apply(0.5, 0.0, t).unwrap();
            t += 20 * MS;
        }
        // 100 intervals of 20 ms at 0.5 m/s.
        let p = s.odometry();
        assert!((p.x_m - 1.0).abs() < 1e-9, "{p:?}");
        assert!(p.y_m.abs() < 1e-9 && p.yaw_rad.abs() < 1e-12);
    }

    #[test]
    fn circle_of_radius_v_over_w() {
        let (v, w) = (0.6f32, 0.4f32);
        let r = f64::from(v / w);
        let mut s = SimDrive::new(Pose2::default());
        let mut t = 0;
        // Half a turn: pi / w seconds, in 20 ms steps (~392.7 steps; integrate the rest).
        let half_ns = (std::f64::consts::PI / f64::from(w) * 1e9) as u64;
        while t + 20 * MS <= half_ns {
            s.apply(v, w, t).unwrap();
            let p = s.odometry();
            // Centre of the circle at (0, r) for a left turn from the origin heading +x.
            let d = (p.x_m.powi(2) + (p.y_m - r).powi(2)).sqrt();
            assert!((d - r).abs() < 1e-6, "off the circle by {}", d - r);
            t += 20 * MS;
        }
        s.apply(v, w, t).unwrap();
        s.apply(v, w, half_ns).unwrap();
        let p = s.odometry();
        assert!(
            p.x_m.abs() < 1e-5 && (p.y_m - 2.0 * r).abs() < 1e-5,
            "{p:?}"
        );
        assert!((p.yaw_rad.abs() - std::f64::consts::PI).abs() < 1e-5);
    }

    #[test]
    fn brakes_after_the_hold_within_0_15_m_from_0_6() {
        let mut s = SimDrive::new(Pose2::default());
        let t0 = 1_000 * MS;
        s.apply(0.6, 0.0, t0).unwrap();
        s.coast_to(t0 + 100 * MS);
        assert!((s.odometry().x_m - 0.06).abs() < 1e-6);
        assert_eq!(s.velocity(), (0.6, 0.0));
        s.coast_to(t0 + 350 * MS);
        let (v, _) = s.velocity();
        assert!((v - 0.3).abs() < 1e-6, "{v}");
        s.coast_to(t0 + 5_000 * MS);
        assert_eq!(s.velocity(), (0.0, 0.0));
        // 0.06 m during the hold, then v^2 / 2a = 0.36 / 2.4 = 0.15 m.
        let braking = s.odometry().x_m - 0.06;
        assert!((braking - 0.15).abs() < 1e-6, "{braking}");
    }

    #[test]
    fn a_long_gap_is_bounded_by_the_braking_model() {
        let mut s = SimDrive::new(Pose2::default());
        s.apply(0.6, 0.5, 0).unwrap();
        s.apply(0.0, 0.0, 3_600_000 * MS).unwrap();
        let p = s.odometry();
        assert!(p.x_m.hypot(p.y_m) < 0.06 + 0.15 + 1e-3, "{p:?}");
    }

    #[test]
    fn non_finite_is_refused_and_the_chair_brakes() {
        let mut s = SimDrive::new(Pose2::default());
        s.apply(0.5, 0.0, 0).unwrap();
        assert!(matches!(
            s.apply(f32::NAN, 0.0, 20 * MS),
            Err(DriverError::NotFinite {
                field: "speed_mps",
                ..
            })
        ));
        assert!(matches!(
            s.apply(0.1, f32::INFINITY, 40 * MS),
            Err(DriverError::NotFinite {
                field: "yaw_rate_radps",
                ..
            })
        ));
        s.coast_to(2_000 * MS);
        assert_eq!(s.velocity(), (0.0, 0.0));
        assert!(s.odometry().x_m.is_finite());
    }

    #[test]
    fn gate_and_sim_stop_within_0_15_m_from_0_6() {
        // The gate's ramp applied to the sim: the stop from 0.6 m/s covers ~0.15 m (the
        // zero-order hold of 20 ms steps makes it 0.144 m: each step holds the lower speed).
        let mut g = SafetyGate::new(GateConfig::default());
        let mut s = SimDrive::new(Pose2::default());
        let mut now = 1_000 * MS;
        let health = |now: u64| HealthView {
            received_ns: now,
            health: SystemHealth {
                header: Header::new(0, now, 0),
                ..Default::default()
            },
        };
        let mut x_at_stop = None;
        for i in 0..200 {
            now += 20 * MS;
            let c = CommandView {
                received_ns: now,
                command: DriveCommand {
                    header: Header::new(i, now, now),
                    mode: DriveMode::Auto as u32,
                    speed_mps: 0.6,
                    ..Default::default()
                },
            };
            let h = health(now);
            let cmd = (i < 100).then_some(&c);
            let o = g.step(
                &GateInputs {
                    now_ns: now,
                    command: cmd,
                    health: Some(&h),
                    invalid_command_at_ns: None,
                    shutting_down: false,
                    driver_fault: false,
                },
                0.02,
            );
            s.apply(o.speed_mps, o.yaw_rate_radps, now).unwrap();
            if o.state != GateState::Driving && x_at_stop.is_none() {
                x_at_stop = Some(s.odometry().x_m);
            }
        }
        let d = s.odometry().x_m - x_at_stop.unwrap();
        assert!((d - 0.15).abs() < 0.01, "{d}");
    }
}
