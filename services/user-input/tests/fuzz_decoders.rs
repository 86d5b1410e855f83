//! Fuzzing the head sensor's decoders (issue 7): the `$HEAD` serial stream, the calibration
//! TOML, the CSV recording, the scenario's `[head]` script and the `[user_input]` config
//! section.
//!
//! Properties: no input panics; a rejection is an error whose message names the origin and
//! the offending text; a valid seed is accepted; whatever is accepted yields valid
//! `input/head` messages. Case count: `FREESPACE_FUZZ_CASES` (default [`DEFAULT_CASES`]);
//! the long run is `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use fuzz_kit::{check_message, config, no_panic, text_input, wrong_type_field};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use service_runtime::config::load_section;
use user_input::csv::{parse_csv, CSV_HEADER};
use user_input::protocol::{parse_line, FrameError, HeadFrame, HeadLineParser, ParseEvent};
use user_input::service::{to_message, UserInputConfig};
use user_input::{HeadCalibration, HeadProcessor, HeadScript};

/// Cases per property in the normal test run.
const DEFAULT_CASES: u32 = 500;

const CALIBRATION: &str = include_str!("../../../config/head-calibration.sample.toml");
/// A `[head]` script with every key (no scenario in config/ has one yet).
const HEAD_TABLE: &str = "
[head]
noise_v = 0.01
seed = 1
tremor_amplitude_deg = 2.0
tremor_frequency_hz = 5.0

[[head.segment]]
start_s = 2.0
duration_s = 3.0
roll_deg = 25.0
pitch_deg = 0.0
ramp_s = 0.3

[[head.segment]]
start_s = 6.0
duration_s = 1.5
roll_deg = -10.0
pitch_deg = 30.0
ramp_s = 0.0

[[head.dropout]]
start_s = 9.0
duration_s = 1.0
";
const SCENARIOS: &[&str] = &[
    HEAD_TABLE,
    concat!(include_str!("../../../config/scenarios/doorway.toml"), "\n[head]\nnoise_v = 0.0\n[[head.segment]]\nstart_s = 0.5\nduration_s = 1.0\nroll_deg = 15.0\n"),
    include_str!("../../../config/scenarios/corridor.toml"),
    include_str!("../../../config/scenarios/doorway.toml"),
    include_str!("../../../config/scenarios/exp4-1.toml"),
    include_str!("../../../config/scenarios/exp4-2.toml"),
    include_str!("../../../config/scenarios/low-bar.toml"),
    include_str!("../../../config/scenarios/step-down.toml"),
];
const CSV: &str = "t_s,voltage_pitch_v,voltage_roll_v\n0.0,2.5,2.5\n# a comment\n0.02, 2.61 ,2.4\n\n0.04,3.1,1.9\n";
const USER_INPUT_CONFIGS: &[&str] = &[
    "[user_input]\nsource = \"sim\"\nrate_hz = 50.0\nstaleness_ms = 100\ndegraded_hold_ms = 500\n",
    "[user_input]\nsource = \"serial\"\nport = \"/dev/ttyACM0\"\nbaud = 115200\nrate_hz = 100.0\n",
    "[user_input]\nsource = \"csv\"\ncsv_path = \"head.csv\"\n[user_input.calibration]\nfilter_time_constant_s = 0.1\nmin_valid_v = 0.1\n[user_input.calibration.pitch]\nrest_v = 2.4\n",
];

/// A valid `$HEAD` stream: a few lines, `\r\n` or bare `\n`, with blank lines between.
const HEAD_STREAM: &str =
    "$HEAD,0,2048,2047*1B\r\n$HEAD,1,0,4095*2d\n\r\n$HEAD,65535,100,3000*26\r\n";

fn head_streams() -> Vec<Vec<u8>> {
    let mut valid = Vec::new();
    for seq in [0u16, 1, 9, 65535] {
        valid.extend_from_slice(
            HeadFrame {
                seq,
                adc: [seq % 4096, 4095 - seq % 4096],
            }
            .encode()
            .as_bytes(),
        );
    }
    vec![
        valid,
        HEAD_STREAM.as_bytes().to_vec(),
        b"$HEAD,7,1,2*XX\r\n".to_vec(),
    ]
}

/// The escaped offending bytes a [`FrameError`] carries; its message must show them.
fn shown_bytes(e: &FrameError) -> &str {
    match e {
        FrameError::Garbage { bytes, .. }
        | FrameError::TooLong { bytes }
        | FrameError::Unterminated { bytes }
        | FrameError::MissingChecksum { bytes }
        | FrameError::BadChecksumDigits { bytes }
        | FrameError::ChecksumMismatch { bytes, .. }
        | FrameError::UnknownSentence { bytes, .. }
        | FrameError::FieldCount { bytes, .. }
        | FrameError::BadNumber { bytes, .. } => bytes,
    }
}

