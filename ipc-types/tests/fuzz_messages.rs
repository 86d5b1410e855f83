//! Fuzzing every message validator (issue 7).
//!
//! Two kinds of input per message:
//!
//! - raw bytes reinterpreted as the `#[repr(C)]` struct, as a subscriber would see garbage
//!   in shared memory (once as they come, once with a valid header so the checks behind it
//!   are reached). The validator must not panic, an accepted message must hold no NaN or
//!   out-of-range value, and a rejection must name its field.
//! - a valid message with one field set to an arbitrary value (NaN, infinities, the range
//!   ends and the values just past them, any bit pattern). The oracle is the field's
//!   documented range: accepted exactly when the value is inside it, and a rejection names
//!   the field and the value.
//!
//! Case count: `FREESPACE_FUZZ_CASES` (default [`DEFAULT_CASES`] per property); the long
//! run is `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::ops::RangeInclusive;

use fuzz_kit::{check_message, config, no_panic};
use ipc_types::*;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Cases per property in the normal test run.
const DEFAULT_CASES: u32 = 500;

/// The message rebuilt from raw bytes.
fn from_bytes<T: Copy>(bytes: &[u8]) -> T {
    assert_eq!(bytes.len(), size_of::<T>());
    // SAFETY: used only with the message types of ipc-types, whose fields are all integers,
    // floats and byte arrays, for which every bit pattern is a valid value; the length is
    // checked above and `read_unaligned` copes with any alignment.
    unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
}

/// Bytes of a `T`: expanded from a seed with xorshift, so an 11 kB message costs one draw.
fn raw_bytes<T>(seed: u64) -> Vec<u8> {
    let mut state = seed | 1;
    (0..size_of::<T>())
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 24) as u8
        })
        .collect()
}

fn valid_header() -> Header {
    Header::new(3, 2_000, 1_000)
}

fn geometry() -> StereoGeometry {
    StereoGeometry {
        fx_px: 400.0,
        fy_px: 400.0,
        cx_px: 320.0,
        cy_px: 240.0,
        baseline_m: 0.12,
        reserved: 0,
    }
}

fn frame_header() -> StereoFrameHeader {
    StereoFrameHeader {
        header: Header::new(0, 1_000, 1_000),
        width_px: 640,
        height_px: 480,
        pixel_format: PIXEL_FORMAT_RGB8,
        rectified: 1,
        geometry: geometry(),
        has_pose: 1,
        pose_in_world: [1.0, 2.0, 0.5],
    }
}

fn disparity_header() -> DisparityFrameHeader {
    DisparityFrameHeader {
        header: valid_header(),
        width_px: 640,
        height_px: 480,
        encoding: DISPARITY_ENCODING_U16_Q4,
        min_disparity_px: 0,
        num_disparities: 64,
        block_px: 9,
        geometry: geometry(),
    }
}

fn distance_map() -> DistanceMap {
    let mut m = DistanceMap {
        header: valid_header(),
        polar_start_rad: -1.1,
        polar_bin_rad: 0.0087,
        freespace_count: 1,
        ..DistanceMap::default()
    };
    m.freespaces[0] = Freespace {
        width_m: 1.0,
        height_m: 2.0,
        centre_x_m: 3.0,
        centre_y_m: 0.1,
        heading_rad: 0.05,
        distance_m: 3.0,
        width_sigma_m: 0.1,
        height_sigma_m: 0.1,
    };
    m.grid[17] = cell::OBSTACLE;
    m
}

fn head_command() -> HeadCommand {
    HeadCommand {
        header: valid_header(),
        raw_voltage_v: [2.5, 2.4],
        angle_rad: [0.1, -0.1],
        window: HeadWindow::Command as u32,
        quality: HeadQuality::Good as u32,
        forward_cmd: 0.5,
        turn_cmd: -0.2,
    }
}

