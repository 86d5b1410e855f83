//! The far end of the serial joystick link: a software model of the microcontroller that
//! enforces the contract of [`actuation::joystick_protocol`].
//!
//! Time is passed in (`now_ns`), so tests can use simulated times. Rules:
//!
//! - neutral at power-up until the first valid frame ([`NeutralReason::PowerUp`]);
//! - neutral when no valid frame came for more than `link_timeout_ns`
//!   ([`NeutralReason::Timeout`]);
//! - neutral on a bad CRC, latched until the next valid frame with a sequence number that
//!   differs from the last accepted one ([`NeutralReason::BadCrc`]); a frame with reserved
//!   flags or a `-32768` value (good CRC, bad content) latches the same way
//!   ([`NeutralReason::InvalidFrame`]);
//! - neutral when a frame repeats the last accepted sequence number, latched the same way
//!   ([`NeutralReason::SequenceStalled`]); such a frame does not refresh the timeout;
//! - neutral while the last accepted frame carries `NEUTRAL_REQUEST`
//!   ([`NeutralReason::NeutralRequested`]) or `ESTOP` ([`NeutralReason::Estop`]);
//! - bytes outside frames are discarded and counted; they alone change nothing.

use actuation::drivers::{command_to_voltages, VoltageScale};
use actuation::joystick_protocol::{FrameDecoder, JoystickFrame, ProtocolError, LINK_TIMEOUT_NS};

/// Why the emulator outputs neutral.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeutralReason {
    /// not neutral: the last valid frame is applied
    None,
    /// no valid frame since power-up
    PowerUp,
    /// no valid frame within the link timeout
    Timeout,
    /// a frame failed its CRC (latched until a good frame with a new sequence number)
    BadCrc,
    /// a frame had a good CRC but reserved flags or an out-of-range value (latched)
    InvalidFrame,
    /// a frame repeated the last sequence number (latched)
    SequenceStalled,
    /// the last frame asked for neutral
    NeutralRequested,
    /// the last frame asked for an emergency stop
    Estop,
}

impl NeutralReason {
    /// snake_case name (for JSON output).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::PowerUp => "power_up",
            Self::Timeout => "timeout",
            Self::BadCrc => "bad_crc",
            Self::InvalidFrame => "invalid_frame",
            Self::SequenceStalled => "sequence_stalled",
            Self::NeutralRequested => "neutral_requested",
            Self::Estop => "estop",
        }
    }
}

/// What the two DAC channels output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorOutput {
    /// speed channel, V
    pub v_speed: f32,
    /// steer channel, V
    pub v_steer: f32,
    /// both channels held at neutral
    pub neutral: bool,
    /// why neutral (`None` when not)
    pub reason: NeutralReason,
}

/// The emulator's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorConfig {
    /// voltage convention of the outputs
    pub scale: VoltageScale,
    /// neutral after this long without a valid frame, ns
    pub link_timeout_ns: u64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            scale: VoltageScale::default(),
            link_timeout_ns: LINK_TIMEOUT_NS,
        }
    }
}

/// What the emulator has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EmulatorCounters {
    /// valid frames accepted
    pub frames_ok: u64,
    /// frames that failed their CRC
    pub bad_crc: u64,
    /// frames with a good CRC but bad content
    pub invalid_frames: u64,
    /// frames that repeated the last sequence number
    pub stalled: u64,
    /// bytes discarded outside frames
    pub garbage_bytes: u64,
}

impl EmulatorCounters {
    /// Every frame-sized item decoded so far (accepted or rejected).
    pub fn frames_seen(&self) -> u64 {
        self.frames_ok + self.bad_crc + self.invalid_frames + self.stalled
    }
}

/// The emulated microcontroller.
#[derive(Debug, Clone)]
pub struct JoystickEmulator {
    cfg: EmulatorConfig,
    decoder: FrameDecoder,
    /// the last accepted frame and when it arrived
    last_good: Option<(JoystickFrame, u64)>,
    /// a latched fault, cleared by a good frame with a new sequence number
    latched: Option<NeutralReason>,
    counters: EmulatorCounters,
}

