//! Procedural surface textures for the simulator.
//!
//! A SAD stereo matcher needs every surface to carry fine, non-repeating detail. The detail
//! is a sum of five octaves of colour value noise, from about 40 cm cells down to 1 cm
//! cells (about a factor of 3, then 2, apart), on a pale tint derived from the surface's
//! seed. At 2-3 m a pixel of a 493 px lens covers 4-6 mm, so the 1-4 cm octaves give
//! several-pixel features in every window.
//!
//! Speed: the octave sum is evaluated once per process, not per pixel. It is baked into one
//! square tile of [`TILE_TEXELS`]^2 texels of [`TEXEL_M`] (10.24 m on a side; every octave
//! repeats a whole number of times across it, so the tile wraps without a seam), with a mip
//! chain of box-filtered halvings. A surface reads the tile at a seed-derived texel offset,
//! so surfaces differ; a pixel costs one or two bilinear lookups instead of five octaves of
//! noise.
//!
//! Octaves finer than the pixel footprint alias, and aliasing differs between the left and
//! the right image, so the caller passes the footprint (metres per pixel on the surface) and
//! the lookup reads the mip level whose texels are half a footprint (the finest content of a
//! level, its texel-sized cells, then spans two pixels or more; the old per-octave fade
//! reached the same cut-off), blending to the next level near the top of each octave of
//! footprint (trilinear filtering with a narrowed blend band: continuous in the footprint,
//! one lookup for half of the pixels).
//!
//! Everything here is a pure, allocation-free function of its arguments (the tile is built
//! once, on first use, from fixed tables): the same seed and point give the same colour in
//! both cameras and in every run.

use std::sync::OnceLock;

/// Texel size of the tile's finest level, metres (the finest octave's cell).
pub const TEXEL_M: f64 = 0.01;
/// Texels along a side of the tile's finest level (a power of two).
pub const TILE_TEXELS: usize = 1024;
const TILE_LOG2: u32 = TILE_TEXELS.trailing_zeros();
/// Mip levels: 1024^2 texels down to 8^2 (1.28 m texels, the coarse octave averaged out).
pub const MIP_LEVELS: usize = 8;
/// Cells of each octave across the tile, coarse to fine (cell sizes 0.394, 0.120, 0.04,
/// 0.02 and 0.01 m): whole numbers, so the tile wraps seamlessly.
const OCTAVE_CELLS_PER_TILE: [usize; 5] = [26, 85, 256, 512, 1024];
/// Sub-cell shifts per octave, so the lattice lines of different octaves never coincide
/// (with aligned lattices every octave has a line at the same places, a visible grid). The
/// finest octave's lattice is the texel grid.
const OCTAVE_SHIFTS: [[f64; 2]; 5] = [
    [0.0, 0.0],
    [0.327, 0.671],
    [0.537, 0.193],
    [0.771, 0.412],
    [0.0, 0.0],
];
/// Relative amplitude of each octave (the fine octaves carry the matching signal).
const OCTAVE_WEIGHTS: [f32; 5] = [0.6, 0.7, 0.9, 1.0, 1.0];
/// Contrast gain applied to the normalised noise (value noise is low-contrast).
const CONTRAST: f32 = 1.8;
/// Mean brightness of the noise before the tint.
const MEAN: f32 = 0.62;
/// Share of the noise that is common to the three channels (luminance) rather than colour.
const LUMA_SHARE: f32 = 0.6;
/// Texel values are the noise brightness (before the tint) over this range, in 255 steps;
/// brighter values saturate in every tint anyway (the palest tint channel is 0.6).
const VALUE_RANGE: f32 = 1.0 / 0.6;
/// The level read has texels of `footprint * 2^-LOD_BIAS` (clamped to the finest level).
const LOD_BIAS: f32 = 1.0;
/// Within each octave of footprint, the blend to the next level runs over this part of it
/// (the rest reads one level only).
const BLEND_START: f32 = 0.25;
const BLEND_END: f32 = 0.75;

/// A fast 64-bit mixing function (the splitmix64 finaliser).
#[inline]
pub fn hash_u64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Size of the lattice tables (a power of two).
const TABLE: usize = 1024;
const TABLE_MASK: i64 = TABLE as i64 - 1;

/// A fixed pseudo-random permutation of 0..TABLE (Fisher-Yates driven by splitmix64).
static PERM: [u16; TABLE] = make_perm();
/// A fixed pseudo-random colour per lattice hash, each channel in [0, 1).
static LATTICE: [[f32; 3]; TABLE] = make_lattice();