fn check_events(events: &[ParseEvent]) -> Result<(), TestCaseError> {
    for event in events {
        match event {
            ParseEvent::Frame(f) => {
                prop_assert!(f.adc.iter().all(|&a| a <= 4095), "accepted {f:?}");
                prop_assert!(f.voltages_v().iter().all(|v| (0.0..=5.0).contains(v)));
            }
            ParseEvent::Error(e) => check_message(e, &[shown_bytes(e)])?,
        }
    }
    Ok(())
}

/// A calibration the decoder accepted must come back from its own TOML and must turn any
/// reading into a valid `input/head` message.
fn check_accepted_calibration(
    cal: &HeadCalibration,
    readings: &[(u64, [f64; 2])],
) -> Result<(), TestCaseError> {
    let text = cal
        .to_toml()
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let back = HeadCalibration::parse(&text, "round-trip")
        .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
    prop_assert_eq!(&back, cal);
    let quality = UserInputConfig::default().quality();
    let mut processor = HeadProcessor::new(cal, quality);
    for (i, &(stamp_ns, voltage_v)) in readings.iter().enumerate() {
        match processor.push(stamp_ns, voltage_v) {
            Ok(()) => {}
            Err(e) => check_message(&e, &["voltage", "stamped"])?,
        }
        let message = to_message(&processor.output(stamp_ns), i as u64, stamp_ns);
        if let Err(e) = message.validate() {
            return Err(TestCaseError::fail(format!(
                "calibration {cal:?} with readings {voltage_v:?} gave an invalid message: {e}"
            )));
        }
    }
    Ok(())
}

fn voltage() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 0.0f64..5.0,
        1 => any::<f64>(),
        1 => proptest::sample::select(vec![f64::NAN, f64::INFINITY, -1.0, 0.05, 4.95, 2.5]),
    ]
}

fn readings() -> impl Strategy<Value = Vec<(u64, [f64; 2])>> {
    proptest::collection::vec((0u64..50_000_000, voltage(), voltage()), 1..20).prop_map(|steps| {
        let mut t = 1_000_000_000u64;
        steps
            .into_iter()
            .map(|(dt, a, b)| {
                t += dt;
                (t, [a, b])
            })
            .collect()
    })
}

