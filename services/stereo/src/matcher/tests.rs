//! Fast path against the reference, synthetic and rendered pairs, and the numpy-SAD9 oracle.

use super::accuracy::{load_pair, score, stereo_data_dir};
use super::*;

/// xorshift64* random bytes, reproducible.
fn random_bytes(seed: u64, n: usize) -> Vec<u8> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            (s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 56) as u8
        })
        .collect()
}

/// A random left image, its right view shifted by `shift` px (new columns random), and
/// a little noise so that not every cost is zero.
fn random_pair(seed: u64, w: usize, h: usize, shift: usize, noise: u8) -> (Vec<u8>, Vec<u8>) {
    let left = random_bytes(seed, w * h * 3);
    let fill = random_bytes(seed + 1, w * h * 3);
    let jitter = random_bytes(seed + 2, w * h * 3);
    let mut right = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let i = (y * w + x) * 3 + c;
                let v = if x + shift < w {
                    left[(y * w + x + shift) * 3 + c]
                } else {
                    fill[i]
                };
                let n = if noise == 0 { 0 } else { jitter[i] % noise };
                right[i] = v.saturating_add(n);
            }
        }
    }
    (left, right)
}

/// Smooth-ish random texture so the refinements have something to keep.
fn blobby_pair(seed: u64, w: usize, h: usize, shift: usize) -> (Vec<u8>, Vec<u8>) {
    let (l, r) = random_pair(seed, w + 2, h + 2, shift, 6);
    let blur = |img: &[u8]| -> Vec<u8> {
        let ww = w + 2;
        let mut out = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let mut s = 0u32;
                    for j in 0..3 {
                        for i in 0..3 {
                            s += u32::from(img[((y + j) * ww + x + i) * 3 + c]);
                        }
                    }
                    out[(y * w + x) * 3 + c] = (s / 9) as u8;
                }
            }
        }
        out
    };
    (blur(&l), blur(&r))
}

fn all_on() -> MatcherConfig {
    MatcherConfig {
        threads: 2,
        ..MatcherConfig::default()
    }
}

/// Runs both paths and asserts: identical validity, identical integer winners, subpixel
/// within 1e-4, identical stats.
/// The fast matcher equals the reference with every kernel this CPU runs (so an AVX-512
/// machine checks the AVX2 and portable kernels too).
fn assert_fast_equals_reference(cfg: &MatcherConfig, w: u32, h: u32, left: &[u8], right: &[u8]) {
    for isa in kernel::Isa::available() {
        assert_fast_equals_reference_with(isa, cfg, w, h, left, right);
    }
}

fn assert_fast_equals_reference_with(
    isa: kernel::Isa,
    cfg: &MatcherConfig,
    w: u32,
    h: u32,
    left: &[u8],
    right: &[u8],
) {
    let n = (w * h) as usize;
    let mut fast = vec![0f32; n];
    let mut slow = vec![0f32; n];
    let mut matcher = match StereoMatcher::with_isa(cfg.clone(), w, h, isa) {
        Ok(m) => m,
        Err(e) => panic!("new: {e}"),
    };
    assert_eq!(matcher.kernel_name(), isa.name());
    let sf = matcher.compute_into(left, right, &mut fast);
    let sr = reference_match(cfg, w, h, left, right, &mut slow);
    let (sf, sr) = match (sf, sr) {
        (Ok(a), Ok(b)) => (a, b),
        (a, b) => panic!("compute failed: {a:?} {b:?}"),
    };
    for (i, (&a, &b)) in fast.iter().zip(&slow).enumerate() {
        let (x, y) = (i % w as usize, i / w as usize);
        assert_eq!(
            a.is_finite(),
            b.is_finite(),
            "{}: validity differs at ({x}, {y}): fast {a} reference {b}, cfg {cfg:?}",
            isa.name()
        );
        if a.is_finite() {
            if cfg.subpixel {
                assert!(
                    (a - b).abs() <= 1e-4,
                    "{}: ({x}, {y}): fast {a} reference {b}",
                    isa.name()
                );
            } else {
                assert_eq!(
                    a,
                    b,
                    "{}: ({x}, {y}): fast {a} reference {b}, cfg {cfg:?}",
                    isa.name()
                );
            }
        }
    }
    assert_eq!(sf.valid_px, sr.valid_px);
    assert_eq!(sf.total_px, n);
    // a second call reuses the buffers and gives the same map
    let mut again = vec![0f32; n];
    assert!(matcher.compute_into(left, right, &mut again).is_ok());
    assert!(fast
        .iter()
        .zip(&again)
        .all(|(a, b)| a == b || (a.is_infinite() && b.is_infinite())));
}