const fn splitmix(state: u64) -> (u64, u64) {
    let next = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = next;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (next, z ^ (z >> 31))
}

const fn make_perm() -> [u16; TABLE] {
    let mut perm = [0u16; TABLE];
    let mut i = 0;
    while i < TABLE {
        perm[i] = i as u16;
        i += 1;
    }
    let mut state = 0x0F5E_5EED_u64;
    let mut i = TABLE - 1;
    while i > 0 {
        let (next, r) = splitmix(state);
        state = next;
        let j = (r % (i as u64 + 1)) as usize;
        let tmp = perm[i];
        perm[i] = perm[j];
        perm[j] = tmp;
        i -= 1;
    }
    perm
}

const fn make_lattice() -> [[f32; 3]; TABLE] {
    let mut out = [[0.0f32; 3]; TABLE];
    let mut state = 0x1A77_1CE5_u64;
    let mut i = 0;
    while i < TABLE {
        let (next, r) = splitmix(state);
        state = next;
        let scale = 1.0 / (1u64 << 21) as f32;
        out[i] = [
            (r & 0x1F_FFFF) as f32 * scale,
            ((r >> 21) & 0x1F_FFFF) as f32 * scale,
            ((r >> 42) & 0x1F_FFFF) as f32 * scale,
        ];
        i += 1;
    }
    out
}

/// The lattice colour of octave `o` at cell (ix, iy), periodic over `n` cells.
fn lattice(o: usize, n: i64, ix: i64, iy: i64) -> [f32; 3] {
    // each octave reads the tables at its own fixed offset
    let off = 131 * o as i64 + 7;
    let a = i64::from(PERM[((ix.rem_euclid(n) + off) & TABLE_MASK) as usize]);
    let b = PERM[((a ^ (iy.rem_euclid(n) + 3 * off)) & TABLE_MASK) as usize];
    LATTICE[usize::from(b) % TABLE]
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Octave `o` of the colour value noise at (x, y) in its cells: each channel in [0, 1),
/// bilinear between lattice colours with smoothstep weights, periodic over the tile.
fn octave_noise(o: usize, x: f64, y: f64) -> [f32; 3] {
    let n = OCTAVE_CELLS_PER_TILE[o] as i64;
    let (xf, yf) = (x.floor(), y.floor());
    let (ix, iy) = (xf as i64, yf as i64);
    let sx = smooth((x - xf) as f32);
    let sy = smooth((y - yf) as f32);
    let c00 = lattice(o, n, ix, iy);
    let c10 = lattice(o, n, ix + 1, iy);
    let c01 = lattice(o, n, ix, iy + 1);
    let c11 = lattice(o, n, ix + 1, iy + 1);
    let mut out = [0.0; 3];
    for c in 0..3 {
        let a = c00[c] + sx * (c10[c] - c00[c]);
        let b = c01[c] + sx * (c11[c] - c01[c]);
        out[c] = a + sy * (b - a);
    }
    out
}

/// The untinted brightness of the octave sum at tile texel (i, j) of the finest level.
fn tile_value(i: usize, j: usize) -> [f32; 3] {
    const NORM: f32 = {
        let mut s = 0.0;
        let mut k = 0;
        while k < OCTAVE_WEIGHTS.len() {
            s += OCTAVE_WEIGHTS[k] * OCTAVE_WEIGHTS[k];
            k += 1;
        }
        s
    };
    let inv_norm = 1.0 / NORM.sqrt();
    let mut acc = [0.0f32; 3];
    for (o, &cells) in OCTAVE_CELLS_PER_TILE.iter().enumerate() {
        let inv = cells as f64 / TILE_TEXELS as f64;
        let [sx, sy] = OCTAVE_SHIFTS[o];
        let n = octave_noise(o, i as f64 * inv + sx, j as f64 * inv + sy);
        for c in 0..3 {
            acc[c] += OCTAVE_WEIGHTS[o] * (n[c] - 0.5);
        }
    }
    let luma = (acc[0] + acc[1] + acc[2]) * (1.0 / 3.0);
    acc.map(|a| MEAN + CONTRAST * inv_norm * (LUMA_SHARE * luma + (1.0 - LUMA_SHARE) * a))
}

/// Texels of all levels, finest first (1024^2 + 512^2 + ... + 8^2 < 2^21).
const STORE_LEN: usize = 1 << (2 * TILE_LOG2 + 1);

/// The baked texture tile and its mip chain, RGB plus a padding byte per texel.
pub struct MipTile {
    texels: Box<[[u8; 4]; STORE_LEN]>,
}

impl std::fmt::Debug for MipTile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MipTile({TILE_TEXELS}^2 texels, {MIP_LEVELS} levels)")
    }
}

