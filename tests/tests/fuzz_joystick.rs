//! Fuzzing the serial link to the joystick emulator (issue 7): the actuator's frame decoder
//! (`actuation::joystick_protocol`), the path from a drive command to the wire, and the
//! reference far end (`freespace_tests::joystick_emulator`).
//!
//! Properties: no byte stream panics; the decoder holds less than one frame between bytes,
//! yields the same items however the stream is split, accepts only frames inside the
//! contract and names the offending value when it rejects; every frame sent comes back out
//! of garbage; a corrupted frame makes the emulator go neutral; the emulator never drives
//! outside its voltage span. Case count: `FREESPACE_FUZZ_CASES` (default
//! [`DEFAULT_CASES`]); the long run is `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use actuation::drivers::{velocity_to_command, SerialDriverConfig};
use actuation::joystick_protocol::{
    encode, FrameDecoder, JoystickFrame, ProtocolError, FRAME_LEN, FULL_SCALE, KNOWN_FLAGS, SYNC,
};
use freespace_tests::joystick_emulator::{EmulatorConfig, JoystickEmulator, NeutralReason};
use fuzz_kit::{bytes_input, check_message, config, no_panic};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Cases per property in the normal test run.
const DEFAULT_CASES: u32 = 500;

fn frame() -> impl Strategy<Value = JoystickFrame> {
    (
        any::<u8>(),
        -FULL_SCALE..=FULL_SCALE,
        -FULL_SCALE..=FULL_SCALE,
        0..=KNOWN_FLAGS,
    )
        .prop_map(|(seq, speed, steer, flags)| JoystickFrame {
            seq,
            speed,
            steer,
            flags,
        })
}

/// Valid streams to mutate: frames back to back, and frames with garbage and false syncs.
fn streams() -> Vec<Vec<u8>> {
    let frames: Vec<u8> = (0u8..6)
        .flat_map(|i| {
            encode(&JoystickFrame {
                seq: i,
                speed: i16::from(i) * 5000 - 12000,
                steer: -i16::from(i) * 3000,
                flags: if i == 5 { KNOWN_FLAGS } else { 0 },
            })
        })
        .collect();
    let mut noisy = vec![0x00, 0xA5, 0x13, SYNC[0], SYNC[1], 0x01];
    noisy.extend_from_slice(&frames[..FRAME_LEN * 2]);
    noisy.extend_from_slice(&[SYNC[0], SYNC[0], SYNC[1]]);
    noisy.extend_from_slice(&frames[FRAME_LEN * 2..]);
    vec![frames, noisy]
}

/// The value an error's message must show.
fn shown(e: &ProtocolError) -> String {
    match e {
        ProtocolError::BadCrc { found, .. } => format!("{found:#06x}"),
        ProtocolError::UnknownFlags { flags } => format!("{flags:#04x}"),
        ProtocolError::OutOfRange { field, value } => format!("{field} = {value}"),
        ProtocolError::Garbage { skipped } => skipped.to_string(),
    }
}

/// Decodes byte by byte, checking the invariants after every byte.
fn decode_checked(
    decoder: &mut FrameDecoder,
    bytes: &[u8],
) -> Result<Vec<Result<JoystickFrame, ProtocolError>>, TestCaseError> {
    let mut out = Vec::new();
    for &b in bytes {
        let item = no_panic("FrameDecoder::push", || decoder.push(b))?;
        prop_assert!(
            decoder.buffered() < FRAME_LEN,
            "holds {} bytes",
            decoder.buffered()
        );
        match item {
            Some(Ok(f)) => {
                prop_assert_eq!(f.flags & !KNOWN_FLAGS, 0, "accepted flags {:#04x}", f.flags);
                prop_assert!(f.speed != i16::MIN && f.steer != i16::MIN, "accepted {f:?}");
                out.push(Ok(f));
            }
            Some(Err(e)) => {
                check_message(&e, &[&shown(&e)])?;
                out.push(Err(e));
            }
            None => {}
        }
    }
    Ok(out)
}