#[test]
fn plain_fast_equals_reference() {
    let (l, r) = random_pair(1, 37, 23, 5, 20);
    let cfg = MatcherConfig {
        num_disparities: 12,
        ..MatcherConfig::plain()
    };
    assert_fast_equals_reference(&cfg, 37, 23, &l, &r);
}

#[test]
fn colour_all_on_fast_equals_reference() {
    let (l, r) = blobby_pair(2, 41, 29, 6);
    for prefilter in [
        PrefilterKind::XSobel,
        PrefilterKind::None,
        PrefilterKind::MeanNormalised,
    ] {
        let cfg = MatcherConfig {
            num_disparities: 16,
            prefilter,
            texture_threshold: 1.0,
            speckle_window_px: 8,
            ..all_on()
        };
        assert_fast_equals_reference(&cfg, 41, 29, &l, &r);
    }
}

/// The weak-texture speckle rule in both paths, colour and grey: a pair with a weak half
/// (noise 3) and a textured one, and rules that remove its region and keep it.
#[test]
fn weak_texture_speckle_fast_equals_reference() {
    let (l, r) = random_pair(7, 45, 31, 4, 3);
    let (bl, br) = blobby_pair(8, 45, 31, 4);
    // the left half weak, the right half textured
    let mix = |a: &[u8], b: &[u8]| -> Vec<u8> {
        a.chunks(3)
            .zip(b.chunks(3))
            .enumerate()
            .flat_map(|(i, (p, q))| if i % 45 < 22 { p.to_vec() } else { q.to_vec() })
            .collect()
    };
    let (l, r) = (mix(&l, &bl), mix(&r, &br));
    for mode in [CostMode::Color, CostMode::Grey] {
        for (window, texture) in [(20, 2.0), (60, 6.0), (2000, 10.0), (2000, 60.0)] {
            let cfg = MatcherConfig {
                mode,
                num_disparities: 12,
                texture_threshold: 0.5,
                speckle_window_px: 4,
                speckle_weak_window_px: window,
                speckle_weak_texture: texture,
                ..all_on()
            };
            assert_fast_equals_reference(&cfg, 45, 31, &l, &r);
            // the rule removes something here, and never adds
            let valid = |cfg: &MatcherConfig| {
                let mut out = vec![0f32; 45 * 31];
                match reference_match(cfg, 45, 31, &l, &r, &mut out) {
                    Ok(s) => s.valid_px,
                    Err(e) => panic!("{e}"),
                }
            };
            let off = MatcherConfig {
                speckle_weak_window_px: 0,
                ..cfg.clone()
            };
            // the pair is one region of about 1150 pixels: a rule window above it judges it
            // by its mean gradient (about 20 grey levels per channel), one below keeps it
            let (kept, all) = (valid(&cfg), valid(&off));
            match (window, texture) {
                (2000, 60.0) => assert_eq!(kept, 0, "{mode:?}: weakly textured, removed"),
                _ => assert_eq!(kept, all, "{mode:?} {window} {texture}: kept"),
            }
        }
    }
}

#[test]
fn grey_all_on_fast_equals_reference() {
    let (l, r) = blobby_pair(3, 40, 26, 4);
    let cfg = MatcherConfig {
        mode: CostMode::Grey,
        num_disparities: 16,
        texture_threshold: 1.0,
        speckle_window_px: 8,
        ..all_on()
    };
    assert_fast_equals_reference(&cfg, 40, 26, &l, &r);
}

/// The wide disparity ranges of the fused AVX-512 kernel: one full vector pair (64, the
/// shared pairs' range), a partial second vector (40), four vectors (100) and eight (256);
/// grey (whose column update takes the rows' difference in bytes) and colour, every
/// refinement on, so the right view's running winner (kept in registers, shifted a lane per
/// pixel) and the subpixel neighbours are checked against the reference at every range.
#[test]
fn wide_disparity_ranges_fast_equal_reference() {
    let (w, h) = (300usize, 24usize);
    let (l, r) = blobby_pair(9, w, h, 23);
    for num_disparities in [64, 40, 100, 256] {
        for mode in [CostMode::Grey, CostMode::Color] {
            let cfg = MatcherConfig {
                mode,
                num_disparities,
                texture_threshold: 1.0,
                speckle_window_px: 8,
                ..all_on()
            };
            assert_fast_equals_reference(&cfg, w as u32, h as u32, &l, &r);
        }
    }
}