impl JoystickEmulator {
    /// A powered-up emulator: neutral until the first valid frame.
    pub fn new(cfg: EmulatorConfig) -> Self {
        Self {
            cfg,
            decoder: FrameDecoder::new(),
            last_good: None,
            latched: None,
            counters: EmulatorCounters::default(),
        }
    }

    /// Takes bytes from the line, received at `now_ns`.
    pub fn feed(&mut self, bytes: &[u8], now_ns: u64) {
        for &b in bytes {
            let Some(item) = self.decoder.push(b) else {
                continue;
            };
            match item {
                Ok(frame) => {
                    let stalled = self
                        .last_good
                        .is_some_and(|(last, _)| last.seq == frame.seq);
                    if stalled {
                        self.counters.stalled += 1;
                        self.latched = Some(NeutralReason::SequenceStalled);
                    } else {
                        self.counters.frames_ok += 1;
                        self.last_good = Some((frame, now_ns));
                        self.latched = None;
                    }
                }
                Err(ProtocolError::BadCrc { .. }) => {
                    self.counters.bad_crc += 1;
                    self.latched = Some(NeutralReason::BadCrc);
                }
                Err(ProtocolError::Garbage { skipped }) => {
                    self.counters.garbage_bytes += skipped as u64;
                }
                Err(ProtocolError::UnknownFlags { .. } | ProtocolError::OutOfRange { .. }) => {
                    self.counters.invalid_frames += 1;
                    self.latched = Some(NeutralReason::InvalidFrame);
                }
            }
        }
    }

    /// The outputs at `now_ns`.
    pub fn output(&self, now_ns: u64) -> EmulatorOutput {
        let reason = match (self.latched, self.last_good) {
            (Some(fault), _) => fault,
            (None, None) => NeutralReason::PowerUp,
            (None, Some((_, at))) if now_ns.saturating_sub(at) > self.cfg.link_timeout_ns => {
                NeutralReason::Timeout
            }
            (None, Some((f, _))) if f.estop() => NeutralReason::Estop,
            (None, Some((f, _))) if f.neutral_request() => NeutralReason::NeutralRequested,
            (None, Some(_)) => NeutralReason::None,
        };
        let (v_speed, v_steer) = match (reason, self.last_good) {
            (NeutralReason::None, Some((f, _))) => {
                command_to_voltages(f.speed, f.steer, self.cfg.scale)
            }
            _ => (self.cfg.scale.neutral_v, self.cfg.scale.neutral_v),
        };
        EmulatorOutput {
            v_speed,
            v_steer,
            neutral: reason != NeutralReason::None,
            reason,
        }
    }

    /// The last accepted frame, if any.
    pub fn last_frame(&self) -> Option<JoystickFrame> {
        self.last_good.map(|(f, _)| f)
    }