/// Where level `l` starts in the store.
const fn level_start(l: usize) -> usize {
    let mut start = 0;
    let mut k = 0;
    while k < l {
        start += (TILE_TEXELS >> k) * (TILE_TEXELS >> k);
        k += 1;
    }
    start
}

const LEVEL_START: [usize; MIP_LEVELS] = {
    let mut out = [0; MIP_LEVELS];
    let mut l = 0;
    while l < MIP_LEVELS {
        out[l] = level_start(l);
        l += 1;
    }
    out
};

fn quantise(v: f32) -> u8 {
    (v * (255.0 / VALUE_RANGE) + 0.5).clamp(0.0, 255.0) as u8
}

impl MipTile {
    fn build() -> Self {
        use rayon::prelude::*;
        let n = TILE_TEXELS;
        let mut level: Vec<[f32; 3]> = vec![[0.0; 3]; n * n];
        level.par_chunks_mut(n).enumerate().for_each(|(j, row)| {
            for (i, t) in row.iter_mut().enumerate() {
                *t = tile_value(i, j);
            }
        });
        let mut texels: Box<[[u8; 4]; STORE_LEN]> = vec![[0u8; 4]; STORE_LEN]
            .into_boxed_slice()
            .try_into()
            .unwrap_or_else(|_| unreachable!("the store has STORE_LEN texels"));
        let mut side = n;
        for start in LEVEL_START {
            for (dst, src) in texels[start..start + side * side].iter_mut().zip(&level) {
                *dst = [quantise(src[0]), quantise(src[1]), quantise(src[2]), 0];
            }
            // the next level: 2x2 box filter
            let half = side / 2;
            if half == 0 {
                break;
            }
            let mut next = vec![[0.0f32; 3]; half * half];
            for j in 0..half {
                for i in 0..half {
                    let mut s = [0.0f32; 3];
                    for (dj, di) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                        let t = level[(2 * j + dj) * side + 2 * i + di];
                        for c in 0..3 {
                            s[c] += 0.25 * t[c];
                        }
                    }
                    next[j * half + i] = s;
                }
            }
            level = next;
            side = half;
        }
        Self { texels }
    }

    /// Bilinear lookup in level `l` at (x, y) in finest-level texels.
    #[inline(always)]
    fn bilinear(&self, l: usize, x: f64, y: f64) -> [f32; 4] {
        // the centre of texel k of level l is at (k + 1/2) 2^l - 1/2 finest texels
        let scale = 1.0 / f64::from(1u32 << l);
        let bias = 0.5 - 0.5 * scale;
        // the positive offset (a multiple of the tile) makes truncation a floor
        const BIG: f64 = (1u64 << 40) as f64;
        let xl = x * scale - bias + BIG;
        let yl = y * scale - bias + BIG;
        let (xi, yi) = (xl as i64, yl as i64);
        let fx = (xl - xi as f64) as f32;
        let fy = (yl - yi as f64) as f32;
        let log2 = TILE_LOG2 - l as u32;
        let mask = (1usize << log2) - 1;
        let (x0, y0) = (xi as usize & mask, yi as usize & mask);
        let (x1, y1) = ((x0 + 1) & mask, (y0 + 1) & mask);
        let base = LEVEL_START[l & (MIP_LEVELS - 1)];
        let at = |x: usize, y: usize| -> [f32; 4] {
            self.texels[(base + (y << log2) + x) & (STORE_LEN - 1)].map(f32::from)
        };
        let (c00, c10, c01, c11) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        let mut out = [0.0; 4];
        for c in 0..4 {
            let a = c00[c] + fx * (c10[c] - c00[c]);
            let b = c01[c] + fx * (c11[c] - c01[c]);
            out[c] = a + fy * (b - a);
        }
        out
    }

    /// The filtered texel value (0..=255 per channel, untinted) at (x, y) in finest-level
    /// texels for a footprint of `footprint_texels`.
    #[inline]
    fn filtered(&self, x: f64, y: f64, footprint_texels: f32) -> [f32; 4] {
        // log2 by the float's exponent and a linear mantissa: continuous and monotonic
        let lambda = if footprint_texels > 0.0 {
            let bits = footprint_texels.to_bits();
            let exponent = ((bits >> 23) & 0xFF) as i32 - 127;
            let mantissa = f32::from_bits((bits & 0x007F_FFFF) | 0x3F80_0000) - 1.0;
            (exponent as f32 + mantissa + LOD_BIAS).clamp(0.0, (MIP_LEVELS - 1) as f32)
        } else {
            0.0
        };
        let l = lambda as usize;
        let w =
            ((lambda - l as f32 - BLEND_START) * (1.0 / (BLEND_END - BLEND_START))).clamp(0.0, 1.0);
        if w <= 0.0 || l + 1 >= MIP_LEVELS {
            self.bilinear(l, x, y)
        } else if w >= 1.0 {
            self.bilinear(l + 1, x, y)
        } else {
            let a = self.bilinear(l, x, y);
            let b = self.bilinear(l + 1, x, y);
            let mut out = [0.0; 4];
            for c in 0..4 {
                out[c] = a[c] + w * (b[c] - a[c]);
            }
            out
        }
    }
}

