//! The serial joystick driver against the emulated microcontroller, through a pseudo-terminal.
//!
//! The driver opens the pty's slave like a real serial device; the test reads the master side
//! and feeds the bytes to [`JoystickEmulator`]. Times are simulated: the test passes the same
//! `now_ns` to the driver and to the emulator, so the contract's 100 ms timeout is checked
//! exactly and no assertion depends on how fast the machine is. The only real-time wait is a
//! generous guard (30 s) against a test that would otherwise hang on a lost byte.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use actuation::drivers::{DriveDriver, DriverError, SerialDriverConfig, SerialJoystickDriver};
use actuation::joystick_protocol::{encode, JoystickFrame, LINK_TIMEOUT_NS};
use freespace_tests::joystick_emulator::{EmulatorConfig, JoystickEmulator, NeutralReason};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::pty::openpty;
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use std::os::fd::{AsFd, OwnedFd};

const MS: u64 = 1_000_000;
const PERIOD_NS: u64 = 20 * MS;
/// Guard against a hung test, not a runtime limit.
const READ_GUARD_MS: u16 = 30_000;

/// One pty pair: the driver on the slave, the emulator on the master.
struct Line {
    master: OwnedFd,
    slave: OwnedFd,
    driver: SerialJoystickDriver,
    emulator: JoystickEmulator,
}

impl Line {
    fn open() -> Self {
        let pty = openpty(None, None).expect("openpty");
        for fd in [&pty.master, &pty.slave] {
            let mut t = tcgetattr(fd).expect("tcgetattr");
            cfmakeraw(&mut t);
            tcsetattr(fd, SetArg::TCSANOW, &t).expect("tcsetattr");
        }
        let path = nix::unistd::ttyname(&pty.slave).expect("ttyname of the slave");
        let cfg = SerialDriverConfig {
            port: path.to_string_lossy().into_owned(),
            ..SerialDriverConfig::default()
        };
        let driver = SerialJoystickDriver::open(&cfg).expect("open the driver on the pty");
        Self {
            master: pty.master,
            slave: pty.slave,
            driver,
            emulator: JoystickEmulator::new(EmulatorConfig::default()),
        }
    }

    /// Reads the master side into the emulator (received at `now_ns`) until it has decoded
    /// `items` more frame-sized items (accepted or rejected).
    fn pump(&mut self, items: u64, now_ns: u64) {
        let target = self.emulator.counters().frames_seen() + items;
        let mut buf = [0u8; 256];
        while self.emulator.counters().frames_seen() < target {
            let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
            let ready = poll(&mut fds, PollTimeout::from(READ_GUARD_MS)).expect("poll");
            assert!(ready > 0, "no bytes from the driver for {READ_GUARD_MS} ms");
            let n = nix::unistd::read(&self.master, &mut buf).expect("read the master");
            assert!(n > 0, "pty closed");
            self.emulator.feed(&buf[..n], now_ns);
        }
    }

    /// `apply` through the driver, then the emulator reads the frame.
    fn apply(&mut self, speed_mps: f32, yaw_rate_radps: f32, now_ns: u64) {
        self.driver
            .apply(speed_mps, yaw_rate_radps, now_ns)
            .expect("apply");
        self.pump(1, now_ns);
    }

    /// Bytes injected on the line, as if from the computer's side.
    fn inject(&mut self, bytes: &[u8]) {
        let mut rest = bytes;
        while !rest.is_empty() {
            let n = nix::unistd::write(&self.slave, rest).expect("write the slave");
            rest = &rest[n..];
        }
    }

    /// Drives at 50 Hz for `frames` periods from `*t`.
    fn drive(&mut self, speed_mps: f32, yaw_rate_radps: f32, frames: usize, t: &mut u64) {
        for _ in 0..frames {
            *t += PERIOD_NS;
            self.apply(speed_mps, yaw_rate_radps, *t);
            assert_eq!(self.emulator.output(*t).reason, NeutralReason::None);
        }
    }
}

fn assert_volts(got: f32, want: f32) {
    assert!((got - want).abs() < 1e-3, "{got} V, expected {want} V");
}

#[test]
fn commands_at_50_hz_produce_the_expected_voltages() {
    let mut line = Line::open();
    let t0 = 1_000 * MS;
    assert_eq!(line.emulator.output(t0).reason, NeutralReason::PowerUp);
    let mut t = t0;
    line.drive(0.5, 0.0, 50, &mut t);
    let o = line.emulator.output(t);
    // 0.5 m/s of 1.0 m/s full deflection: 2.5 V + 0.5 * 1.2 V.
    assert_volts(o.v_speed, 3.1);
    assert_volts(o.v_steer, 2.5);
    assert!(!o.neutral);
    line.drive(0.0, 0.4, 5, &mut t);
    let o = line.emulator.output(t);
    assert_volts(o.v_speed, 2.5);
    assert_volts(o.v_steer, 3.1);
    line.drive(-0.3, -0.8, 5, &mut t);
    let o = line.emulator.output(t);
    assert_volts(o.v_speed, 2.5 - 0.36);
    assert_volts(o.v_steer, 1.3);
    // Beyond full scale: clamped to 2.5 +- 1.2 V.
    line.drive(3.0, 9.0, 2, &mut t);
    let o = line.emulator.output(t);
    assert_volts(o.v_speed, 3.7);
    assert_volts(o.v_steer, 3.7);
    assert_eq!(line.emulator.counters().frames_ok, 62);
    assert_eq!(line.emulator.counters().frames_seen(), 62);
    // The sequence number advanced every frame.
    assert_eq!(line.driver.next_seq(), 62);
}