#[test]
fn block_sizes_3_9_21_fast_equal_reference() {
    let (l, r) = blobby_pair(4, 45, 31, 3);
    for block_size in [3, 9, 21] {
        for mode in [CostMode::Color, CostMode::Grey] {
            for prefilter in [PrefilterKind::None, PrefilterKind::XSobel] {
                let cfg = MatcherConfig {
                    block_size,
                    mode,
                    prefilter,
                    num_disparities: 10,
                    texture_threshold: 0.5,
                    speckle_window_px: 6,
                    ..all_on()
                };
                assert_fast_equals_reference(&cfg, 45, 31, &l, &r);
                let plain = MatcherConfig {
                    block_size,
                    mode,
                    prefilter,
                    num_disparities: 10,
                    ..MatcherConfig::plain()
                };
                assert_fast_equals_reference(&plain, 45, 31, &l, &r);
            }
        }
    }
}

#[test]
fn block_21_colour_needs_u32_and_still_matches() {
    // 21 x 21 x 765 does not fit u16: white against black saturates it
    assert!(
        MatcherConfig {
            block_size: 21,
            ..MatcherConfig::plain()
        }
        .max_window_cost()
            > u64::from(u16::MAX)
    );
    let (w, h) = (48u32, 26u32);
    let mut l = random_bytes(9, (w * h * 3) as usize);
    let r: Vec<u8> = l.iter().map(|&v| if v > 127 { 0 } else { 255 }).collect();
    l.iter_mut()
        .for_each(|v| *v = if *v > 127 { 255 } else { 0 });
    let cfg = MatcherConfig {
        mode: CostMode::Color,
        prefilter: PrefilterKind::None,
        block_size: 21,
        num_disparities: 8,
        ..MatcherConfig::plain()
    };
    assert_fast_equals_reference(&cfg, w, h, &l, &r);
}

#[test]
fn min_disparity_and_odd_sizes_fast_equal_reference() {
    let (l, r) = blobby_pair(5, 53, 19, 9);
    for (min_disparity, num_disparities) in [(4, 9), (7, 13), (0, 1), (2, 3)] {
        let cfg = MatcherConfig {
            min_disparity,
            num_disparities,
            block_size: 5,
            texture_threshold: 0.5,
            speckle_window_px: 5,
            ..all_on()
        };
        assert_fast_equals_reference(&cfg, 53, 19, &l, &r);
        let plain = MatcherConfig {
            min_disparity,
            num_disparities,
            block_size: 7,
            ..MatcherConfig::plain()
        };
        assert_fast_equals_reference(&plain, 53, 19, &l, &r);
    }
}

#[test]
fn one_thread_and_cut_range_fast_equal_reference() {
    let (l, r) = blobby_pair(6, 33, 17, 2);
    for border in [BorderMode::CutRange, BorderMode::Baseline] {
        let cfg = MatcherConfig {
            threads: 1,
            border,
            num_disparities: 7,
            block_size: 3,
            uniqueness_ratio: 0.3,
            lr_max_diff: 0.0,
            texture_threshold: 3.0,
            speckle_window_px: 4,
            ..MatcherConfig::default()
        };
        assert_fast_equals_reference(&cfg, 33, 17, &l, &r);
    }
}

#[test]
fn shifted_texture_recovers_the_disparity() {
    let (w, h, shift) = (96u32, 48u32, 11usize);
    let (l, r) = random_pair(7, w as usize, h as usize, shift, 0);
    for mode in [CostMode::Color, CostMode::Grey] {
        let cfg = MatcherConfig {
            mode,
            num_disparities: 32,
            threads: 2,
            ..MatcherConfig::default()
        };
        let mut m = match StereoMatcher::new(cfg, w, h) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        let mut out = vec![0f32; (w * h) as usize];
        let stats = match m.compute_into(&l, &r, &mut out) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        // everything right of the cut border strip, and away from the right border where
        // the right view has no counterpart, is found exactly
        let mut checked = 0;
        for y in 0..h as usize {
            for x in (shift + 4 + 1)..(w as usize - 4 - shift) {
                let d = out[y * w as usize + x];
                assert!((d - shift as f32).abs() < 0.25, "({x}, {y}): {d}");
                checked += 1;
            }
        }
        assert!(checked > 3000);
        assert!(stats.density() > 0.7, "{stats:?}");
        let mut q = vec![0u16; (w * h) as usize];
        assert!(m.compute_u16_into(&l, &r, &mut q).is_ok());
        let q_px = q[20 * w as usize + 40];
        assert!(
            q_px.abs_diff((shift as u16) << FRACTION_BITS) <= 4,
            "{q_px}"
        );
        assert_eq!(q[0], INVALID_U16);
    }
}

