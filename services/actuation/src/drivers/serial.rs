//! The computer side of the serial joystick emulator (wire contract:
//! [`crate::joystick_protocol`]).
//!
//! [`SerialJoystickDriver::apply`] maps speed and yaw rate linearly to signed 16-bit
//! deflections of full scale (`max_speed_mps` is full forward deflection, and equally full
//! reverse; `max_yaw_rate_radps` full left / right), clamps them, and writes one frame with the
//! next sequence number.
//!
//! **The service must call `apply` every cycle at 50 Hz, also while stopped** (sending zero).
//! The far end goes neutral when no valid frame has arrived for 100 ms
//! ([`LINK_TIMEOUT_NS`](crate::joystick_protocol::LINK_TIMEOUT_NS)): that is the heartbeat
//! that stops the chair when this process dies. [`DriveDriver::neutral`] sends a neutral frame
//! with the `NEUTRAL_REQUEST` flag, for shutdown.
//!
//! The far end turns a deflection into a voltage as [`command_to_voltages`] does: neutral
//! (2.5 V) plus the deflection's share of the span (1.2 V), the thesis' analog joystick
//! convention (about 1.1 V to 3.9 V full scale).
//!
//! The chair gives no feedback over this link, so [`DriveDriver::odometry`] is an open-loop
//! estimate: the commanded speed and yaw rate integrated by a [`SimDrive`] (which also brakes
//! when frames stop, as the chair does). Treat it as dead reckoning of commands, not as
//! measured motion.

use super::sim::SimDrive;
use super::{check_finite, DriveDriver, DriverError, Pose2};
use crate::joystick_protocol::{encode, JoystickFrame, FLAG_NEUTRAL_REQUEST, FULL_SCALE};
use ipc_types::{MAX_SPEED_MPS, MAX_YAW_RATE_RADPS};
use serde::Deserialize;
use std::io::Write;
use std::time::Duration;

/// Lowest voltage of the joystick port's full scale, V.
pub const MIN_OUTPUT_V: f32 = 1.1;
/// Highest voltage of the joystick port's full scale, V.
pub const MAX_OUTPUT_V: f32 = 3.9;
/// Largest allowed deflection from neutral, V (half of 1.1 V..3.9 V).
pub const MAX_SPAN_V: f32 = 1.4;
/// A write that cannot complete within this is a link failure (one frame period).
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(20);

/// The `[serial]` table of the actuation config.
#[derive(Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SerialDriverConfig {
    /// serial device of the microcontroller
    pub port: String,
    /// baud rate
    pub baud: u32,
    /// output voltage at neutral, V
    pub neutral_v: f32,
    /// deflection from neutral at full scale, V (at most 1.4 and inside 1.1 V..3.9 V)
    pub span_v: f32,
    /// speed at full forward (and full reverse) deflection, m/s
    pub max_speed_mps: f32,
    /// yaw rate at full lateral deflection, rad/s
    pub max_yaw_rate_radps: f32,
}

impl Default for SerialDriverConfig {
    fn default() -> Self {
        Self {
            port: "/dev/ttyACM0".to_string(),
            baud: 115_200,
            neutral_v: 2.5,
            span_v: 1.2,
            max_speed_mps: 1.0,
            max_yaw_rate_radps: 0.8,
        }
    }
}

impl SerialDriverConfig {
    /// Checks every field; returns every problem at once, each naming the field and value.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut p = Vec::new();
        if self.port.trim().is_empty() {
            p.push(format!("port = {:?} must name a serial device", self.port));
        }
        if !(1_200..=4_000_000).contains(&self.baud) {
            p.push(format!("baud = {} must be in 1200..=4000000", self.baud));
        }
        let neutral_ok = self.neutral_v.is_finite()
            && self.neutral_v > MIN_OUTPUT_V
            && self.neutral_v < MAX_OUTPUT_V;
        if !neutral_ok {
            p.push(format!(
                "neutral_v = {} must be finite and inside ({MIN_OUTPUT_V}, {MAX_OUTPUT_V})",
                self.neutral_v
            ));
        }
        let span_ok = self.span_v.is_finite() && self.span_v > 0.0 && self.span_v <= MAX_SPAN_V;
        if !span_ok {
            p.push(format!(
                "span_v = {} must be finite and in (0, {MAX_SPAN_V}]",
                self.span_v
            ));
        }
        // Both ends of the swing must stay inside the full scale (small float slack).
        if neutral_ok && span_ok {
            let (lo, hi) = (self.neutral_v - self.span_v, self.neutral_v + self.span_v);
            if lo < MIN_OUTPUT_V - 1e-4 || hi > MAX_OUTPUT_V + 1e-4 {
                p.push(format!(
                    "neutral_v = {} +- span_v = {} swings {lo}..{hi} V, outside {MIN_OUTPUT_V}..{MAX_OUTPUT_V} V",
                    self.neutral_v, self.span_v
                ));
            }
        }
        let speed_ok = self.max_speed_mps.is_finite()
            && self.max_speed_mps > 0.0
            && self.max_speed_mps <= MAX_SPEED_MPS;
        if !speed_ok {
            p.push(format!(
                "max_speed_mps = {} must be finite and in (0, {MAX_SPEED_MPS}]",
                self.max_speed_mps
            ));
        }
        let yaw_ok = self.max_yaw_rate_radps.is_finite()
            && self.max_yaw_rate_radps > 0.0
            && self.max_yaw_rate_radps <= MAX_YAW_RATE_RADPS;
        if !yaw_ok {
            p.push(format!(
                "max_yaw_rate_radps = {} must be finite and in (0, {MAX_YAW_RATE_RADPS}]",
                self.max_yaw_rate_radps
            ));
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(p)
        }
    }

    /// The voltage convention of this config.
    pub fn voltage_scale(&self) -> VoltageScale {
        VoltageScale {
            neutral_v: self.neutral_v,
            span_v: self.span_v,
        }
    }
}