fn emulator_in_span(emulator: &JoystickEmulator, now_ns: u64) -> Result<(), TestCaseError> {
    let scale = EmulatorConfig::default().scale;
    let out = no_panic("JoystickEmulator::output", || emulator.output(now_ns))?;
    for v in [out.v_speed, out.v_steer] {
        prop_assert!(
            v.is_finite() && (v - scale.neutral_v).abs() <= scale.span_v + 1e-4,
            "output {v} V outside {} +- {} V",
            scale.neutral_v,
            scale.span_v
        );
    }
    if out.neutral {
        prop_assert!(out.reason != NeutralReason::None);
        prop_assert_eq!(
            (out.v_speed, out.v_steer),
            (scale.neutral_v, scale.neutral_v)
        );
    } else {
        let last = emulator
            .last_frame()
            .expect("driving without an accepted frame");
        prop_assert!(
            !last.estop() && !last.neutral_request(),
            "driving on {last:?}"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    /// Arbitrary and mutated streams, split anywhere.
    #[test]
    fn fuzz_joystick_decoder(bytes in bytes_input(streams()), cut in any::<usize>()) {
        let whole = decode_checked(&mut FrameDecoder::new(), &bytes)?;
        let cut = cut % (bytes.len() + 1);
        let mut decoder = FrameDecoder::new();
        let mut split: Vec<_> = decoder.decode(&bytes[..cut]).collect();
        split.extend(decoder.decode(&bytes[cut..]));
        prop_assert_eq!(whole, split);
    }

    /// Every frame sent comes back, in order, whatever garbage (without a first sync byte)
    /// lies between frames.
    #[test]
    fn fuzz_joystick_frames_survive_garbage(
        items in proptest::collection::vec(
            (frame(), proptest::collection::vec(any::<u8>().prop_map(|b| if b == SYNC[0] { 0 } else { b }), 0..12)),
            1..12,
        ),
    ) {
        let mut bytes = Vec::new();
        for (f, junk) in &items {
            bytes.extend_from_slice(junk);
            bytes.extend_from_slice(&encode(f));
        }
        let decoded: Vec<JoystickFrame> = decode_checked(&mut FrameDecoder::new(), &bytes)?
            .into_iter()
            .filter_map(Result::ok)
            .collect();
        let sent: Vec<JoystickFrame> = items.iter().map(|(f, _)| *f).collect();
        prop_assert_eq!(decoded, sent);
    }

    /// From a drive command to the wire and through the far end: any speed and yaw rate,
    /// NaN and infinities included, give a valid frame whose voltages stay in the span.
    #[test]
    fn fuzz_drive_command_to_emulator(
        commands in proptest::collection::vec((any::<f32>(), any::<f32>()), 1..10),
    ) {
        let cfg = SerialDriverConfig::default();
        let mut emulator = JoystickEmulator::new(EmulatorConfig::default());
        let mut now_ns = 1_000_000_000u64;
        for (seq, (speed_mps, yaw_rate_radps)) in commands.into_iter().enumerate() {
            let (speed, steer) = no_panic("velocity_to_command", || velocity_to_command(speed_mps, yaw_rate_radps, &cfg))?;
            prop_assert!(speed != i16::MIN && steer != i16::MIN);
            if !(speed_mps.is_finite() && yaw_rate_radps.is_finite()) {
                prop_assert_eq!((speed, steer), (0, 0), "non-finite input not neutral");
            }
            let f = JoystickFrame { seq: seq as u8, speed, steer, flags: 0 };
            emulator.feed(&encode(&f), now_ns);
            prop_assert_eq!(emulator.last_frame(), Some(f));
            let out = emulator.output(now_ns);
            prop_assert!(!out.neutral, "{out:?}");
            emulator_in_span(&emulator, now_ns)?;
            now_ns += 20_000_000;
        }
    }

    /// The far end fed garbage at arbitrary times never drives outside its span, and drives
    /// only on an accepted frame without a stop flag.
    #[test]
    fn fuzz_joystick_emulator(
        chunks in proptest::collection::vec((bytes_input(streams()), 0u64..200_000_000), 1..6),
    ) {
        let mut emulator = JoystickEmulator::new(EmulatorConfig::default());
        let mut now_ns = 0u64;
        for (bytes, dt) in &chunks {
            now_ns += dt;
            no_panic("JoystickEmulator::feed", || emulator.feed(bytes, now_ns))?;
            emulator_in_span(&emulator, now_ns)?;
        }
    }

    /// One flipped bit in the protected bytes of the newest frame makes the far end go
    /// neutral at once.
    #[test]
    fn fuzz_corrupted_frame_goes_neutral(
        frames in proptest::collection::vec(frame(), 1..6),
        at in 2usize..FRAME_LEN,
        bit in 0u8..8,
    ) {
        let mut emulator = JoystickEmulator::new(EmulatorConfig::default());
        let mut last = encode(&frames[frames.len() - 1]);
        // a false sync inside the rest of the frame could start a frame of its own
        prop_assume!(!last[1..].contains(&SYNC[0]));
        for (i, f) in frames[..frames.len() - 1].iter().enumerate() {
            emulator.feed(&encode(f), i as u64 * 20_000_000);
        }
        last[at] ^= 1 << bit;
        let now_ns = frames.len() as u64 * 20_000_000;
        emulator.feed(&last, now_ns);
        let out = emulator.output(now_ns);
        prop_assert!(out.neutral, "drives after a corrupted frame: {out:?}");
        emulator_in_span(&emulator, now_ns)?;
    }
}