    /// What the emulator has seen so far.
    pub fn counters(&self) -> EmulatorCounters {
        self.counters
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use actuation::joystick_protocol::{encode, FLAG_ESTOP, FLAG_NEUTRAL_REQUEST};

    const MS: u64 = 1_000_000;

    fn frame(seq: u8, speed: i16, steer: i16) -> [u8; 10] {
        encode(&JoystickFrame {
            seq,
            speed,
            steer,
            flags: 0,
        })
    }

    fn emu() -> JoystickEmulator {
        JoystickEmulator::new(EmulatorConfig::default())
    }

    fn driving(e: &JoystickEmulator, now: u64) -> bool {
        e.output(now).reason == NeutralReason::None
    }

    #[test]
    fn power_up_is_neutral_until_a_valid_frame() {
        let mut e = emu();
        let o = e.output(0);
        assert_eq!(
            (o.v_speed, o.v_steer, o.neutral, o.reason),
            (2.5, 2.5, true, NeutralReason::PowerUp)
        );
        e.feed(&[0x00, 0x13, 0x37], 1);
        assert_eq!(e.output(1).reason, NeutralReason::PowerUp);
        e.feed(&frame(0, 16_384, -32_767), 10 * MS);
        let o = e.output(10 * MS);
        assert!(!o.neutral);
        assert!(
            (o.v_speed - 3.1).abs() < 1e-3 && (o.v_steer - 1.3).abs() < 1e-6,
            "{o:?}"
        );
    }

    #[test]
    fn timeout_after_100_ms_without_a_valid_frame() {
        let mut e = emu();
        e.feed(&frame(0, 1000, 0), 0);
        assert!(driving(&e, 100 * MS));
        let o = e.output(100 * MS + 1);
        assert_eq!(
            (o.neutral, o.reason, o.v_speed),
            (true, NeutralReason::Timeout, 2.5)
        );
        e.feed(&frame(1, 1000, 0), 200 * MS);
        assert!(driving(&e, 200 * MS));
    }

    #[test]
    fn bad_crc_latches_until_a_good_advancing_frame() {
        let mut e = emu();
        e.feed(&frame(5, 1000, 0), 0);
        let mut bad = frame(6, 1000, 0);
        bad[9] ^= 0xFF;
        e.feed(&bad, 10 * MS);
        assert_eq!(e.output(10 * MS).reason, NeutralReason::BadCrc);
        // The same sequence number as the last accepted frame does not clear it...
        e.feed(&frame(5, 1000, 0), 20 * MS);
        assert!(e.output(20 * MS).neutral);
        // ...a new one does.
        e.feed(&frame(6, 1000, 0), 30 * MS);
        assert!(driving(&e, 30 * MS));
        assert_eq!(e.counters().bad_crc, 1);
    }

    #[test]
    fn repeated_sequence_number_is_stalled_and_does_not_refresh_the_timer() {
        let mut e = emu();
        e.feed(&frame(9, 1000, 0), 0);
        e.feed(&frame(9, 1000, 0), 20 * MS);
        assert_eq!(e.output(20 * MS).reason, NeutralReason::SequenceStalled);
        e.feed(&frame(10, 1000, 0), 40 * MS);
        assert!(driving(&e, 40 * MS));
        // Wrap-around is an advance.
        let mut e = emu();
        e.feed(&frame(255, 1, 0), 0);
        e.feed(&frame(0, 1, 0), 20 * MS);
        assert!(driving(&e, 20 * MS));
        assert_eq!(e.counters().frames_ok, 2);
    }

    #[test]
    fn neutral_request_and_estop_flags() {
        let mut e = emu();
        let f = |seq, flags| {
            encode(&JoystickFrame {
                seq,
                speed: 20_000,
                steer: 0,
                flags,
            })
        };
        e.feed(&f(1, FLAG_NEUTRAL_REQUEST), 0);
        let o = e.output(0);
        assert_eq!(
            (o.reason, o.v_speed),
            (NeutralReason::NeutralRequested, 2.5)
        );
        e.feed(&f(2, FLAG_ESTOP), 1);
        assert_eq!(e.output(1).reason, NeutralReason::Estop);
        e.feed(&f(3, 0), 2);
        assert!(driving(&e, 2));
    }

    #[test]
    fn invalid_content_latches() {
        let mut e = emu();
        e.feed(&frame(1, 1, 1), 0);
        e.feed(&frame(2, i16::MIN, 0), 1);
        assert_eq!(e.output(1).reason, NeutralReason::InvalidFrame);
        e.feed(
            &encode(&JoystickFrame {
                seq: 3,
                speed: 0,
                steer: 0,
                flags: 0x40,
            }),
            2,
        );
        assert_eq!(e.output(2).reason, NeutralReason::InvalidFrame);
        e.feed(&frame(3, 1, 1), 3);
        assert!(driving(&e, 3));
        assert_eq!(e.counters().invalid_frames, 2);
    }

    #[test]
    fn garbage_between_frames_is_skipped() {
        let mut e = emu();
        e.feed(&frame(1, 100, 0), 0);
        e.feed(&[0x01, 0x02, 0x03, 0x5A, 0xFF], 5 * MS);
        assert!(driving(&e, 5 * MS));
        let mut split = frame(2, 32_767, 0).to_vec();
        let tail = split.split_off(4);
        e.feed(&split, 10 * MS);
        e.feed(&tail, 11 * MS);
        let o = e.output(11 * MS);
        assert!(!o.neutral && (o.v_speed - 3.7).abs() < 1e-6);
        assert_eq!(e.counters().garbage_bytes, 5);
    }
}
