//! The wire contract between the computer and the serial joystick emulator.
//!
//! A small microcontroller with two DAC outputs sits between the computer and the chair's
//! joystick port. The computer (the actuator's [`SerialJoystickDriver`]) sends frames; the
//! microcontroller turns them into two analog voltages. This module is the one definition of
//! that wire format; firmware authors implement the far end from this text.
//!
//! # Frame
//!
//! Ten bytes, multi-byte fields little-endian:
//!
//! | offset | size | field | meaning |
//! |---|---|---|---|
//! | 0 | 1 | sync 0 | always `0xA5` |
//! | 1 | 1 | sync 1 | always `0x5A` |
//! | 2 | 1 | `seq` | sequence number, advances by one per frame, wraps 255 -> 0 |
//! | 3 | 2 | `speed` | i16, forward deflection; `+32767` full forward, `-32767` full reverse |
//! | 5 | 2 | `steer` | i16, lateral deflection, **left positive**; `+-32767` full deflection |
//! | 7 | 1 | `flags` | bit 0 `NEUTRAL_REQUEST`, bit 1 `ESTOP`, bits 2..7 reserved (zero) |
//! | 8 | 2 | `crc` | CRC-16/CCITT-FALSE (poly `0x1021`, init `0xFFFF`, no reflection, no final xor; catalogued as CRC-16/IBM-3740) over bytes 2..=7 (`seq` through `flags`) |
//!
//! `-32768` is not a valid value of `speed` or `steer` (the scale is symmetric).
//!
//! # What the far end must do (the safety contract)
//!
//! The computer sends a frame every 20 ms (50 Hz). The microcontroller:
//!
//! 1. outputs **neutral** (both channels at the neutral voltage, 2.5 V by default) from power-up
//!    until the first valid frame arrives. (A DAC that resets to 0 V is full deflection against
//!    a 2.5 V neutral; the outputs must be held at neutral in hardware until then.)
//! 2. returns to neutral when no valid frame has arrived for more than
//!    [`LINK_TIMEOUT_NS`] (100 ms: five missed frames). This is the heartbeat that stops the
//!    chair when the computer, the actuator process or the cable dies.
//! 3. returns to neutral on a frame whose CRC fails, and stays neutral until the next valid
//!    frame whose sequence number differs from the last accepted one.
//! 4. returns to neutral when a frame's sequence number equals that of the last accepted frame
//!    (a frozen sender), and stays neutral until a valid frame with a new sequence number.
//! 5. outputs neutral while the last accepted frame has `NEUTRAL_REQUEST` or `ESTOP` set (the
//!    actuator sends `NEUTRAL_REQUEST` when it shuts down). A frame with reserved flag bits set,
//!    or with `-32768` in a value, is rejected like a frame with a bad CRC.
//! 6. discards bytes that are not part of a frame (it hunts for `0xA5 0x5A`). After a rejected
//!    frame it resumes the hunt at the byte after the rejected frame's first sync byte, so a
//!    good frame that overlaps a false sync is still found. Discarded bytes alone do not cause
//!    neutral; the timeout of rule 2 still applies.
//!
//! Outside neutral the output voltage of each channel is
//! `neutral_v + span_v * value / 32767` (see [`command_to_voltages`]); with the defaults,
//! 2.5 V +- 1.2 V, inside the 1.1 V to 3.9 V full scale of common controllers.
//!
//! [`SerialJoystickDriver`]: crate::drivers::serial::SerialJoystickDriver
//! [`command_to_voltages`]: crate::drivers::serial::command_to_voltages

use crc::{Crc, CRC_16_IBM_3740};

/// The two sync bytes that start every frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Length of an encoded frame, bytes.
pub const FRAME_LEN: usize = 10;
/// Flag bit 0: the computer asks for neutral (sent on shutdown).
pub const FLAG_NEUTRAL_REQUEST: u8 = 0x01;
/// Flag bit 1: emergency stop request.
pub const FLAG_ESTOP: u8 = 0x02;
/// Every flag bit that has a meaning; the others must be zero.
pub const KNOWN_FLAGS: u8 = FLAG_NEUTRAL_REQUEST | FLAG_ESTOP;
/// The value of full deflection.
pub const FULL_SCALE: i16 = 32767;
/// Period at which the computer sends frames (50 Hz).
pub const FRAME_PERIOD_NS: u64 = 20_000_000;
/// The far end goes neutral when no valid frame arrived for longer than this.
pub const LINK_TIMEOUT_NS: u64 = 100_000_000;