/// How the far end turns deflections into voltages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoltageScale {
    /// output at neutral, V
    pub neutral_v: f32,
    /// deflection from neutral at full scale, V
    pub span_v: f32,
}

impl Default for VoltageScale {
    fn default() -> Self {
        SerialDriverConfig::default().voltage_scale()
    }
}

/// `value / full` as a clamped deflection of full scale; NaN gives neutral.
fn to_full_scale(value: f32, full: f32) -> i16 {
    let ratio = value / full;
    if !ratio.is_finite() {
        return 0;
    }
    let scaled = (ratio.clamp(-1.0, 1.0) * f32::from(FULL_SCALE)).round();
    // In -32767..=32767 after the clamp; the cast cannot wrap.
    scaled as i16
}

/// Maps speed (m/s) and yaw rate (rad/s, left positive) to the frame's `speed` and `steer`
/// deflections, clamped to full scale. A non-finite input maps to neutral (0).
pub fn velocity_to_command(
    speed_mps: f32,
    yaw_rate_radps: f32,
    cfg: &SerialDriverConfig,
) -> (i16, i16) {
    (
        to_full_scale(speed_mps, cfg.max_speed_mps),
        to_full_scale(yaw_rate_radps, cfg.max_yaw_rate_radps),
    )
}

/// The far end's output voltages for a pair of deflections:
/// `neutral_v + span_v * value / 32767` per channel (`-32768` counts as `-32767`).
pub fn command_to_voltages(speed_cmd: i16, steer_cmd: i16, scale: VoltageScale) -> (f32, f32) {
    let volts = |cmd: i16| {
        let c = cmd.max(-FULL_SCALE);
        scale.neutral_v + scale.span_v * f32::from(c) / f32::from(FULL_SCALE)
    };
    (volts(speed_cmd), volts(steer_cmd))
}

/// The driver: one open serial port and the frame sequence number.
#[derive(Debug)]
pub struct SerialJoystickDriver {
    cfg: SerialDriverConfig,
    port: Box<dyn serialport::SerialPort>,
    next_seq: u8,
    last_frame: Option<JoystickFrame>,
    odometry: SimDrive,
}

