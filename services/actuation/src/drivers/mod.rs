//! What turns the gate's output into motion.
//!
//! - [`sim::SimDrive`]: the simulated chair (unicycle kinematics, brakes on its own when
//!   commands stop);
//! - [`serial::SerialJoystickDriver`]: the serial joystick emulator, a microcontroller with two
//!   DAC outputs on the chair's joystick port (wire contract in
//!   [`crate::joystick_protocol`]).
//!
//! Every driver has a link-level heartbeat on its far side: if the actuator stops calling
//! [`DriveDriver::apply`], the chair stops without it.

pub mod serial;
pub mod sim;

pub use serial::{
    command_to_voltages, velocity_to_command, SerialDriverConfig, SerialJoystickDriver,
    VoltageScale,
};
pub use sim::{SimDrive, SimDriveConfig};

/// A planar pose of `base` in the odometry (world) frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// x, metres
    pub x_m: f64,
    /// y, metres
    pub y_m: f64,
    /// heading, radians, in `(-pi, pi]`
    pub yaw_rad: f64,
}

/// A driver failed. Every variant names the port or field and the offending value.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The driver's configuration failed validation; every problem is listed.
    #[error("invalid driver config: {}", problems.join("; "))]
    InvalidConfig {
        /// one line per problem, each naming the field and value
        problems: Vec<String>,
    },
    /// The serial port could not be opened or configured.
    #[error("cannot open serial port {port}")]
    Open {
        /// the port path
        port: String,
        /// why
        #[source]
        source: serialport::Error,
    },
    /// Writing a frame to the serial port failed (the link is down: stop).
    #[error("write to serial port {port} failed")]
    Io {
        /// the port path
        port: String,
        /// why
        #[source]
        source: std::io::Error,
    },
    /// A commanded value is NaN or infinite; the driver did not apply it.
    #[error("{field} is not finite: {value}")]
    NotFinite {
        /// `speed_mps` or `yaw_rate_radps`
        field: &'static str,
        /// the value
        value: f32,
    },
}

/// A drive: applies speed and yaw rate, reports odometry.
pub trait DriveDriver: Send {
    /// Applies a forward speed (m/s, negative: reverse) and yaw rate (rad/s, left positive)
    /// at `now_ns` (CLOCK_MONOTONIC). The service calls it every cycle (50 Hz), also while
    /// stopped: the far end takes a silence of 100 ms as a dead computer.
    fn apply(
        &mut self,
        speed_mps: f32,
        yaw_rate_radps: f32,
        now_ns: u64,
    ) -> Result<(), DriverError>;

    /// The pose of `base` in the odometry frame.
    fn odometry(&self) -> Pose2;

    /// A short name for logs and `chair/state` consumers.
    fn name(&self) -> &'static str;

    /// Puts the drive in neutral (on shutdown).
    fn neutral(&mut self) -> Result<(), DriverError>;
}

/// Checks that a commanded pair is finite.
pub(crate) fn check_finite(speed_mps: f32, yaw_rate_radps: f32) -> Result<(), DriverError> {
    for (field, value) in [("speed_mps", speed_mps), ("yaw_rate_radps", yaw_rate_radps)] {
        if !value.is_finite() {
            return Err(DriverError::NotFinite { field, value });
        }
    }
    Ok(())
}