/// CRC-16/CCITT-FALSE (CRC-16/IBM-3740 in the catalogue).
const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// The CRC of a frame's protected bytes (`seq` through `flags`).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// One decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JoystickFrame {
    /// sequence number (wraps)
    pub seq: u8,
    /// forward deflection, `-32767..=32767`
    pub speed: i16,
    /// lateral deflection, left positive, `-32767..=32767`
    pub steer: i16,
    /// [`FLAG_NEUTRAL_REQUEST`], [`FLAG_ESTOP`]
    pub flags: u8,
}

impl JoystickFrame {
    /// Whether the frame asks for neutral.
    pub fn neutral_request(&self) -> bool {
        self.flags & FLAG_NEUTRAL_REQUEST != 0
    }

    /// Whether the frame asks for an emergency stop.
    pub fn estop(&self) -> bool {
        self.flags & FLAG_ESTOP != 0
    }
}

/// Encodes a frame for the wire.
pub fn encode(frame: &JoystickFrame) -> [u8; FRAME_LEN] {
    let mut out = [0u8; FRAME_LEN];
    out[0] = SYNC[0];
    out[1] = SYNC[1];
    out[2] = frame.seq;
    out[3..5].copy_from_slice(&frame.speed.to_le_bytes());
    out[5..7].copy_from_slice(&frame.steer.to_le_bytes());
    out[7] = frame.flags;
    let crc = crc16(&out[2..8]);
    out[8..10].copy_from_slice(&crc.to_le_bytes());
    out
}

/// What the decoder reports besides good frames. Every variant carries the offending value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// The frame's CRC does not match its contents.
    #[error("bad CRC: computed {expected:#06x}, frame carries {found:#06x}")]
    BadCrc {
        /// CRC computed over the received bytes
        expected: u16,
        /// CRC carried by the frame
        found: u16,
    },
    /// Reserved flag bits are set (the CRC was good).
    #[error("unknown flag bits in {flags:#04x}")]
    UnknownFlags {
        /// the flags byte
        flags: u8,
    },
    /// A deflection value is `-32768`, outside the symmetric scale (the CRC was good).
    #[error("{field} = {value} is outside -32767..=32767")]
    OutOfRange {
        /// `speed` or `steer`
        field: &'static str,
        /// the value
        value: i16,
    },
    /// Bytes outside any frame were discarded while hunting for the sync bytes.
    #[error("{skipped} bytes outside a frame discarded")]
    Garbage {
        /// how many bytes
        skipped: usize,
    },
}

/// Parses a complete candidate frame that starts with the sync bytes.
fn parse(raw: &[u8; FRAME_LEN]) -> Result<JoystickFrame, ProtocolError> {
    let expected = crc16(&raw[2..8]);
    let found = u16::from_le_bytes([raw[8], raw[9]]);
    if expected != found {
        return Err(ProtocolError::BadCrc { expected, found });
    }
    let frame = JoystickFrame {
        seq: raw[2],
        speed: i16::from_le_bytes([raw[3], raw[4]]),
        steer: i16::from_le_bytes([raw[5], raw[6]]),
        flags: raw[7],
    };
    if frame.flags & !KNOWN_FLAGS != 0 {
        return Err(ProtocolError::UnknownFlags { flags: frame.flags });
    }
    for (field, value) in [("speed", frame.speed), ("steer", frame.steer)] {
        if value == i16::MIN {
            return Err(ProtocolError::OutOfRange { field, value });
        }
    }
    Ok(frame)
}

/// A streaming decoder: feed it bytes in chunks of any size (garbage, partial frames, several
/// frames at once) and it yields frames and errors. It never panics and holds at most one
/// frame's worth of bytes.
///
/// Resynchronisation: bytes are discarded until `0xA5 0x5A`; a rejected frame drops only its
/// first byte, and the hunt resumes right after it (rule 6 of the module docs).
#[derive(Debug, Clone, Default)]
pub struct FrameDecoder {
    window: [u8; FRAME_LEN],
    len: usize,
    skipped: usize,
}

