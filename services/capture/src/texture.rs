//! Procedural surface textures for the simulator.
//!
//! A SAD stereo matcher needs every surface to carry fine, non-repeating detail. Each
//! surface gets a seed; its colour at surface-local coordinates `(u_m, v_m)` (metres) is a
//! sum of octaves of colour value noise, from 64 cm cells down to 1 cm cells, on a tint
//! derived from the seed. At 2-3 m a pixel of a 493 px lens covers 4-6 mm, so the 1-4 cm
//! octaves give several-pixel features in every window.
//!
//! Octaves finer than the pixel footprint alias, and aliasing differs between the left and
//! the right image, so the caller passes the footprint (metres per pixel on the surface) and
//! each octave fades to its mean as its cells shrink from 2.5 px to 1.25 px (a cheap low-pass
//! filter).
//!
//! Everything here is a pure, allocation-free function of its arguments: the same seed and
//! point give the same colour in both cameras and in every run.

/// Cell sizes of the octaves, metres, coarse to fine.
pub const OCTAVE_CELLS_M: [f64; 7] = [0.64, 0.32, 0.16, 0.08, 0.04, 0.02, 0.01];
/// Relative amplitude of each octave (the fine octaves carry the matching signal).
const OCTAVE_WEIGHTS: [f64; 7] = [0.55, 0.55, 0.6, 0.7, 0.9, 1.0, 1.0];
/// Per-octave salts so the octaves of one surface are independent.
const OCTAVE_SALTS: [u64; 7] = [
    0x243F_6A88_85A3_08D3,
    0x1319_8A2E_0370_7344,
    0xA409_3822_299F_31D0,
    0x082E_FA98_EC4E_6C89,
    0x4528_21E6_38D0_1377,
    0xBE54_66CF_34E9_0C6C,
    0xC0AC_29B7_C97C_50DD,
];
/// Contrast gain applied to the normalised noise (value noise is low-contrast).
const CONTRAST: f64 = 2.2;
/// Share of the noise that is common to the three channels (luminance) rather than colour.
const LUMA_SHARE: f64 = 0.6;
/// An octave is fully present when its cells cover this many footprints ...
const LOD_FULL_CELLS_PER_PX: f64 = 2.5;
/// ... and absent when they cover this many or fewer.
const LOD_ZERO_CELLS_PER_PX: f64 = 1.25;

/// A fast 64-bit mixing function (the splitmix64 finaliser).
#[inline]
pub fn hash_u64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a lattice point under a seed.
#[inline]
fn lattice_hash(seed: u64, ix: i64, iy: i64) -> u64 {
    // two odd multipliers keep (ix, iy) and (iy, ix) apart; the finaliser mixes the rest
    hash_u64(
        seed ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
    )
}

/// Three values in [0, 1) from one hash (21 bits each).
#[inline]
fn channels(h: u64) -> [f64; 3] {
    const SCALE: f64 = 1.0 / (1u64 << 21) as f64;
    const MASK: u64 = (1 << 21) - 1;
    [
        (h & MASK) as f64 * SCALE,
        ((h >> 21) & MASK) as f64 * SCALE,
        ((h >> 42) & MASK) as f64 * SCALE,
    ]
}