fn drive_command() -> DriveCommand {
    DriveCommand {
        header: valid_header(),
        mode: DriveMode::Auto as u32,
        speed_mps: 0.5,
        yaw_rate_radps: 0.1,
        p_user: 0.2,
        p_pass: 0.9,
        reason: DriveReason::Freespace as u32,
        chosen_width_m: 0.9,
        chosen_height_m: 2.0,
        chosen_centre_x_m: 2.0,
        chosen_centre_y_m: 0.1,
    }
}

fn chair_state() -> ChairState {
    ChairState {
        header: valid_header(),
        applied_speed_mps: 0.3,
        applied_yaw_rate_radps: 0.0,
        gate_state: GateState::Driving as u32,
        stop_reason: StopReason::None as u32,
        command_reason: 0,
        reserved: 0,
        x_m: 1.0,
        y_m: 2.0,
        yaw_rad: 0.3,
        applied_command_seq: 9,
        down_service: encode_name("stereo"),
    }
}

fn system_health() -> SystemHealth {
    let mut h = SystemHealth {
        header: valid_header(),
        service_count: 2,
        ..SystemHealth::default()
    };
    for (i, name) in ["capture", "stereo"].iter().enumerate() {
        h.services[i] = ServiceHealth {
            name: encode_name(name),
            state: ServiceState::Running as u32,
            required: 1,
            ..ServiceHealth::default()
        };
    }
    h
}

fn heartbeat() -> Heartbeat {
    Heartbeat {
        header: valid_header(),
        service: encode_name("mapping"),
        pid: 42,
        reserved: 0,
    }
}

/// Every f32 field named in `fields` is finite (or the one non-finite value it may hold).
fn all_finite(values: &[(&str, f32)]) -> Result<(), TestCaseError> {
    for (field, v) in values {
        prop_assert!(v.is_finite(), "accepted a message with {field} = {v}");
    }
    Ok(())
}

/// What the validators must uphold for one decoded message: no panic, a rejection that names
/// a field or value, and an acceptance only of sane values (`sane`).
fn check_decoded<T>(
    message: &T,
    validate: impl Fn(&T) -> Result<(), MessageError>,
    sane: impl Fn(&T) -> Result<(), TestCaseError>,
) -> Result<(), TestCaseError> {
    match no_panic("validate", || validate(message))? {
        Ok(()) => sane(message),
        Err(e) => check_message(&e, &[error_subject(&e)]),
    }
}

/// The field or value an error must show in its message.
fn error_subject(e: &MessageError) -> &'static str {
    match e {
        MessageError::ProtocolVersion { .. } => "protocol version",
        MessageError::Stamps { .. } => "stamp_ns",
        MessageError::PayloadLength { .. } => "payload",
        MessageError::NotFinite { field, .. }
        | MessageError::OutOfRange { field, .. }
        | MessageError::UnknownCode { field, .. }
        | MessageError::BadName { field } => field,
    }
}

/// An f32 field with its accepted range.
struct FloatField<T> {
    name: &'static str,
    range: RangeInclusive<f32>,
    set: fn(&mut T, f32),
}

/// An integer field with its accepted values.
struct CodeField<T> {
    name: &'static str,
    valid: RangeInclusive<u32>,
    set: fn(&mut T, u32),
}

/// A [`FloatField`] row: name, accepted range, the field's path in the message.
macro_rules! float_field {
    ($name:literal, $range:expr, $($path:tt)+) => {
        FloatField { name: $name, range: $range, set: |m, v| m.$($path)+ = v }
    };
}

/// A [`CodeField`] row: name, accepted values, the field's path in the message.
macro_rules! code_field {
    ($name:literal, $valid:expr, $($path:tt)+) => {
        CodeField { name: $name, valid: $valid, set: |m, v| m.$($path)+ = v }
    };
}