/// A surface without texture (a plain painted wall filling the view) gives no disparity
/// anywhere, in both cost modes: the matcher never invents a depth where there is nothing
/// to match. With a little sensor noise (+-2 grey levels, independent in the two cameras)
/// the texture test lets the noise through, and a few pixels get a disparity by chance:
/// the mapping must not take them for a surface (`mapping`'s tests), and their share is
/// kept small here.
#[test]
fn a_plain_pair_has_no_disparity() {
    let (w, h) = (96u32, 48u32);
    let n = (w * h * 3) as usize;
    let flat = vec![140u8; n];
    // independent in the two cameras (sensor noise): nothing to match
    let noisy = |k: u64| -> Vec<u8> {
        let (up, down) = (random_bytes(k, n), random_bytes(k + 100, n));
        flat.iter()
            .zip(up.iter().zip(&down))
            .map(|(&v, (&a, &b))| v.saturating_add(a % 3).saturating_sub(b % 3))
            .collect()
    };
    for mode in [CostMode::Color, CostMode::Grey] {
        let cfg = MatcherConfig {
            mode,
            num_disparities: 32,
            threads: 2,
            ..MatcherConfig::default()
        };
        let mut m = match StereoMatcher::new(cfg, w, h) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        for (what, l, r) in [
            ("flat", flat.clone(), flat.clone()),
            ("noisy", noisy(1), noisy(2)),
        ] {
            let mut out = vec![0f32; (w * h) as usize];
            let stats = match m.compute_into(&l, &r, &mut out) {
                Ok(s) => s,
                Err(e) => panic!("{e}"),
            };
            let found = out.iter().filter(|d| d.is_finite()).count();
            let most = if what == "flat" { 0 } else { out.len() / 20 };
            assert!(
                found <= most,
                "{mode:?} {what}: {found} pixels with a disparity"
            );
            assert!(stats.density() <= 0.05, "{mode:?} {what}");
        }
    }
}

#[test]
fn errors_carry_the_offending_values() {
    let cfg = MatcherConfig {
        block_size: 4,
        num_disparities: 0,
        uniqueness_ratio: 1.5,
        speckle_weak_texture: -1.0,
        ..MatcherConfig::default()
    };
    let problems = cfg.validate();
    assert_eq!(problems.len(), 4, "{problems:?}");
    assert!(
        problems
            .iter()
            .any(|p| p.contains("speckle_weak_texture = -1 must be a finite number >= 0")),
        "{problems:?}"
    );
    assert!(problems[0].contains("block_size = 4 must be odd and in 3..=21"));
    assert!(matches!(
        StereoMatcher::new(cfg, 64, 48),
        Err(MatchError::InvalidConfig { .. })
    ));
    assert!(matches!(
        StereoMatcher::new(MatcherConfig::default(), 9, 48),
        Err(MatchError::Size {
            width: 9,
            height: 48
        })
    ));
    let mut m = match StereoMatcher::new(MatcherConfig::default(), 80, 20) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    let mut out = vec![0f32; 80 * 20];
    let img = vec![0u8; 80 * 20 * 3];
    assert!(matches!(
        m.compute_into(&img[1..], &img, &mut out),
        Err(MatchError::BufferSize {
            buffer: "left_rgb",
            expected: 4800,
            found: 4799
        })
    ));
    assert!(matches!(
        m.compute_into(&img, &img, &mut out[1..]),
        Err(MatchError::BufferSize {
            buffer: "out_disparity_px",
            ..
        })
    ));
}

