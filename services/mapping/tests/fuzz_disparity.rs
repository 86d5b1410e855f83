//! Fuzzing the mapping stage's decoders (issue 7): the disparity checks of
//! `Mapper::process_into` on arbitrary frames (any size, any Q4 or f32 values, any
//! geometry), and the `[mapping.map]` config TOML.
//!
//! Properties: no input panics; a rejection names the field or the sizes; whatever the
//! mapper accepts yields a `map/distance` message that passes its own validator (no NaN,
//! no unknown cell code reaches estimation). Case count: `FREESPACE_FUZZ_CASES` (default
//! [`DEFAULT_CASES`]); the long run is `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use fuzz_kit::{check_message, config, no_panic, text_input, wrong_type_field};
use ipc_types::{DistanceMap, Header, StereoGeometry, DISPARITY_INVALID};
use mapping::{DisparityView, Mapper, MappingConfig};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Cases per property in the normal test run.
const DEFAULT_CASES: u32 = 300;

const MAPPING_SAMPLE: &str = include_str!("../mapping.sample.toml");

fn geometry_value(sane: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => Just(sane),
        2 => (sane * 0.5)..(sane * 1.5 + 1.0),
        1 => any::<f32>(),
        1 => proptest::sample::select(vec![0.0, -1.0, f32::NAN, f32::INFINITY, f32::MIN_POSITIVE, 1e30]),
    ]
}

fn geometry() -> impl Strategy<Value = StereoGeometry> {
    (
        geometry_value(40.0),
        geometry_value(40.0),
        geometry_value(16.0),
        geometry_value(12.0),
        geometry_value(0.12),
    )
        .prop_map(|(fx_px, fy_px, cx_px, cy_px, baseline_m)| StereoGeometry {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            baseline_m,
            reserved: 0,
        })
}

/// Q4 disparities: invalid, near (large), far (small) and arbitrary codes.
fn q4_value() -> impl Strategy<Value = u16> {
    prop_oneof![Just(DISPARITY_INVALID), 0u16..16, 16u16..1024, any::<u16>(),]
}

/// What the service does with an accepted frame: stamp the map and validate it.
fn check_map(out: &mut DistanceMap) -> Result<(), TestCaseError> {
    out.header = Header::new(1, 2_000, 1_000);
    out.validate()
        .map_err(|e| TestCaseError::fail(format!("the mapper published an invalid map: {e}")))
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    #[test]
    fn fuzz_disparity_frames(
        (w, h) in (prop_oneof![8u32..40, 0u32..8], prop_oneof![8u32..30, 0u32..8]),
        frame_w in prop_oneof![8 => Just(None), 1 => (0u32..50).prop_map(Some)],
        values in proptest::collection::vec(q4_value(), 0..1600),
        floats in proptest::collection::vec(any::<f32>(), 0..64),
        g in geometry(),
        length_off in prop_oneof![8 => Just(0isize), 1 => -3isize..3],
    ) {
        let mut mapper = match no_panic("Mapper::new", || Mapper::new(MappingConfig::default(), w, h))? {
            Ok(m) => m,
            Err(e) => {
                check_message(&e, &[&format!("{w}x{h}")])?;
                return Ok(());
            }
        };
        let fw = frame_w.unwrap_or(w);
        let n = ((fw as usize * h as usize) as isize + length_off).max(0) as usize;
        let q4: Vec<u16> = (0..n).map(|i| values.get(i % values.len().max(1)).copied().unwrap_or(DISPARITY_INVALID)).collect();
        let mut out = DistanceMap::default();
        match no_panic("Mapper::process_into (q4)", || mapper.process_into(DisparityView::q4(&q4, fw, h, g), &mut out))? {
            Ok(_) => {
                prop_assert!(fw == w && length_off == 0);
                check_map(&mut out)?;
            }
            Err(e) => check_message(&e, &["fx_px", "fy_px", "cx_px", "cy_px", "baseline_m", &format!("{fw}x{h}"), &n.to_string()])?,
        }
        // f32 disparities: NaN, negative, subnormal and huge values among them
        let f: Vec<f32> = (0..n).map(|i| floats.get(i % floats.len().max(1)).copied().unwrap_or(f32::NAN)).collect();
        let mut out = DistanceMap::default();
        match no_panic("Mapper::process_into (f32)", || mapper.process_into(DisparityView::f32(&f, fw, h, g), &mut out))? {
            Ok(_) => check_map(&mut out)?,
            Err(e) => check_message(&e, &["fx_px", "fy_px", "cx_px", "cy_px", "baseline_m", &format!("{fw}x{h}"), &n.to_string()])?,
        }
    }

    #[test]
    fn fuzz_mapping_config_toml(text in text_input(&[MAPPING_SAMPLE])) {
        match no_panic("MappingConfig::from_toml_str", || MappingConfig::from_toml_str(&text, "fuzz-mapping.toml"))? {
            Ok(cfg) => {
                prop_assert!(cfg.validate().is_empty());
                let mut mapper = Mapper::new(cfg, 32, 24).map_err(|e| TestCaseError::fail(e.to_string()))?;
                let q4: Vec<u16> = (0..32 * 24).map(|i| if i % 3 == 0 { DISPARITY_INVALID } else { (i % 700) as u16 }).collect();
                let g = StereoGeometry { fx_px: 40.0, fy_px: 40.0, cx_px: 16.0, cy_px: 12.0, baseline_m: 0.12, reserved: 0 };
                let mut out = DistanceMap::default();
                no_panic("Mapper::process_into", || mapper.process_into(DisparityView::q4(&q4, 32, 24, g), &mut out))?
                    .map_err(|e| TestCaseError::fail(e.to_string()))?;
                check_map(&mut out)?;
            }
            Err(e) => check_message(&e, &["fuzz-mapping.toml", "mapping"])?,
        }
    }

    #[test]
    fn fuzz_mapping_config_wrong_types((text, key, value) in wrong_type_field(&[MAPPING_SAMPLE])) {
        let e = no_panic("MappingConfig::from_toml_str", || MappingConfig::from_toml_str(&text, "fuzz-mapping.toml"))?
            .expect_err("a number field holding another type was accepted");
        check_message(&e, &["fuzz-mapping.toml"])?;
        check_message(&e, &[&key])?;
        check_message(&e, &[value])?;
    }
}

#[test]
fn the_sample_config_is_accepted() {
    let cfg = MappingConfig::from_toml_str(MAPPING_SAMPLE, "sample").unwrap();
    assert!(cfg.validate().is_empty());
}