/// Loads `[user_input]` the way the service does, from a file.
fn parse_config(text: &str) -> Result<UserInputConfig, String> {
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let path = dir.path().join("fuzz.toml");
    std::fs::write(&path, text).map_err(|e| e.to_string())?;
    load_section::<UserInputConfig>(&path, "user_input").map_err(|e| e.to_string())
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    /// The serial stream: garbage and mutated lines, split into chunks anywhere.
    #[test]
    fn fuzz_head_serial_stream(
        bytes in fuzz_kit::bytes_input(head_streams()),
        cuts in proptest::collection::vec(any::<usize>(), 0..6),
    ) {
        let whole = no_panic("HeadLineParser", || HeadLineParser::new().parse(&bytes))?;
        check_events(&whole)?;
        // the same events however the bytes are split
        let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
        cuts.sort_unstable();
        let mut parser = HeadLineParser::new();
        let mut chunked = Vec::new();
        let mut start = 0;
        for cut in cuts.into_iter().chain([bytes.len()]) {
            parser.feed(&bytes[start..cut], &mut chunked);
            start = cut;
        }
        prop_assert_eq!(whole, chunked);
        if let Err(e) = no_panic("parse_line", || parse_line(&bytes))? {
            check_message(&e, &[shown_bytes(&e)])?;
        }
    }

    /// Every frame comes back from its line, alone or inside garbage.
    #[test]
    fn fuzz_head_frames_round_trip(seq in any::<u16>(), pitch in 0u16..=4095, roll in 0u16..=4095, junk in "[^$]{0,80}") {
        let frame = HeadFrame { seq, adc: [pitch, roll] };
        let line = frame.encode();
        prop_assert_eq!(parse_line(line.trim_end_matches('\n').as_bytes()), Ok(frame));
        let stream = format!("{junk}{line}");
        let events = HeadLineParser::new().parse(stream.as_bytes());
        prop_assert_eq!(events.last(), Some(&ParseEvent::Frame(frame)), "{:?}", stream);
    }

    #[test]
    fn fuzz_head_calibration_toml(text in text_input(&[CALIBRATION]), readings in readings()) {
        match no_panic("HeadCalibration::parse", || HeadCalibration::parse(&text, "fuzz-calibration.toml"))? {
            Ok(cal) => check_accepted_calibration(&cal, &readings)?,
            Err(e) => check_message(&e, &["fuzz-calibration.toml"])?,
        }
    }

    #[test]
    fn fuzz_head_calibration_wrong_types((text, key, value) in wrong_type_field(&[CALIBRATION])) {
        let e = no_panic("HeadCalibration::parse", || HeadCalibration::parse(&text, "fuzz-calibration.toml"))?
            .expect_err("a number field holding another type was accepted");
        check_message(&e, &[&key])?;
        check_message(&e, &[value])?;
    }

    #[test]
    fn fuzz_head_csv(text in text_input(&[CSV, "t_s,voltage_pitch_v,voltage_roll_v\n1e300,nan,0\n"])) {
        match no_panic("parse_csv", || parse_csv(&text, "fuzz.csv"))? {
            Ok(rows) => {
                prop_assert!(!rows.is_empty());
                for pair in rows.windows(2) {
                    prop_assert!(pair[0].t_s < pair[1].t_s);
                }
                for r in &rows {
                    prop_assert!(r.t_s >= 0.0 && r.t_s.is_finite());
                    prop_assert!(r.voltage_v.iter().all(|v| v.is_finite()));
                }
            }
            Err(e) => check_message(&e, &["fuzz.csv"])?,
        }
    }

    /// Rows written out as CSV come back exactly.
    #[test]
    fn fuzz_head_csv_round_trip(steps in proptest::collection::vec((1e-6f64..10.0, -1e3f64..1e3, -1e3f64..1e3), 1..30)) {
        let mut t = 0.0;
        let mut text = format!("{CSV_HEADER}\n");
        let mut expected = Vec::new();
        for (dt, a, b) in steps {
            text.push_str(&format!("{t},{a},{b}\n"));
            expected.push((t, [a, b]));
            t += dt;
        }
        let rows = parse_csv(&text, "fuzz.csv").map_err(|e| TestCaseError::fail(e.to_string()))?;
        let got: Vec<(f64, [f64; 2])> = rows.iter().map(|r| (r.t_s, r.voltage_v)).collect();
        prop_assert_eq!(got, expected);
    }

    #[test]
    fn fuzz_head_script(text in text_input(SCENARIOS), t_s in prop_oneof![0.0f64..120.0, any::<f64>()]) {
        match no_panic("HeadScript::from_scenario_text", || HeadScript::from_scenario_text(&text, "fuzz-scenario.toml"))? {
            Ok(Some(script)) => {
                let (angles, tremor) = no_panic("HeadScript at t", || (script.angles_rad(t_s), script.tremor_rad(t_s)))?;
                no_panic("in_dropout", || script.in_dropout(t_s))?;
                if t_s.is_finite() {
                    prop_assert!(angles.iter().chain(&tremor).all(|a| a.is_finite()), "{angles:?} {tremor:?} at {t_s}");
                }
            }
            Ok(None) => {}
            Err(e) => check_message(&e, &["fuzz-scenario.toml"])?,
        }
    }

    #[test]
    fn fuzz_head_script_wrong_types((text, key, value) in wrong_type_field(&[HEAD_TABLE])) {
        let e = no_panic("HeadScript::from_scenario_text", || HeadScript::from_scenario_text(&text, "fuzz-scenario.toml"))?
            .expect_err("a number field holding another type was accepted");
        check_message(&e, &[&key])?;
        check_message(&e, &[value])?;
    }

    #[test]
    fn fuzz_user_input_config(text in text_input(USER_INPUT_CONFIGS)) {
        if let Err(e) = no_panic("[user_input]", || parse_config(&text))? {
            check_message(&e, &["fuzz.toml"])?;
        }
    }

    #[test]
    fn fuzz_user_input_config_wrong_types((text, key, value) in wrong_type_field(USER_INPUT_CONFIGS)) {
        let e = no_panic("[user_input]", || parse_config(&text))?
            .expect_err("a number field holding another type was accepted");
        check_message(&e, &[&key])?;
        check_message(&e, &[value])?;
    }
}

#[test]
fn valid_seeds_are_accepted() {
    for (i, s) in SCENARIOS.iter().enumerate() {
        let script = HeadScript::from_scenario_text(s, "seed")
            .unwrap_or_else(|e| panic!("scenario {i}: {e}"));
        assert_eq!(script.is_some(), i < 2, "scenario {i}");
    }
    HeadCalibration::parse(CALIBRATION, "seed").unwrap();
    assert_eq!(parse_csv(CSV, "seed").unwrap().len(), 3);
    for c in USER_INPUT_CONFIGS {
        parse_config(c).unwrap();
    }
    let events = HeadLineParser::new().parse(HEAD_STREAM.as_bytes());
    assert_eq!(events.len(), 3, "{events:?}");
    assert!(
        events.iter().all(|e| matches!(e, ParseEvent::Frame(_))),
        "{events:?}"
    );
}