/// Values for one field: anything, values inside the range, and the edges.
fn float_value(range: RangeInclusive<f32>) -> BoxedStrategy<f32> {
    let (lo, hi) = (*range.start(), *range.end());
    let edges = vec![
        lo,
        hi,
        lo.next_down(),
        hi.next_up(),
        f32::NAN,
        -f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        f32::MIN,
        f32::MIN_POSITIVE,
        0.0,
        -0.0,
    ];
    prop_oneof![
        any::<f32>(),
        proptest::num::f32::ANY,
        lo..=hi,
        proptest::sample::select(edges),
    ]
    .boxed()
}

fn code_value(valid: RangeInclusive<u32>) -> BoxedStrategy<u32> {
    let edges = vec![
        *valid.start(),
        *valid.end(),
        valid.end().saturating_add(1),
        valid.start().wrapping_sub(1),
        u32::MAX,
    ];
    prop_oneof![any::<u32>(), valid, proptest::sample::select(edges)].boxed()
}

/// Sets one field of a valid message; the validator must accept exactly the values in the
/// field's range and name the field and the value when it rejects.
fn check_float_field<T: Copy>(
    base: T,
    field: &FloatField<T>,
    value: f32,
    validate: impl Fn(&T) -> Result<(), MessageError>,
) -> Result<(), TestCaseError> {
    let mut m = base;
    (field.set)(&mut m, value);
    let inside = value.is_finite() && field.range.contains(&value);
    match no_panic(field.name, || validate(&m))? {
        Ok(()) => prop_assert!(inside, "{} = {value} accepted", field.name),
        Err(e) => {
            prop_assert!(!inside, "{} = {value} rejected: {e}", field.name);
            check_message(&e, &[field.name])?;
            check_message(&e, &[&value.to_string(), &f64::from(value).to_string()])?;
        }
    }
    Ok(())
}

fn check_code_field<T: Copy>(
    base: T,
    field: &CodeField<T>,
    value: u32,
    validate: impl Fn(&T) -> Result<(), MessageError>,
) -> Result<(), TestCaseError> {
    let mut m = base;
    (field.set)(&mut m, value);
    let inside = field.valid.contains(&value);
    match no_panic(field.name, || validate(&m))? {
        Ok(()) => prop_assert!(inside, "{} = {value} accepted", field.name),
        Err(e) => {
            prop_assert!(!inside, "{} = {value} rejected: {e}", field.name);
            check_message(&e, &[field.name])?;
            check_message(&e, &[&value.to_string()])?;
        }
    }
    Ok(())
}

/// A strategy of (field index, value) over a table of float fields.
fn float_case<T: 'static>(fields: &'static [FloatField<T>]) -> BoxedStrategy<(usize, f32)> {
    (0..fields.len())
        .prop_flat_map(move |i| (Just(i), float_value(fields[i].range.clone())))
        .boxed()
}

fn code_case<T: 'static>(fields: &'static [CodeField<T>]) -> BoxedStrategy<(usize, u32)> {
    (0..fields.len())
        .prop_flat_map(move |i| (Just(i), code_value(fields[i].valid.clone())))
        .boxed()
}

const MAX_SPEED: RangeInclusive<f32> = -MAX_SPEED_MPS..=MAX_SPEED_MPS;
const MAX_YAW: RangeInclusive<f32> = -MAX_YAW_RATE_RADPS..=MAX_YAW_RATE_RADPS;
const UNIT: RangeInclusive<f32> = 0.0..=1.0;
const ANY_FINITE: RangeInclusive<f32> = f32::MIN..=f32::MAX;

const DRIVE_FLOATS: &[FloatField<DriveCommand>] = &[
    float_field!("speed_mps", MAX_SPEED, speed_mps),
    float_field!("yaw_rate_radps", MAX_YAW, yaw_rate_radps),
    float_field!("p_user", UNIT, p_user),
    float_field!("p_pass", UNIT, p_pass),
];
const DRIVE_CODES: &[CodeField<DriveCommand>] = &[
    code_field!("mode", 0..=2, mode),
    // the valid codes come from the type: a reason added to `DriveReason::ALL` is valid here too
    code_field!("reason", 0..=(DriveReason::ALL.len() as u32 - 1), reason),
];