#[test]
fn no_frame_for_100_ms_is_neutral_timeout() {
    let mut line = Line::open();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.2, 10, &mut t);
    // apply() is no longer called.
    assert_eq!(
        line.emulator.output(t + LINK_TIMEOUT_NS).reason,
        NeutralReason::None
    );
    let o = line.emulator.output(t + LINK_TIMEOUT_NS + 1);
    assert_eq!((o.neutral, o.reason), (true, NeutralReason::Timeout));
    assert_volts(o.v_speed, 2.5);
    assert_volts(o.v_steer, 2.5);
    // Frames again: the far end follows again.
    let mut t = t + 500 * MS;
    line.drive(0.5, 0.0, 1, &mut t);
    assert_volts(line.emulator.output(t).v_speed, 3.1);
}

#[test]
fn a_corrupted_crc_is_neutral_bad_crc_until_the_next_good_frame() {
    let mut line = Line::open();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.0, 5, &mut t);
    let mut bad = encode(&JoystickFrame {
        seq: line.driver.next_seq(),
        speed: 32_767,
        steer: 0,
        flags: 0,
    });
    bad[8] ^= 0x01;
    line.inject(&bad);
    t += PERIOD_NS;
    line.pump(1, t);
    let o = line.emulator.output(t);
    assert_eq!((o.neutral, o.reason), (true, NeutralReason::BadCrc));
    assert_volts(o.v_speed, 2.5);
    assert_eq!(line.emulator.counters().bad_crc, 1);
    // The driver's next frame is good and advances the sequence number: driving again.
    line.drive(0.25, 0.0, 1, &mut t);
    assert_volts(line.emulator.output(t).v_speed, 2.8);
}

#[test]
fn a_resent_sequence_number_is_neutral_sequence_stalled() {
    let mut line = Line::open();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.0, 5, &mut t);
    let last = line.emulator.last_frame().expect("a frame was accepted");
    assert_eq!(Some(last), line.driver.last_frame());
    line.inject(&encode(&last));
    t += PERIOD_NS;
    line.pump(1, t);
    let o = line.emulator.output(t);
    assert_eq!(
        (o.neutral, o.reason),
        (true, NeutralReason::SequenceStalled)
    );
    // A stalled frame is no heartbeat: 100 ms after the last good one, still neutral.
    assert!(line.emulator.output(t + LINK_TIMEOUT_NS).neutral);
    line.drive(0.5, 0.0, 1, &mut t);
    assert_volts(line.emulator.output(t).v_speed, 3.1);
}

#[test]
fn garbage_between_frames_is_skipped() {
    let mut line = Line::open();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.0, 3, &mut t);
    // Noise without the sync byte: discarded, nothing else happens.
    let noise: Vec<u8> = (0u8..=255).filter(|&b| b != 0xA5).collect();
    line.inject(&noise);
    line.drive(0.25, 0.4, 1, &mut t);
    let o = line.emulator.output(t);
    assert!(!o.neutral);
    assert_volts(o.v_speed, 2.8);
    assert_volts(o.v_steer, 3.1);
    assert_eq!(line.emulator.counters().garbage_bytes, noise.len() as u64);
    // Noise that contains a false sync: the false frame is rejected, but the good frame
    // right after it is still found and applied.
    line.inject(&[0x00, 0xA5, 0x5A, 0x07, 0x01]);
    t += PERIOD_NS;
    line.driver.apply(-0.3, 0.0, t).expect("apply");
    while line.emulator.counters().frames_ok < 5 {
        line.pump(1, t);
    }
    let o = line.emulator.output(t);
    assert!(!o.neutral, "{o:?}");
    assert_volts(o.v_speed, 2.5 - 0.36);
}

#[test]
fn neutral_sends_the_neutral_request_flag() {
    let mut line = Line::open();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.0, 3, &mut t);
    line.driver.neutral().expect("neutral");
    line.pump(1, t);
    let o = line.emulator.output(t);
    assert_eq!(
        (o.neutral, o.reason),
        (true, NeutralReason::NeutralRequested)
    );
    assert_volts(o.v_speed, 2.5);
}

#[test]
fn a_nan_command_sends_neutral_and_is_refused() {
    let mut line = Line::open();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.0, 3, &mut t);
    t += PERIOD_NS;
    let e = line.driver.apply(f32::NAN, 0.0, t).unwrap_err();
    assert!(
        matches!(
            e,
            DriverError::NotFinite {
                field: "speed_mps",
                ..
            }
        ),
        "{e:?}"
    );
    line.pump(1, t);
    assert_eq!(
        line.emulator.output(t).reason,
        NeutralReason::NeutralRequested
    );
}

#[test]
fn a_closed_line_is_an_io_error_naming_the_port() {
    let mut line = Line::open();
    let port = line.driver.config().port.clone();
    let mut t = 1_000 * MS;
    line.drive(0.5, 0.0, 1, &mut t);
    drop(line.master);
    // The kernel may take the first write after the hang-up; it refuses the ones after.
    let mut err = None;
    for _ in 0..10 {
        t += PERIOD_NS;
        if let Err(e) = line.driver.apply(0.5, 0.0, t) {
            err = Some(e);
            break;
        }
    }
    match err {
        Some(DriverError::Io { port: p, .. }) => assert_eq!(p, port),
        other => panic!("expected an Io error, got {other:?}"),
    }
}