/// The process's texture tile, built on first use (about 0.1 s on two cores).
pub fn tile() -> &'static MipTile {
    static TILE: OnceLock<MipTile> = OnceLock::new();
    TILE.get_or_init(MipTile::build)
}

/// The base colour of a surface, linear RGB in [0.6, 1]: a pale, seed-dependent tint.
#[inline]
pub fn surface_tint(seed: u64) -> [f64; 3] {
    let h = hash_u64(seed ^ 0x7143_11E5_0F00_D5ED);
    let c = |shift: u32| ((h >> shift) & 0xFFFF) as f64 / 65536.0;
    [0.6 + 0.4 * c(0), 0.6 + 0.4 * c(16), 0.6 + 0.4 * c(32)]
}

/// The albedo of surface `seed` at surface-local `(u_m, v_m)`, each channel in [0, 1].
/// `footprint_m` is the size of one pixel on the surface (0 for no filtering).
#[inline]
pub fn surface_albedo(seed: u64, u_m: f64, v_m: f64, footprint_m: f64) -> [f64; 3] {
    SurfaceTexture::new(seed).albedo(u_m, v_m, footprint_m)
}

/// One surface's texture: where it reads the tile, and its tint.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceTexture {
    tile: &'static MipTile,
    /// the surface's origin in finest-level texels
    offset: [f64; 2],
    /// tint times the texel scale, per channel (the fourth lane is 0)
    tint_per_level: [f32; 4],
}

impl Default for SurfaceTexture {
    fn default() -> Self {
        Self::new(0)
    }
}

impl SurfaceTexture {
    /// The texture of surface `seed`.
    #[inline]
    pub fn new(seed: u64) -> Self {
        let h = hash_u64(seed);
        let tint = surface_tint(seed);
        let k = VALUE_RANGE / 255.0;
        Self {
            tile: tile(),
            offset: [
                (h & (TILE_TEXELS as u64 - 1)) as f64,
                ((h >> 32) & (TILE_TEXELS as u64 - 1)) as f64,
            ],
            tint_per_level: [
                tint[0] as f32 * k,
                tint[1] as f32 * k,
                tint[2] as f32 * k,
                0.0,
            ],
        }
    }

    /// The tinted, filtered value per channel (unclamped; 1 is full albedo).
    #[inline]
    fn value(&self, u_m: f64, v_m: f64, footprint_m: f64) -> [f32; 4] {
        let inv_texel = 1.0 / TEXEL_M;
        let t = self.tile.filtered(
            u_m * inv_texel + self.offset[0],
            v_m * inv_texel + self.offset[1],
            (footprint_m * inv_texel) as f32,
        );
        let k = self.tint_per_level;
        [t[0] * k[0], t[1] * k[1], t[2] * k[2], t[3] * k[3]]
    }

    /// The albedo at surface-local `(u_m, v_m)`, each channel in [0, 1]; `footprint_m` is
    /// the size of one pixel on the surface (0 or less for no filtering). Equal to
    /// [`surface_albedo`] with this texture's seed.
    #[inline]
    pub fn albedo(&self, u_m: f64, v_m: f64, footprint_m: f64) -> [f64; 3] {
        let v = self.value(u_m, v_m, footprint_m);
        [0, 1, 2].map(|c| f64::from(v[c].clamp(0.0, 1.0)))
    }