const HEAD_FLOATS: &[FloatField<HeadCommand>] = &[
    float_field!("raw_voltage_v[0]", -1.0..=30.0, raw_voltage_v[0]),
    float_field!("raw_voltage_v[1]", -1.0..=30.0, raw_voltage_v[1]),
    float_field!("angle_rad[0]", -3.2..=3.2, angle_rad[0]),
    float_field!("angle_rad[1]", -3.2..=3.2, angle_rad[1]),
    float_field!("forward_cmd", -1.0..=1.0, forward_cmd),
    float_field!("turn_cmd", -1.0..=1.0, turn_cmd),
];
const HEAD_CODES: &[CodeField<HeadCommand>] = &[
    code_field!("window", 0..=2, window),
    code_field!("quality", 0..=2, quality),
];

const CHAIR_FLOATS: &[FloatField<ChairState>] = &[
    float_field!("applied_speed_mps", MAX_SPEED, applied_speed_mps),
    float_field!("applied_yaw_rate_radps", MAX_YAW, applied_yaw_rate_radps),
];
const CHAIR_CODES: &[CodeField<ChairState>] = &[
    code_field!("gate_state", 0..=2, gate_state),
    code_field!("stop_reason", 0..=10, stop_reason),
];

/// The geometry fields of a 640 x 480 frame.
macro_rules! geometry_fields {
    ($t:ty) => {
        &[
            float_field!("fx_px", 1.0..=1.0e5, geometry.fx_px),
            float_field!("fy_px", 1.0..=1.0e5, geometry.fy_px),
            float_field!("cx_px", 0.0..=640.0, geometry.cx_px),
            float_field!("cy_px", 0.0..=480.0, geometry.cy_px),
            float_field!("baseline_m", 1.0e-3..=10.0, geometry.baseline_m),
        ]
    };
}

const FRAME_FLOATS: &[FloatField<StereoFrameHeader>] = geometry_fields!(StereoFrameHeader);
const FRAME_POSE: &[FloatField<StereoFrameHeader>] = &[
    float_field!("pose_in_world.x", ANY_FINITE, pose_in_world[0]),
    float_field!("pose_in_world.y", ANY_FINITE, pose_in_world[1]),
    float_field!("pose_in_world.yaw", ANY_FINITE, pose_in_world[2]),
];
const FRAME_CODES: &[CodeField<StereoFrameHeader>] = &[
    code_field!("pixel_format", 1..=1, pixel_format),
    code_field!("rectified", 0..=1, rectified),
    code_field!("has_pose", 0..=1, has_pose),
];
const DISPARITY_FLOATS: &[FloatField<DisparityFrameHeader>] =
    geometry_fields!(DisparityFrameHeader);
const DISPARITY_CODES: &[CodeField<DisparityFrameHeader>] = &[
    code_field!("encoding", 1..=1, encoding),
    code_field!("num_disparities", 1..=1024, num_disparities),
    code_field!("min_disparity_px", 0..=1024, min_disparity_px),
];

const MAP_FLOATS: &[FloatField<DistanceMap>] = &[
    float_field!("polar_start_rad", ANY_FINITE, polar_start_rad),
    float_field!("polar_bin_rad", 1.0e-4..=0.1, polar_bin_rad),
    float_field!("grid_cell_m", 0.01..=1.0, grid_cell_m),
    float_field!("grid_origin_x_m", ANY_FINITE, grid_origin_x_m),
    float_field!("grid_origin_y_m", ANY_FINITE, grid_origin_y_m),
    float_field!("freespace.width_m", 0.0..=100.0, freespaces[0].width_m),
    float_field!("freespace.centre_x_m", ANY_FINITE, freespaces[0].centre_x_m),
    float_field!("freespace.centre_y_m", ANY_FINITE, freespaces[0].centre_y_m),
    float_field!(
        "freespace.heading_rad",
        -4.0..=4.0,
        freespaces[0].heading_rad
    ),
    float_field!(
        "freespace.distance_m",
        0.0..=100.0,
        freespaces[0].distance_m
    ),
    float_field!(
        "freespace.width_sigma_m",
        0.0..=100.0,
        freespaces[0].width_sigma_m
    ),
    float_field!(
        "freespace.height_sigma_m",
        0.0..=100.0,
        freespaces[0].height_sigma_m
    ),
];

