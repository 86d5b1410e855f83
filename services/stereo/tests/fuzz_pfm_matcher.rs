//! Fuzzing the stereo stage's decoders (issue 7): the PFM reader (ground truth and
//! `freespace disparity` output), and the matcher's set-up and frame checks on arbitrary
//! configurations, image sizes and pixels.
//!
//! Properties: no input panics; a rejection names the file, the buffer or the field; a PFM
//! written by `capture::pfm::encode_pfm` reads back bit for bit; an accepted matcher set-up
//! yields only disparities inside the searched range (or +inf, invalid). Case count:
//! `FREESPACE_FUZZ_CASES` (default [`DEFAULT_CASES`]); the long run is
//! `scripts/fuzz-all.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use capture::pfm::encode_pfm;
use fuzz_kit::{bytes_input, check_message, config, no_panic};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use stereo::eval::parse_pfm;
use stereo::matcher::{MatcherConfig, StereoMatcher, MAX_SIDE_PX};

/// Cases per property in the normal test run.
const DEFAULT_CASES: u32 = 300;

fn pfm_seeds() -> Vec<Vec<u8>> {
    let values: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
    let mut big_endian = b"Pf\n4 2\n1.0\n".to_vec();
    for v in [1.0f32, 2.0, f32::INFINITY, 4.0, 5.0, 6.0, 7.0, f32::NAN] {
        big_endian.extend_from_slice(&v.to_be_bytes());
    }
    vec![
        encode_pfm(&values, 6, 4).unwrap(),
        encode_pfm(&[f32::INFINITY], 1, 1).unwrap(),
        big_endian,
    ]
}

/// The matcher section as TOML, with values drawn around and outside the valid ranges.
fn matcher_toml() -> impl Strategy<Value = String> {
    (
        prop_oneof![Just("color"), Just("grey"), Just("colour")],
        prop_oneof![Just("none"), Just("x-sobel"), Just("mean-normalised")],
        0u32..30,
        0u32..40,
        prop_oneof![0u32..80, Just(u32::MAX)],
        prop_oneof![0.0f32..3.0, Just(f32::NAN), Just(-1.0)],
        prop_oneof![0.0f32..0.5, Just(f32::INFINITY)],
        (
            0u32..400,
            prop_oneof![0u32..600, Just(2_000_000u32)],
            prop_oneof![0.0f32..20.0, Just(f32::NAN), Just(-1.0), Just(f32::INFINITY)],
        ),
        any::<[bool; 5]>(),
        prop_oneof![Just("cut-range"), Just("baseline")],
    )
        .prop_map(|(mode, pre, block, min, num, lr, uniq, (speckle, weak, weak_tex), flags, border)| {
            format!(
                "mode = \"{mode}\"\nprefilter = \"{pre}\"\nblock_size = {block}\nmin_disparity = {min}\n\
                 num_disparities = {num}\nlr_check = {}\nlr_max_diff = {lr:?}\nuniqueness = {}\n\
                 uniqueness_ratio = {uniq:?}\ntexture = {}\nsubpixel = {}\nspeckle = {}\n\
                 speckle_window_px = {speckle}\nspeckle_weak_window_px = {weak}\n\
                 speckle_weak_texture = {weak_tex:?}\nborder = \"{border}\"\nthreads = 1\n",
                flags[0], flags[1], flags[2], flags[3], flags[4]
            )
            .replace("NaN", "nan")
        })
}

proptest! {
    #![proptest_config(config(DEFAULT_CASES))]

    #[test]
    fn fuzz_pfm_reader(bytes in bytes_input(pfm_seeds())) {
        let path = Path::new("fuzz.pfm");
        match no_panic("parse_pfm", || parse_pfm(&bytes, path))? {
            Ok((w, h, values)) => prop_assert_eq!(values.len(), w * h),
            Err(e) => check_message(&e, &["fuzz.pfm"])?,
        }
    }

    #[test]
    fn fuzz_pfm_round_trip(w in 1usize..20, h in 1usize..20, bits in proptest::collection::vec(any::<u32>(), 400)) {
        let values: Vec<f32> = bits[..w * h].iter().map(|b| f32::from_bits(*b)).collect();
        let bytes = encode_pfm(&values, w, h).unwrap();
        let (rw, rh, back) = parse_pfm(&bytes, Path::new("x.pfm")).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!((rw, rh), (w, h));
        let back_bits: Vec<u32> = back.iter().map(|v| v.to_bits()).collect();
        prop_assert_eq!(back_bits, bits[..w * h].to_vec());
        // a wrong element count is an error naming the sizes, never a panic
        let e = no_panic("encode_pfm", || encode_pfm(&values, w + 1, h))?;
        prop_assert!(e.is_err());
        let e = no_panic("encode_pfm", || encode_pfm(&values, usize::MAX, h + 1))?;
        prop_assert!(e.is_err());
    }

    /// The stereo stage's set-up and frame checks: any config, any frame size and any
    /// pixels (the buffers sometimes of the wrong length).
    #[test]
    fn fuzz_matcher_frames(
        text in matcher_toml(),
        w in prop_oneof![8 => 0u32..48, 1 => Just(u32::MAX), 1 => 8190u32..8200],
        h in prop_oneof![0u32..24, Just(u32::MAX)],
        seed in any::<u64>(),
        short_by in prop_oneof![4 => Just(0usize), 1 => 1usize..4],
    ) {
        let cfg: MatcherConfig = match toml::from_str(&text) {
            Ok(c) => c,
            Err(e) => {
                check_message(&e, &["mode", "prefilter", "lr_max_diff", "uniqueness_ratio", "num_disparities"])?;
                return Ok(());
            }
        };
        let (min, num) = (cfg.min_disparity, cfg.num_disparities);
        let mut matcher = match no_panic("StereoMatcher::new", || StereoMatcher::new(cfg, w, h))? {
            Ok(m) => m,
            Err(e) => {
                check_message(&e, &["block_size", "disparit", "lr_max_diff", "uniqueness_ratio", "speckle", "prefilter", &format!("{w}x{h}")])?;
                return Ok(());
            }
        };
        prop_assert!(w <= MAX_SIDE_PX && h <= MAX_SIDE_PX);
        let n = w as usize * h as usize;
        let mut state = seed | 1;
        let mut pixel = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 32) as u8
        };
        let left: Vec<u8> = (0..n * 3).map(|_| pixel()).collect();
        let right: Vec<u8> = (0..(n * 3).saturating_sub(short_by)).map(|_| pixel()).collect();
        let mut out = vec![0.0f32; n];
        match no_panic("StereoMatcher::compute_into", || matcher.compute_into(&left, &right, &mut out))? {
            Ok(stats) => {
                prop_assert_eq!(short_by, 0);
                prop_assert_eq!(stats.total_px, n);
                let hi = (min + num) as f32;
                for d in &out {
                    prop_assert!(*d == f32::INFINITY || (*d >= min as f32 - 1.0 && *d <= hi), "disparity {d} outside {min}..{hi}");
                }
            }
            Err(e) => {
                prop_assert!(short_by > 0, "{e}");
                check_message(&e, &["right_rgb"])?;
            }
        }
        let mut q4 = vec![0u16; n];
        no_panic("StereoMatcher::compute_u16_into", || matcher.compute_u16_into(&left, &left, &mut q4))?
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
    }
}