    /// The pixel colour: albedo (clamped to 1) times `light` (0..=255), rounded to RGB8.
    #[inline]
    pub fn shade(&self, u_m: f64, v_m: f64, footprint_m: f64, light: f32) -> [u8; 3] {
        let v = self.value(u_m, v_m, footprint_m);
        // the texels and the tint are >= 0, so only the top needs a clamp
        let px = v.map(|x| ((x * light).min(light) + 0.5) as u8);
        [px[0], px[1], px[2]]
    }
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
    fn values_in_range_and_continuous() {
        for fp in [0.0, 0.004, 0.03] {
            let mut prev = surface_albedo(3, -2.0, 0.3, fp);
            for i in 1..8000 {
                let x = -2.0 + i as f64 * 0.0002;
                let a = surface_albedo(3, x, 0.3, fp);
                for c in 0..3 {
                    assert!((0.0..=1.0).contains(&a[c]));
                    // a texel is 1 cm and neighbours differ by at most the value range
                    // (1.67): a 0.2 mm step changes a channel by at most 0.034
                    assert!((a[c] - prev[c]).abs() < 0.04, "jump at {x}, fp {fp}");
                }
                prev = a;
            }
        }
    }

    #[test]
    fn tile_wraps_without_a_seam() {
        // the octave sum at texel 1024 equals the one at texel 0, so the tile is periodic
        for j in [0, 17, 500, 1023] {
            let a = tile_value(0, j);
            let b = tile_value(TILE_TEXELS, j);
            let c = tile_value(j, TILE_TEXELS);
            let d = tile_value(j, 0);
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-4, "{j}");
                assert!((c[k] - d[k]).abs() < 1e-4, "{j}");
            }
        }
        // and the lookup across the tile's edge is as smooth as inside it
        let fp = 0.004;
        let edge = TILE_TEXELS as f64 * TEXEL_M;
        let s = SurfaceTexture::new(0);
        let u0 = edge - s.offset[0] * TEXEL_M;
        let a = s.albedo(u0 - 0.0005, 0.5, fp);
        let b = s.albedo(u0 + 0.0005, 0.5, fp);
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 0.06);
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
        assert!(
            mean_diff_levels > 4.0,
            "mean step {mean_diff_levels} levels"
        );
    }

    #[test]
    fn far_surfaces_are_smoother() {
        // a far surface is smoother than a near one, pixel to pixel
        let rough = |fp: f64| {
            let mut s = 0.0;
            for i in 0..1000 {
                let u = i as f64 * fp;
                let a = surface_albedo(5, u, 0.0, fp);
                let b = surface_albedo(5, u + fp, 0.0, fp);
                s += (a[0] - b[0]).abs();
            }
            s
        };
        // at one texel per pixel the texel-sized detail is filtered out ...
        assert!(
            rough(0.01) < rough(0.004),
            "{} {}",
            rough(0.01),
            rough(0.004)
        );
        // ... and at 16 texels per pixel only the coarse octaves remain
        assert!(rough(0.16) < 0.8 * rough(0.004) * 16.0);
    }

    #[test]
    fn shade_matches_albedo_times_light() {
        let s = SurfaceTexture::new(9);
        for i in 0..500 {
            let u = i as f64 * 0.0137;
            let a = s.albedo(u, 1.0 - u, 0.006);
            let px = s.shade(u, 1.0 - u, 0.006, 200.0);
            for c in 0..3 {
                let want = a[c] * 200.0;
                assert!((f64::from(px[c]) - want).abs() <= 0.51, "{u}: {px:?} {a:?}");
            }
        }
    }

    #[test]
    fn mip_levels_average_the_level_above() {
        let t = tile();
        for l in 1..MIP_LEVELS {
            let side = TILE_TEXELS >> l;
            let mean = |lv: usize, s: usize| {
                let start = LEVEL_START[lv];
                let sum: f64 = t.texels[start..start + s * s]
                    .iter()
                    .map(|p| f64::from(p[0]))
                    .sum();
                sum / (s * s) as f64
            };
            let up = mean(l - 1, side * 2);
            let here = mean(l, side);
            assert!((up - here).abs() < 0.6, "level {l}: {up} vs {here}");
        }
    }
}