const HEALTH_CODES: &[CodeField<SystemHealth>] = &[
    code_field!("service_count", 0..=16, service_count),
    code_field!("shutting_down", 0..=1, shutting_down),
    code_field!("services.state", 0..=5, services[1].state),
    code_field!("services.required", 0..=1, services[1].required),
];

fn frame_validate(m: &StereoFrameHeader) -> Result<(), MessageError> {
    m.validate(m.payload_bytes())
}

fn disparity_validate(m: &DisparityFrameHeader) -> Result<(), MessageError> {
    m.validate(m.width_px as usize * m.height_px as usize)
}

fn frame_sane(m: &StereoFrameHeader) -> Result<(), TestCaseError> {
    let g = m.geometry;
    all_finite(&[
        ("fx_px", g.fx_px),
        ("fy_px", g.fy_px),
        ("cx_px", g.cx_px),
        ("cy_px", g.cy_px),
        ("baseline_m", g.baseline_m),
    ])?;
    prop_assert!((8..=MAX_IMAGE_SIDE_PX).contains(&m.width_px));
    prop_assert!((8..=MAX_IMAGE_SIDE_PX).contains(&m.height_px));
    if m.has_pose == 1 {
        let [x, y, yaw] = m.pose_in_world;
        all_finite(&[
            ("pose_in_world.x", x),
            ("pose_in_world.y", y),
            ("pose_in_world.yaw", yaw),
        ])?;
    }
    Ok(())
}

fn map_sane(m: &DistanceMap) -> Result<(), TestCaseError> {
    prop_assert!(m.freespace_count as usize <= MAX_FREESPACES);
    prop_assert!(
        m.polar_range_m.iter().all(|r| *r >= 0.0),
        "negative or NaN range accepted"
    );
    prop_assert!(
        m.grid.iter().all(|c| *c <= cell::DROP_OFF),
        "unknown cell code accepted"
    );
    all_finite(&[
        ("polar_bin_rad", m.polar_bin_rad),
        ("grid_cell_m", m.grid_cell_m),
    ])?;
    for f in &m.freespaces[..m.freespace_count as usize] {
        all_finite(&[
            ("width_m", f.width_m),
            ("distance_m", f.distance_m),
            ("heading_rad", f.heading_rad),
        ])?;
    }
    Ok(())
}

fn names_decode(raw: &[u8]) -> Result<(), TestCaseError> {
    prop_assert!(
        decode_name("name", raw).is_ok(),
        "accepted a name that does not decode"
    );
    Ok(())
}

fn header_sane(h: &Header) -> Result<(), TestCaseError> {
    prop_assert_eq!(h.protocol_version, PROTOCOL_VERSION);
    prop_assert!(h.stamp_ns > 0 && h.source_stamp_ns <= h.stamp_ns);
    Ok(())
}