#[test]
fn config_deserialises_kebab_case_and_rejects_unknown_fields() {
    #[derive(Deserialize)]
    struct Wrap {
        m: MatcherConfig,
    }
    let text = r#"{"m": {"mode": "grey", "prefilter": "mean-normalised", "border": "cut-range", "block_size": 5}}"#;
    let w: Wrap = match serde_json::from_str(text) {
        Ok(w) => w,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(w.m.mode, CostMode::Grey);
    assert_eq!(w.m.prefilter, PrefilterKind::MeanNormalised);
    assert_eq!(w.m.block_size, 5);
    assert_eq!(w.m.num_disparities, 64);
    assert!(serde_json::from_str::<MatcherConfig>(r#"{"bogus": 1}"#).is_err());
    assert!(serde_json::from_str::<MatcherConfig>(r#"{"prefilter": "x-sobel"}"#).is_ok());
}

#[test]
fn rendered_corridor_mostly_within_one_px_of_ground_truth() {
    use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios/corridor.toml");
    let scenario = match capture::scenario::load_scenario(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let camera = CameraModel {
        width_px: 320,
        height_px: 240,
        fx_px: 246.5,
        fy_px: 246.5,
        cx_px: 160.0,
        cy_px: 120.0,
        ..CameraModel::default()
    };
    let renderer = match Renderer::new(camera, CameraMount::default()) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    };
    let pose = ChairPose {
        x_m: scenario.start.x_m,
        y_m: scenario.start.y_m,
        yaw_rad: scenario.start.yaw_rad,
    };
    let n = camera.pixel_count();
    let (mut l, mut r) = (vec![0u8; n * 3], vec![0u8; n * 3]);
    let (mut gt, mut depth) = (vec![0f32; n], vec![0f32; n]);
    assert!(renderer
        .render_into(&scenario, pose, 0.0, &mut l, &mut r)
        .is_ok());
    assert!(renderer
        .ground_truth_into(&scenario, pose, 0.0, &mut gt, &mut depth)
        .is_ok());
    let cfg = MatcherConfig {
        num_disparities: 48,
        threads: 2,
        ..MatcherConfig::default()
    };
    let mut m = match StereoMatcher::new(cfg, 320, 240) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    let mut out = vec![0f32; n];
    assert!(m.compute_into(&l, &r, &mut out).is_ok());
    let (mut est, mut good) = (0usize, 0usize);
    for (&d, &g) in out.iter().zip(&gt) {
        if d.is_finite() && g.is_finite() && g < 48.0 {
            est += 1;
            if (d - g).abs() <= 1.0 {
                good += 1;
            }
        }
    }
    let share = good as f64 / est.max(1) as f64;
    println!(
        "corridor 320x240: {est} estimates, {:.1} % within 1 px",
        100.0 * share
    );
    assert!(est > n / 4, "only {est} estimates of {n}");
    assert!(share > 0.9, "only {:.1} % within 1 px", 100.0 * share);
}

/// The numpy-SAD9 oracle: the plain config on teddy reproduces the baseline's bad2 17.51 %
/// (and 20.17 % counting invalid as bad) to within 0.1 point.
#[test]
fn plain_config_reproduces_numpy_sad9_on_teddy() {
    let dir = stereo_data_dir();
    let pair = match load_pair(&dir, "teddy") {
        Ok(p) => p,
        Err(e) => panic!("teddy from {}: {e}", dir.display()),
    };
    let cfg = MatcherConfig {
        num_disparities: pair.ndisp,
        ..MatcherConfig::plain()
    };
    let mut m = match StereoMatcher::new(cfg, pair.width, pair.height) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    let mut out = vec![0f32; (pair.width * pair.height) as usize];
    assert!(m.compute_into(&pair.left, &pair.right, &mut out).is_ok());
    let s = score(&out, &pair);
    println!("teddy plain: {s:?}");
    assert!((s.bad2_pct - 17.51).abs() <= 0.1, "{s:?}");
    assert!((s.bad2_all_pct - 20.17).abs() <= 0.1, "{s:?}");
}

#[test]
fn an_unknown_kernel_is_refused_with_the_ones_this_cpu_runs() {
    let cfg = MatcherConfig::plain();
    let err = match StereoMatcher::with_kernel(cfg.clone(), 64, 48, "neon9000") {
        Ok(_) => panic!("an unknown kernel was accepted"),
        Err(e) => e,
    };
    let text = err.to_string();
    assert!(text.contains("\"neon9000\""), "{text}");
    assert!(text.contains("portable"), "{text}");
    for name in StereoMatcher::available_kernels() {
        let m = StereoMatcher::with_kernel(cfg.clone(), 64, 48, name);
        assert!(m.is_ok_and(|m| m.kernel_name() == name), "{name}");
    }
}