impl FrameDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes held for an incomplete frame.
    pub fn buffered(&self) -> usize {
        self.len
    }

    /// Drops the first `n` bytes of the window.
    fn shift(&mut self, n: usize) {
        let n = n.min(self.len);
        self.window.copy_within(n..self.len, 0);
        self.len -= n;
    }

    /// Discards bytes until the window starts with a (possibly partial) sync.
    fn hunt(&mut self) {
        while self.len > 0 {
            let first_ok = self.window[0] == SYNC[0];
            let second_ok = self.len < 2 || self.window[1] == SYNC[1];
            if first_ok && second_ok {
                return;
            }
            self.shift(1);
            self.skipped = self.skipped.saturating_add(1);
        }
    }

    /// Pushes one byte. Returns at most one item: a frame, a rejected frame, or (when both
    /// sync bytes follow discarded bytes) a [`ProtocolError::Garbage`] report.
    pub fn push(&mut self, byte: u8) -> Option<Result<JoystickFrame, ProtocolError>> {
        // The window never holds a complete frame between calls, so there is room.
        if self.len < FRAME_LEN {
            self.window[self.len] = byte;
            self.len += 1;
        }
        self.hunt();
        if self.len == FRAME_LEN {
            let result = parse(&self.window);
            match result {
                Ok(_) => self.len = 0,
                Err(_) => {
                    self.shift(1);
                    self.hunt();
                }
            }
            return Some(result);
        }
        if self.skipped > 0 && self.len >= SYNC.len() {
            let skipped = std::mem::take(&mut self.skipped);
            return Some(Err(ProtocolError::Garbage { skipped }));
        }
        None
    }

    /// Decodes a chunk. The iterator is lazy: bytes it has not reached when it is dropped are
    /// not decoded, so drain it.
    pub fn decode<'a>(
        &'a mut self,
        bytes: &'a [u8],
    ) -> impl Iterator<Item = Result<JoystickFrame, ProtocolError>> + 'a {
        bytes.iter().filter_map(move |&b| self.push(b))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// Deterministic xorshift64* so the randomized tests repeat exactly.
    struct XorShift(u64);
    impl XorShift {
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        fn byte(&mut self) -> u8 {
            (self.next_u64() >> 56) as u8
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next_u64() % n
        }
    }

    fn frame(seq: u8, speed: i16, steer: i16) -> JoystickFrame {
        JoystickFrame {
            seq,
            speed,
            steer,
            flags: 0,
        }
    }

    fn decode_all(
        dec: &mut FrameDecoder,
        bytes: &[u8],
    ) -> Vec<Result<JoystickFrame, ProtocolError>> {
        dec.decode(bytes).collect()
    }

    #[test]
    fn crc_is_ccitt_false() {
        // The catalogue check value of CRC-16/CCITT-FALSE.
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn layout_is_little_endian() {
        let raw = encode(&JoystickFrame {
            seq: 7,
            speed: 0x1234,
            steer: -2,
            flags: FLAG_NEUTRAL_REQUEST,
        });
        assert_eq!(&raw[..8], &[0xA5, 0x5A, 7, 0x34, 0x12, 0xFE, 0xFF, 0x01]);
        let crc = crc16(&raw[2..8]);
        assert_eq!(raw[8..10], crc.to_le_bytes());
    }

    #[test]
    fn round_trip() {
        let f = JoystickFrame {
            seq: 255,
            speed: -32767,
            steer: 32767,
            flags: FLAG_ESTOP,
        };
        let mut dec = FrameDecoder::new();
        assert_eq!(decode_all(&mut dec, &encode(&f)), vec![Ok(f)]);
        assert!(f.estop() && !f.neutral_request());
        assert_eq!(dec.buffered(), 0);
    }

    #[test]
    fn split_frames_in_every_position() {
        let a = frame(1, 100, -100);
        let b = frame(2, -5, 9);
        let mut stream = encode(&a).to_vec();
        stream.extend_from_slice(&encode(&b));
        for cut in 0..=stream.len() {
            let mut dec = FrameDecoder::new();
            let mut items = decode_all(&mut dec, &stream[..cut]);
            items.extend(decode_all(&mut dec, &stream[cut..]));
            assert_eq!(items, vec![Ok(a), Ok(b)], "cut at {cut}");
        }
        // One byte at a time.
        let mut dec = FrameDecoder::new();
        let items: Vec<_> = stream.iter().filter_map(|&b| dec.push(b)).collect();
        assert_eq!(items, vec![Ok(a), Ok(b)]);
    }

    #[test]
    fn bad_crc_reports_both_values_and_resyncs() {
        let good = frame(3, 10, 20);
        let mut bad = encode(&frame(2, 1, 1));
        bad[4] ^= 0x40;
        let expected = crc16(&bad[2..8]);
        let found = u16::from_le_bytes([bad[8], bad[9]]);
        let mut stream = bad.to_vec();
        stream.extend_from_slice(&encode(&good));
        let mut dec = FrameDecoder::new();
        let items = decode_all(&mut dec, &stream);
        assert_eq!(
            items.first(),
            Some(&Err(ProtocolError::BadCrc { expected, found }))
        );
        assert_eq!(items.last(), Some(&Ok(good)));
        // What lies between is only the discarded rest of the bad frame.
        for item in &items[1..items.len() - 1] {
            assert!(
                matches!(item, Err(ProtocolError::Garbage { .. })),
                "{item:?}"
            );
        }
    }

    #[test]
    fn unknown_flags_and_min_value_are_rejected() {
        let mut dec = FrameDecoder::new();
        let f = JoystickFrame {
            flags: 0x80 | FLAG_ESTOP,
            ..frame(1, 0, 0)
        };
        assert_eq!(
            decode_all(&mut dec, &encode(&f)).first(),
            Some(&Err(ProtocolError::UnknownFlags { flags: 0x82 }))
        );
        let mut dec = FrameDecoder::new();
        assert_eq!(
            decode_all(&mut dec, &encode(&frame(1, i16::MIN, 0))).first(),
            Some(&Err(ProtocolError::OutOfRange {
                field: "speed",
                value: i16::MIN
            }))
        );
        let mut dec = FrameDecoder::new();
        assert_eq!(
            decode_all(&mut dec, &encode(&frame(1, 0, i16::MIN))).first(),
            Some(&Err(ProtocolError::OutOfRange {
                field: "steer",
                value: i16::MIN
            }))
        );
    }

    #[test]
    fn garbage_before_a_frame_is_counted_once() {
        let f = frame(9, 1, 2);
        let mut stream = vec![0x00, 0x11, 0xA5, 0x22, 0x5A, 0x33];
        stream.extend_from_slice(&encode(&f));
        let mut dec = FrameDecoder::new();
        assert_eq!(
            decode_all(&mut dec, &stream),
            vec![Err(ProtocolError::Garbage { skipped: 6 }), Ok(f)]
        );
    }

    #[test]
    fn doubled_sync_byte_is_not_lost() {
        // A stray 0xA5 right before a frame must not eat the frame's own sync.
        let f = frame(4, -1, 1);
        let mut stream = vec![0xA5];
        stream.extend_from_slice(&encode(&f));
        let mut dec = FrameDecoder::new();
        assert_eq!(
            decode_all(&mut dec, &stream),
            vec![Err(ProtocolError::Garbage { skipped: 1 }), Ok(f)]
        );
    }

    #[test]
    fn frame_overlapping_a_false_sync_is_found() {
        // A false sync followed by the first bytes of a good frame: the false candidate
        // fails its CRC and the decoder hunts again inside it.
        let f = frame(5, 300, -300);
        let mut stream = vec![0xA5, 0x5A, 0x01];
        stream.extend_from_slice(&encode(&f));
        let mut dec = FrameDecoder::new();
        let items = decode_all(&mut dec, &stream);
        assert!(matches!(
            items.first(),
            Some(Err(ProtocolError::BadCrc { .. }))
        ));
        assert_eq!(items.last(), Some(&Ok(f)));
    }

    #[test]
    fn random_garbage_never_panics_and_good_frames_survive() {
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
        let mut dec = FrameDecoder::new();
        let mut sent = Vec::new();
        let mut stream = Vec::new();
        for seq in 0..2_000u32 {
            // Garbage without the first sync byte, so it cannot start a false frame.
            for _ in 0..rng.below(12) {
                let b = rng.byte();
                stream.push(if b == SYNC[0] { 0 } else { b });
            }
            let f = frame(seq as u8, (rng.below(65_535) as i32 - 32_767) as i16, 0);
            sent.push(f);
            stream.extend_from_slice(&encode(&f));
        }
        let mut got = Vec::new();
        let mut pos = 0;
        while pos < stream.len() {
            let n = (rng.below(23) as usize + 1).min(stream.len() - pos);
            got.extend(dec.decode(&stream[pos..pos + n]).filter_map(Result::ok));
            pos += n;
        }
        assert_eq!(got, sent);

        // Pure random bytes (with sync bytes): no panic, and everything accepted is valid.
        let mut dec = FrameDecoder::new();
        for _ in 0..200_000 {
            let b = if rng.below(8) == 0 {
                SYNC[(rng.below(2)) as usize]
            } else {
                rng.byte()
            };
            if let Some(Ok(f)) = dec.push(b) {
                assert_eq!(f.flags & !KNOWN_FLAGS, 0);
                assert_ne!(f.speed, i16::MIN);
            }
            assert!(dec.buffered() < FRAME_LEN);
        }
    }
}