/// Raw bytes, optionally with a valid header written over the first 32 bytes.
fn raw_message<T: Copy>(seed: u64, keep_header: bool) -> T {
    let mut bytes = raw_bytes::<T>(seed);
    if keep_header {
        let h = valid_header();
        bytes[..4].copy_from_slice(&h.protocol_version.to_ne_bytes());
        bytes[4..8].copy_from_slice(&0u32.to_ne_bytes());
        bytes[8..16].copy_from_slice(&h.seq.to_ne_bytes());
        bytes[16..24].copy_from_slice(&h.stamp_ns.to_ne_bytes());
        bytes[24..32].copy_from_slice(&h.source_stamp_ns.to_ne_bytes());
    }
    from_bytes(&bytes)
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    #[test]
    fn fuzz_raw_bytes_of_every_message(seed in any::<u64>(), keep_header in any::<bool>(), payload in any::<usize>()) {
        let h: Header = raw_message(seed, keep_header);
        check_decoded(&h, Header::validate, header_sane)?;

        let f: StereoFrameHeader = raw_message(seed, keep_header);
        let exact = no_panic("payload_bytes", || f.payload_bytes())?;
        for len in [exact, payload, payload % (2 * 4096 * 4096 * 3)] {
            check_decoded(&f, |m| m.validate(len), |m| {
                frame_sane(m)?;
                prop_assert_eq!(len, m.payload_bytes());
                Ok(())
            })?;
        }

        let d: DisparityFrameHeader = raw_message(seed, keep_header);
        for len in [d.width_px as usize * d.height_px as usize, payload] {
            check_decoded(&d, |m| m.validate(len), |m| {
                prop_assert!((1..=1024).contains(&m.num_disparities));
                prop_assert_eq!(len, m.width_px as usize * m.height_px as usize);
                Ok(())
            })?;
        }

        let m: DistanceMap = raw_message(seed, keep_header);
        check_decoded(&m, DistanceMap::validate, map_sane)?;

        let c: HeadCommand = raw_message(seed, keep_header);
        check_decoded(&c, HeadCommand::validate, |m| all_finite(&[
            ("forward_cmd", m.forward_cmd), ("turn_cmd", m.turn_cmd), ("angle_rad[0]", m.angle_rad[0]),
        ]))?;

        let c: DriveCommand = raw_message(seed, keep_header);
        check_decoded(&c, DriveCommand::validate, |m| {
            all_finite(&[("speed_mps", m.speed_mps), ("yaw_rate_radps", m.yaw_rate_radps)])?;
            prop_assert!(m.speed_mps.abs() <= MAX_SPEED_MPS && DriveMode::from_code(m.mode).is_some());
            Ok(())
        })?;

        let s: ChairState = raw_message(seed, keep_header);
        check_decoded(&s, ChairState::validate, |m| {
            prop_assert!(m.x_m.is_finite() && m.y_m.is_finite() && m.yaw_rad.is_finite());
            names_decode(&m.down_service)
        })?;

        let s: SystemHealth = raw_message(seed, keep_header);
        check_decoded(&s, SystemHealth::validate, |m| {
            prop_assert!(m.service_count as usize <= MAX_SERVICES);
            m.entries().iter().try_for_each(|e| names_decode(&e.name))
        })?;
        no_panic("first_required_down", || s.first_required_down().map(|e| e.pid))?;

        let b: Heartbeat = raw_message(seed, keep_header);
        check_decoded(&b, Heartbeat::validate, |m| names_decode(&m.service))?;

        let r: ControlResponse = raw_message(seed, keep_header);
        let text = no_panic("ControlResponse::text", || r.text().to_string())?;
        prop_assert!(text.len() <= RESPONSE_CAPACITY);
        let req: ControlRequest = raw_message(seed, keep_header);
        no_panic("ControlKind::from_code", || ControlKind::from_code(req.kind))?;
        no_panic("FaultKind::from_code", || FaultKind::from_code(req.fault))?;
        let _ = no_panic("decode_name", || decode_name("bin_path", &req.bin_path).map(str::len))?;
    }

    #[test]
    fn fuzz_names_round_trip_or_are_rejected(raw in proptest::collection::vec(any::<u8>(), 0..40), text in "[^\\x00]{0,40}") {
        match no_panic("decode_name", || decode_name("service", &raw).map(str::to_string))? {
            Ok(name) => prop_assert!(raw.starts_with(name.as_bytes()) && raw.get(name.len()) == Some(&0)),
            Err(e) => check_message(&e, &["service"])?,
        }
        let encoded: [u8; NAME_CAPACITY] = no_panic("encode_name", || encode_name(&text))?;
        let decoded = decode_name("service", &encoded).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(text.starts_with(decoded), "{text:?} came back as {decoded:?}");
        prop_assert!(decoded.len() >= text.len().min(NAME_CAPACITY - 1).saturating_sub(3));
        let response = ControlResponse::new(true, &text);
        prop_assert_eq!(response.text(), text.as_str());
    }

    #[test]
    fn fuzz_drive_command_fields((i, v) in float_case(DRIVE_FLOATS), (j, c) in code_case(DRIVE_CODES)) {
        check_float_field(drive_command(), &DRIVE_FLOATS[i], v, DriveCommand::validate)?;
        check_code_field(drive_command(), &DRIVE_CODES[j], c, DriveCommand::validate)?;
    }

    #[test]
    fn fuzz_head_command_fields((i, v) in float_case(HEAD_FLOATS), (j, c) in code_case(HEAD_CODES)) {
        check_float_field(head_command(), &HEAD_FLOATS[i], v, HeadCommand::validate)?;
        check_code_field(head_command(), &HEAD_CODES[j], c, HeadCommand::validate)?;
    }

    #[test]
    fn fuzz_chair_state_fields(
        (i, v) in float_case(CHAIR_FLOATS),
        (j, c) in code_case(CHAIR_CODES),
        pose in any::<f64>(),
        k in 0usize..3,
    ) {
        check_float_field(chair_state(), &CHAIR_FLOATS[i], v, ChairState::validate)?;
        check_code_field(chair_state(), &CHAIR_CODES[j], c, ChairState::validate)?;
        let mut s = chair_state();
        let field = ["x_m", "y_m", "yaw_rad"][k];
        *[&mut s.x_m, &mut s.y_m, &mut s.yaw_rad][k] = pose;
        match no_panic("ChairState::validate", || s.validate())? {
            Ok(()) => prop_assert!(pose.is_finite()),
            Err(e) => {
                prop_assert!(!pose.is_finite(), "{field} = {pose} rejected: {e}");
                check_message(&e, &[field])?;
            }
        }
    }

    #[test]
    fn fuzz_frame_header_fields(
        (i, v) in float_case(FRAME_FLOATS),
        (p, pv) in float_case(FRAME_POSE),
        (j, c) in code_case(FRAME_CODES),
        side in prop_oneof![any::<u32>(), 0u32..5000],
        payload in any::<usize>(),
    ) {
        check_float_field(frame_header(), &FRAME_FLOATS[i], v, frame_validate)?;
        check_float_field(frame_header(), &FRAME_POSE[p], pv, frame_validate)?;
        check_code_field(frame_header(), &FRAME_CODES[j], c, frame_validate)?;
        // a side outside 8..=4096 is rejected by name; inside, only the principal point of a
        // 640 x 480 frame may fall outside the smaller image
        let mut f = frame_header();
        f.width_px = side;
        match no_panic("StereoFrameHeader::validate", || f.validate(f.payload_bytes()))? {
            Ok(()) => prop_assert!((320..=MAX_IMAGE_SIDE_PX).contains(&side)),
            Err(e) => check_message(&e, &[if (8..=MAX_IMAGE_SIDE_PX).contains(&side) { "cx_px" } else { "width_px" }])?,
        }
        let g = frame_header();
        if payload != g.payload_bytes() {
            let e = g.validate(payload).expect_err("wrong payload length accepted");
            check_message(&e, &[&payload.to_string()])?;
        }
    }

    #[test]
    fn fuzz_disparity_header_fields((i, v) in float_case(DISPARITY_FLOATS), (j, c) in code_case(DISPARITY_CODES)) {
        check_float_field(disparity_header(), &DISPARITY_FLOATS[i], v, disparity_validate)?;
        check_code_field(disparity_header(), &DISPARITY_CODES[j], c, disparity_validate)?;
    }

    #[test]
    fn fuzz_distance_map_fields(
        (i, v) in float_case(MAP_FLOATS),
        height in float_value(0.0..=100.0),
        count in code_value(0..=8),
        bin in 0..POLAR_BINS,
        range in any::<f32>(),
        cell_at in 0..GRID_ROWS * GRID_COLS,
        code in any::<u8>(),
    ) {
        check_float_field(distance_map(), &MAP_FLOATS[i], v, DistanceMap::validate)?;
        // height_m may also be f32::MAX: an opening without a top
        let mut m = distance_map();
        m.freespaces[0].height_m = height;
        let ok = height == f32::MAX || (0.0..=100.0).contains(&height);
        prop_assert_eq!(m.validate().is_ok(), ok, "height_m = {}", height);
        let mut m = distance_map();
        m.freespace_count = count;
        match m.validate() {
            Ok(()) => prop_assert!(count <= 8),
            Err(e) => {
                prop_assert!(count > 8);
                check_message(&e, &["freespace_count"])?;
            }
        }
        let mut m = distance_map();
        m.polar_range_m[bin] = range;
        match m.validate() {
            Ok(()) => prop_assert!(range >= 0.0),
            Err(e) => check_message(&e, &["polar_range_m"])?,
        }
        for field in ["polar_view_m", "polar_unknown_m"] {
            let mut m = distance_map();
            match field {
                "polar_view_m" => m.polar_view_m[bin] = range,
                _ => m.polar_unknown_m[bin] = range,
            }
            match m.validate() {
                Ok(()) => prop_assert!(range >= 0.0),
                Err(e) => check_message(&e, &[field])?,
            }
        }
        let mut m = distance_map();
        m.polar_floor_m[bin] = range;
        match m.validate() {
            Ok(()) => prop_assert!(range >= 0.0 && range.is_finite()),
            Err(e) => check_message(&e, &["polar_floor_m"])?,
        }
        let mut m = distance_map();
        m.grid[cell_at] = code;
        match m.validate() {
            Ok(()) => prop_assert!(code <= cell::OUT_OF_VIEW),
            Err(e) => {
                prop_assert!(code > cell::OUT_OF_VIEW);
                check_message(&e, &["grid", &code.to_string()])?;
            }
        }
    }

    #[test]
    fn fuzz_health_and_heartbeat_fields(
        (j, c) in code_case(HEALTH_CODES),
        name in proptest::collection::vec(any::<u8>(), NAME_CAPACITY),
        version in any::<u32>(),
        stamp in any::<u64>(),
        source in any::<u64>(),
    ) {
        check_code_field(system_health(), &HEALTH_CODES[j], c, SystemHealth::validate)?;
        let mut b = heartbeat();
        b.service.copy_from_slice(&name);
        match b.validate() {
            Ok(()) => names_decode(&b.service)?,
            Err(e) => check_message(&e, &["service"])?,
        }
        let mut h = system_health();
        h.services[0].name.copy_from_slice(&name);
        prop_assert_eq!(h.validate().is_ok(), decode_name("x", &name).is_ok());
        let mut b = heartbeat();
        b.header.protocol_version = version;
        b.header.stamp_ns = stamp;
        b.header.source_stamp_ns = source;
        let ok = version == PROTOCOL_VERSION && stamp > 0 && source <= stamp;
        match b.validate() {
            Ok(()) => prop_assert!(ok),
            Err(e) => {
                prop_assert!(!ok);
                let shown = if version == PROTOCOL_VERSION { stamp.to_string() } else { version.to_string() };
                check_message(&e, &[&shown])?;
            }
        }
    }
}