impl SerialJoystickDriver {
    /// Validates `cfg` and opens the port (8N1, no flow control, writes time out after
    /// [`WRITE_TIMEOUT`]). Sends nothing: the far end holds neutral until the first frame.
    pub fn open(cfg: &SerialDriverConfig) -> Result<Self, DriverError> {
        cfg.validate()
            .map_err(|problems| DriverError::InvalidConfig { problems })?;
        let port = serialport::new(&cfg.port, cfg.baud)
            .timeout(WRITE_TIMEOUT)
            .open()
            .map_err(|source| DriverError::Open {
                port: cfg.port.clone(),
                source,
            })?;
        Ok(Self {
            cfg: cfg.clone(),
            port,
            next_seq: 0,
            last_frame: None,
            odometry: SimDrive::new(Pose2::default()),
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &SerialDriverConfig {
        &self.cfg
    }

    /// The frame last written (or attempted), if any.
    pub fn last_frame(&self) -> Option<JoystickFrame> {
        self.last_frame
    }

    /// The sequence number the next frame will carry.
    pub fn next_seq(&self) -> u8 {
        self.next_seq
    }

    /// Encodes and writes one frame. The sequence number advances even when the write
    /// fails, so a retry is never mistaken for a frozen sender.
    fn send(&mut self, speed: i16, steer: i16, flags: u8) -> Result<(), DriverError> {
        let frame = JoystickFrame {
            seq: self.next_seq,
            speed,
            steer,
            flags,
        };
        self.next_seq = self.next_seq.wrapping_add(1);
        self.last_frame = Some(frame);
        self.port
            .write_all(&encode(&frame))
            .map_err(|source| DriverError::Io {
                port: self.cfg.port.clone(),
                source,
            })
    }
}

impl DriveDriver for SerialJoystickDriver {
    /// Writes one frame for `speed_mps`, `yaw_rate_radps` (clamped to full scale). A NaN or
    /// infinite value sends a neutral frame instead and returns [`DriverError::NotFinite`]
    /// (or [`DriverError::Io`] if even that write failed).
    fn apply(
        &mut self,
        speed_mps: f32,
        yaw_rate_radps: f32,
        now_ns: u64,
    ) -> Result<(), DriverError> {
        if let Err(e) = check_finite(speed_mps, yaw_rate_radps) {
            self.send(0, 0, FLAG_NEUTRAL_REQUEST)?;
            self.odometry.coast_to(now_ns);
            return Err(e);
        }
        let (speed, steer) = velocity_to_command(speed_mps, yaw_rate_radps, &self.cfg);
        self.send(speed, steer, 0)?;
        // Odometry from what was actually sent (after clamping).
        let full = f32::from(FULL_SCALE);
        let v = f32::from(speed) / full * self.cfg.max_speed_mps;
        let w = f32::from(steer) / full * self.cfg.max_yaw_rate_radps;
        self.odometry.apply(v, w, now_ns)
    }

    fn odometry(&self) -> Pose2 {
        self.odometry.odometry()
    }

    fn name(&self) -> &'static str {
        "serial-joystick"
    }

    fn neutral(&mut self) -> Result<(), DriverError> {
        self.send(0, 0, FLAG_NEUTRAL_REQUEST)?;
        self.odometry.neutral()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_deserializes() {
        let cfg = SerialDriverConfig::default();
        assert_eq!(cfg.validate(), Ok(()));
        let cfg: SerialDriverConfig =
            toml::from_str("port = \"/dev/ttyUSB1\"\nspan_v = 1.0").unwrap();
        assert_eq!(
            (cfg.port.as_str(), cfg.span_v, cfg.baud),
            ("/dev/ttyUSB1", 1.0, 115_200)
        );
        assert!(toml::from_str::<SerialDriverConfig>("spam_v = 1.0").is_err());
    }

    #[test]
    fn validate_reports_every_problem() {
        let cfg = SerialDriverConfig {
            port: " ".into(),
            baud: 0,
            neutral_v: f32::NAN,
            span_v: 1.5,
            max_speed_mps: 0.0,
            max_yaw_rate_radps: 9.0,
        };
        let p = cfg.validate().unwrap_err();
        assert_eq!(p.len(), 6, "{p:?}");
        assert!(p.iter().any(|s| s.starts_with("span_v = 1.5 ")));
        assert!(p.iter().any(|s| s.starts_with("neutral_v = NaN ")));
        // Span fine on its own, but the swing leaves the full scale.
        let cfg = SerialDriverConfig {
            neutral_v: 3.0,
            span_v: 1.2,
            ..SerialDriverConfig::default()
        };
        let p = cfg.validate().unwrap_err();
        assert_eq!(p.len(), 1);
        assert!(p[0].contains("outside 1.1..3.9"), "{}", p[0]);
        // The widest allowed swing: 2.5 +- 1.4.
        let cfg = SerialDriverConfig {
            span_v: 1.4,
            ..SerialDriverConfig::default()
        };
        assert_eq!(cfg.validate(), Ok(()));
    }

    #[test]
    fn velocity_maps_linearly_and_clamps() {
        let cfg = SerialDriverConfig::default();
        assert_eq!(velocity_to_command(0.0, 0.0, &cfg), (0, 0));
        assert_eq!(velocity_to_command(0.5, 0.4, &cfg), (16_384, 16_384));
        assert_eq!(velocity_to_command(1.0, -0.8, &cfg), (32_767, -32_767));
        assert_eq!(velocity_to_command(7.0, -9.0, &cfg), (32_767, -32_767));
        assert_eq!(velocity_to_command(f32::NAN, f32::INFINITY, &cfg), (0, 0));
    }

    #[test]
    fn voltages_follow_the_thesis_convention() {
        let s = VoltageScale::default();
        assert_eq!(command_to_voltages(0, 0, s), (2.5, 2.5));
        let (v, w) = command_to_voltages(32_767, -32_767, s);
        assert!((v - 3.7).abs() < 1e-6 && (w - 1.3).abs() < 1e-6);
        let (v, _) = command_to_voltages(16_384, 0, s);
        assert!((v - 3.1).abs() < 1e-4, "{v}");
        let (v, _) = command_to_voltages(i16::MIN, 0, s);
        assert!((v - 1.3).abs() < 1e-6);
    }

    #[test]
    fn open_rejects_bad_config_and_missing_port() {
        let bad = SerialDriverConfig {
            span_v: 0.0,
            ..SerialDriverConfig::default()
        };
        assert!(matches!(
            SerialJoystickDriver::open(&bad),
            Err(DriverError::InvalidConfig { problems }) if problems.len() == 1
        ));
        let missing = SerialDriverConfig {
            port: "/nonexistent/tty-freespace".into(),
            ..SerialDriverConfig::default()
        };
        match SerialJoystickDriver::open(&missing) {
            Err(DriverError::Open { port, .. }) => assert_eq!(port, "/nonexistent/tty-freespace"),
            other => panic!("expected Open error, got {other:?}"),
        }
    }
}