/// Floor to an integer without a libm call (the argument is a surface coordinate in cells,
/// far inside the i64 range; out-of-range values saturate, which is harmless here).
#[inline]
fn floor_i64(x: f64) -> (i64, f64) {
    let i = x as i64;
    let fi = i as f64;
    if fi > x {
        (i - 1, x - (fi - 1.0))
    } else {
        (i, x - fi)
    }
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// One octave of colour value noise at `(x, y)` in cell units: each channel in [0, 1),
/// bilinear between lattice values with smoothstep weights.
#[inline]
pub fn value_noise_rgb(seed: u64, x: f64, y: f64) -> [f64; 3] {
    let (ix, fx) = floor_i64(x);
    let (iy, fy) = floor_i64(y);
    let sx = smooth(fx);
    let sy = smooth(fy);
    let c00 = channels(lattice_hash(seed, ix, iy));
    let c10 = channels(lattice_hash(seed, ix.wrapping_add(1), iy));
    let c01 = channels(lattice_hash(seed, ix, iy.wrapping_add(1)));
    let c11 = channels(lattice_hash(seed, ix.wrapping_add(1), iy.wrapping_add(1)));
    let mut out = [0.0; 3];
    for c in 0..3 {
        let a = c00[c] + sx * (c10[c] - c00[c]);
        let b = c01[c] + sx * (c11[c] - c01[c]);
        out[c] = a + sy * (b - a);
    }
    out
}

/// How much of an octave with cells of `cell_m` survives at a pixel footprint of
/// `footprint_m`: 1 when a cell spans >= 2.5 pixels, 0 at <= 1.25, linear between.
#[inline]
pub fn lod_weight(cell_m: f64, footprint_m: f64) -> f64 {
    if footprint_m <= 0.0 {
        return 1.0;
    }
    let cells_per_px = cell_m / footprint_m;
    ((cells_per_px - LOD_ZERO_CELLS_PER_PX) / (LOD_FULL_CELLS_PER_PX - LOD_ZERO_CELLS_PER_PX))
        .clamp(0.0, 1.0)
}

/// The base colour of a surface, linear RGB in [0.45, 1]: a pale, seed-dependent tint.
#[inline]
pub fn surface_tint(seed: u64) -> [f64; 3] {
    let c = channels(hash_u64(seed ^ 0x7143_11E5_0F00_D5ED));
    [0.45 + 0.55 * c[0], 0.45 + 0.55 * c[1], 0.45 + 0.55 * c[2]]
}

/// The albedo of surface `seed` at surface-local `(u_m, v_m)`, each channel in [0, 1].
/// `footprint_m` is the size of one pixel on the surface (0 for no filtering).
#[inline]
pub fn surface_albedo(seed: u64, u_m: f64, v_m: f64, footprint_m: f64) -> [f64; 3] {
    const NORM: f64 = {
        let mut s = 0.0;
        let mut i = 0;
        while i < OCTAVE_WEIGHTS.len() {
            s += OCTAVE_WEIGHTS[i] * OCTAVE_WEIGHTS[i];
            i += 1;
        }
        s
    };
    // sqrt is not const; the compiler folds it
    let inv_norm = 1.0 / NORM.sqrt();
    let mut acc = [0.0f64; 3];
    for o in 0..OCTAVE_CELLS_M.len() {
        let cell = OCTAVE_CELLS_M[o];
        let lod = lod_weight(cell, footprint_m);
        if lod <= 0.0 {
            // finer octaves are smaller still: all absent
            break;
        }
        let inv_cell = 1.0 / cell;
        let n = value_noise_rgb(seed ^ OCTAVE_SALTS[o], u_m * inv_cell, v_m * inv_cell);
        let w = OCTAVE_WEIGHTS[o] * lod;
        for c in 0..3 {
            acc[c] += w * (n[c] - 0.5);
        }
    }
    let luma = (acc[0] + acc[1] + acc[2]) * (1.0 / 3.0);
    let tint = surface_tint(seed);
    let mut out = [0.0; 3];
    for c in 0..3 {
        let mixed = LUMA_SHARE * luma + (1.0 - LUMA_SHARE) * acc[c];
        let v = 0.5 + CONTRAST * inv_norm * mixed;
        out[c] = (tint[c] * v).clamp(0.0, 1.0);
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn deterministic_and_seed_dependent() {
        let a = surface_albedo(7, 1.234, -5.678, 0.005);
        let b = surface_albedo(7, 1.234, -5.678, 0.005);
        let c = surface_albedo(8, 1.234, -5.678, 0.005);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn values_in_range_and_noise_continuous() {
        let mut prev = value_noise_rgb(3, -2.0, 0.3);
        for i in 1..2000 {
            let x = -2.0 + i as f64 * 0.002;
            let n = value_noise_rgb(3, x, 0.3);
            for c in 0..3 {
                assert!((0.0..1.0).contains(&n[c]));
                assert!((n[c] - prev[c]).abs() < 0.01, "jump at {x}");
            }
            prev = n;
            let a = surface_albedo(11, x, 0.7, 0.004);
            assert!(a.iter().all(|v| (0.0..=1.0).contains(v)));
        }
    }

    #[test]
    fn floor_matches_std() {
        for x in [-3.5, -3.0, -0.2, 0.0, 0.7, 2.0, 1e9 + 0.5, -1e9 - 0.5] {
            let (i, f) = floor_i64(x);
            assert_eq!(i as f64, x.floor(), "{x}");
            assert!((0.0..1.0).contains(&f), "{x} {f}");
        }
    }

    #[test]
    fn fine_detail_has_contrast_at_pixel_scale() {
        // neighbouring pixels 5 mm apart (about 2.5 m away) must differ noticeably on average
        let fp = 0.005;
        let mut sum_diff = 0.0;
        let n = 4000;
        for i in 0..n {
            let u = i as f64 * fp;
            let a = surface_albedo(42, u, 0.3, fp);
            let b = surface_albedo(42, u + fp, 0.3, fp);
            sum_diff += (a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs();
        }
        let mean_diff_levels = sum_diff / n as f64 * 255.0 / 3.0;
        assert!(mean_diff_levels > 4.0, "mean step {mean_diff_levels} levels");
    }

    #[test]
    fn lod_fades_fine_octaves() {
        assert_eq!(lod_weight(0.01, 0.001), 1.0);
        assert_eq!(lod_weight(0.01, 0.01), 0.0);
        let mid = lod_weight(0.01, 0.01 / 1.875);
        assert!((mid - 0.5).abs() < 1e-9);
        // a far surface is smoother than a near one
        let rough = |fp: f64| {
            let mut s = 0.0;
            for i in 0..1000 {
                let u = i as f64 * 0.003;
                let a = surface_albedo(5, u, 0.0, fp);
                let b = surface_albedo(5, u + 0.003, 0.0, fp);
                s += (a[0] - b[0]).abs();
            }
            s
        };
        assert!(rough(0.05) < rough(0.003));
    }
}
