//! Procedural surface textures for the simulator.
//!
//! A SAD stereo matcher needs every surface to carry fine, non-repeating detail. Each
//! surface gets a seed; its colour at surface-local coordinates `(u_m, v_m)` (metres) is a
//! sum of octaves of colour value noise, from 40 cm cells down to 1 cm cells (about a factor of 3, then 2, apart), on a tint
//! derived from the seed. At 2-3 m a pixel of a 493 px lens covers 4-6 mm, so the 1-4 cm
//! octaves give several-pixel features in every window.
//!
//! Octaves finer than the pixel footprint alias, and aliasing differs between the left and
//! the right image, so the caller passes the footprint (metres per pixel on the surface) and
//! each octave fades to its mean as its cells shrink from 2.5 px to 1.25 px (a cheap low-pass
//! filter).
//!
//! The lattice colours come from two fixed tables (a permutation and a colour per entry, 1024
//! each, built at compile time), so a lattice lookup is two loads; each surface and octave
//! reads them at its own seed-derived offset. Each octave repeats after 1024 cells (10 m for
//! the 1 cm octave), far beyond any stereo search range.
//!
//! Everything here is a pure, allocation-free function of its arguments: the same seed and
//! point give the same colour in both cameras and in every run.
//!
//! A surface's look scales the noise around its mean by a contrast (1: this texture, 0: a
//! plain colour, the tint times the mean; [`SurfaceTexture::albedo_at_contrast`]) and may
//! replace the seed's tint ([`SurfaceTexture::with_tint`]).
//!
//! The renderer's texture pass is [`shade_rgb`]: a run of pixels to RGB bytes, eight at a
//! time in AVX2 where the CPU has it, in the same operations as
//! [`SurfaceTexture::albedo_at_contrast`] (so the bytes do not depend on the CPU).

mod batch;
pub use batch::{shade_rgb, shade_rgb_with, to_u8, Lookup, ShadeIsa};

/// Cell sizes of the octaves, metres, coarse to fine.
pub const OCTAVE_CELLS_M: [f64; 5] = [0.4, 0.12, 0.04, 0.02, 0.01];
const INV_CELLS_M: [f64; 5] = [1.0 / 0.4, 1.0 / 0.12, 1.0 / 0.04, 1.0 / 0.02, 1.0 / 0.01];
/// Sub-cell shifts per octave, so the lattice lines of different octaves never coincide
/// (with aligned lattices every octave has a line at multiples of 1.2 m, a visible grid).
const OCTAVE_SHIFTS: [[f64; 2]; 5] = [
    [0.0, 0.0],
    [0.327, 0.671],
    [0.537, 0.193],
    [0.771, 0.412],
    [0.129, 0.887],
];
/// Relative amplitude of each octave (the fine octaves carry the matching signal).
const OCTAVE_WEIGHTS: [f32; 5] = [0.6, 0.7, 0.9, 1.0, 1.0];
/// Contrast gain applied to the normalised noise (value noise is low-contrast).
const CONTRAST: f32 = 1.8;
/// Mean brightness of the noise before the tint.
pub(crate) const MEAN: f32 = 0.62;
/// Share of the noise that is common to the three channels (luminance) rather than colour.
const LUMA_SHARE: f32 = 0.6;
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

/// Size of the lattice tables (a power of two): each octave repeats after this many cells
/// (10 m for the 1 cm octave), far beyond any stereo search range.
const TABLE: usize = 1024;
const TABLE_MASK: i64 = TABLE as i64 - 1;

/// A fixed pseudo-random permutation of 0..TABLE (Fisher-Yates driven by splitmix64).
static PERM: [u16; TABLE] = make_perm();
/// A fixed pseudo-random colour per lattice hash, each channel in [0, 1) (the fourth lane is
/// padding so the channel arithmetic maps onto 4-wide vector instructions).
static LATTICE: Lattice = Lattice(make_lattice());

#[repr(align(16))]
struct Lattice([[f32; 4]; TABLE]);

/// [`PERM`] widened to i32, the layout the vector path gathers from.
static PERM32: [i32; TABLE] = {
    let mut out = [0i32; TABLE];
    let mut i = 0;
    while i < TABLE {
        out[i] = PERM[i] as i32;
        i += 1;
    }
    out
};
/// The lattice colour reached through the second permutation step, one table per channel:
/// `LATTICE_PLANES[c][j] == LATTICE[PERM[j]][c]`, so a corner is one gather per channel.
static LATTICE_PLANES: Planes = {
    let mut out = [[0.0f32; TABLE]; 3];
    let mut j = 0;
    while j < TABLE {
        let mut c = 0;
        while c < 3 {
            out[c][j] = LATTICE.0[PERM[j] as usize][c];
            c += 1;
        }
        j += 1;
    }
    Planes(out)
};

#[repr(align(32))]
struct Planes([[f32; TABLE]; 3]);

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

const fn make_lattice() -> [[f32; 4]; TABLE] {
    let mut out = [[0.0f32; 4]; TABLE];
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
            0.0,
        ];
        i += 1;
    }
    out
}

/// The lattice colour at integer cell (ix, iy) (offsets already applied).
#[inline]
fn lattice(ix: i64, iy: i64) -> [f32; 4] {
    let a = i64::from(PERM[(ix & TABLE_MASK) as usize]);
    // the mask is a no-op on permutation values; it lets the compiler drop the bounds check
    LATTICE.0[usize::from(PERM[((a ^ iy) & TABLE_MASK) as usize]) & (TABLE - 1)]
}

/// Floor to an integer without a libm call (the argument is a surface coordinate in cells,
/// far inside the i64 range; out-of-range values saturate, which is harmless here).
#[inline]
fn floor_i64(x: f64) -> (i64, f64) {
    let i = x as i64;
    let fi = i as f64;
    if fi > x {
        // saturating: below -2^63 `i` is already i64::MIN (the build with overflow checks
        // would panic on `i - 1` there)
        (i.saturating_sub(1), x - (fi - 1.0))
    } else {
        (i, x - fi)
    }
}

/// [`floor_i64`], the same for every argument, with one truncating conversion instead of
/// Rust's saturating `as` (a NaN and out-of-range check per call) where `|x| < 2^62`, which
/// covers every surface coordinate the renderer makes; the rest go the plain way.
#[inline(always)]
fn floor_i64_fast(x: f64) -> (i64, f64) {
    #[cfg(target_arch = "x86_64")]
    {
        const LIMIT: f64 = (1u64 << 62) as f64;
        if x.abs() < LIMIT {
            use std::arch::x86_64::{_mm_cvttsd_si64, _mm_set_sd};
            // SAFETY: SSE2 is part of the x86_64 baseline. In range the truncation is exact
            // and equal to `x as i64`.
            let i = unsafe { _mm_cvttsd_si64(_mm_set_sd(x)) };
            let fi = i as f64;
            return if fi > x {
                (i - 1, x - (fi - 1.0))
            } else {
                (i, x - fi)
            };
        }
    }
    floor_i64(x)
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Per-surface lattice offsets of octave `o` (`o < 7`), from two hashes of the seed.
#[inline]
fn octave_offsets(h1: u64, h2: u64, o: usize) -> (i64, i64) {
    let shift = 9 * o as u32;
    (
        ((h1 >> shift) as i64) & TABLE_MASK,
        ((h2 >> shift) as i64) & TABLE_MASK,
    )
}

/// One octave of colour value noise at `(x, y)` in cell units, for a surface whose lattice
/// is shifted by `offset`: each channel in [0, 1), bilinear between lattice colours with
/// smoothstep weights.
#[inline]
fn value_noise_offset(offset: (i64, i64), x: f64, y: f64) -> [f32; 4] {
    let (ix, fx) = floor_i64(x);
    let (iy, fy) = floor_i64(y);
    let ix = ix.wrapping_add(offset.0);
    let iy = iy.wrapping_add(offset.1);
    let sx = smooth(fx as f32);
    let sy = smooth(fy as f32);
    let c00 = lattice(ix, iy);
    let c10 = lattice(ix.wrapping_add(1), iy);
    let c01 = lattice(ix, iy.wrapping_add(1));
    let c11 = lattice(ix.wrapping_add(1), iy.wrapping_add(1));
    let mut out = [0.0; 4];
    for c in 0..4 {
        let a = c00[c] + sx * (c10[c] - c00[c]);
        let b = c01[c] + sx * (c11[c] - c01[c]);
        out[c] = a + sy * (b - a);
    }
    out
}

/// One octave of colour value noise at `(x, y)` in cell units, for `seed`: each channel in
/// [0, 1), continuous in x and y.
#[inline]
pub fn value_noise_rgb(seed: u64, x: f64, y: f64) -> [f64; 3] {
    let h1 = hash_u64(seed);
    let h2 = hash_u64(seed ^ 0x6A09_E667_F3BC_C908);
    let n = value_noise_offset(octave_offsets(h1, h2, 0), x, y);
    [f64::from(n[0]), f64::from(n[1]), f64::from(n[2])]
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

/// The per-surface part of [`surface_albedo`] (the seed's hashes and tint), computed once
/// per surface so that a per-pixel lookup only does the noise.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SurfaceTexture {
    h1: u64,
    h2: u64,
    tint: [f64; 3],
}

impl SurfaceTexture {
    /// The texture of surface `seed`.
    #[inline]
    pub fn new(seed: u64) -> Self {
        Self {
            h1: hash_u64(seed),
            h2: hash_u64(seed ^ 0x6A09_E667_F3BC_C908),
            tint: surface_tint(seed),
        }
    }

    /// The same noise on another base colour: `tint` (linear RGB, each channel in [0, 1])
    /// instead of the seed's pale one.
    #[inline]
    pub fn with_tint(mut self, tint: [f64; 3]) -> Self {
        self.tint = tint;
        self
    }

    /// The base colour (the albedo where the noise is at its mean).
    #[inline]
    pub fn tint(&self) -> [f64; 3] {
        self.tint
    }

    /// The albedo at surface-local `(u_m, v_m)`, each channel in [0, 1]; `footprint_m` is
    /// the size of one pixel on the surface (0 for no filtering). Equal to
    /// [`surface_albedo`] with this texture's seed.
    #[inline]
    pub fn albedo(&self, u_m: f64, v_m: f64, footprint_m: f64) -> [f64; 3] {
        self.albedo_at_contrast(u_m, v_m, footprint_m, 1.0)
    }

    /// [`SurfaceTexture::albedo`] with the noise term scaled by `contrast` (1: the full
    /// texture, 0: the flat tint times the mean, a plain painted surface; a zero contrast
    /// skips the octaves). The plain reference of the renderer's texture pass.
    #[inline]
    pub fn albedo_at_contrast(
        &self,
        u_m: f64,
        v_m: f64,
        footprint_m: f64,
        contrast: f32,
    ) -> [f64; 3] {
        let inv_fp = inverse_footprint(footprint_m);
        let mut acc = [0.0f32; 4];
        let octaves = if contrast == 0.0 {
            0
        } else {
            OCTAVE_CELLS_M.len()
        };
        for o in 0..octaves {
            let lod = octave_lod(o, inv_fp);
            if lod <= 0.0 {
                // finer octaves are smaller still: all absent
                break;
            }
            let inv_cell = INV_CELLS_M[o];
            let [sx, sy] = OCTAVE_SHIFTS[o];
            let n = value_noise_offset(
                octave_offsets(self.h1, self.h2, o),
                u_m * inv_cell + sx,
                v_m * inv_cell + sy,
            );
            let w = OCTAVE_WEIGHTS[o] * lod as f32;
            for c in 0..4 {
                acc[c] += w * (n[c] - 0.5);
            }
        }
        self.tinted(acc, contrast)
    }

    /// The colour of the summed octaves `acc`: luminance and colour mixed, contrast (the
    /// texture's gain times the surface's `contrast`, in f32 as the vector pass), mean and
    /// tint.
    #[inline(always)]
    fn tinted(&self, acc: [f32; 4], contrast: f32) -> [f64; 3] {
        let gain = tint_gain() * contrast;
        let luma = (acc[0] + acc[1] + acc[2]) * (1.0 / 3.0);
        let mut out = [0.0; 3];
        for c in 0..3 {
            let mixed = LUMA_SHARE * luma + (1.0 - LUMA_SHARE) * acc[c];
            let v = MEAN + gain * mixed;
            out[c] = (self.tint[c] * f64::from(v)).clamp(0.0, 1.0);
        }
        out
    }
}

/// The factor from summed octaves to brightness: the contrast over the norm of the octave
/// weights (so the sum has unit spread before the contrast).
#[inline(always)]
fn tint_gain() -> f32 {
    const NORM: f32 = {
        let mut s = 0.0;
        let mut i = 0;
        while i < OCTAVE_WEIGHTS.len() {
            s += OCTAVE_WEIGHTS[i] * OCTAVE_WEIGHTS[i];
            i += 1;
        }
        s
    };
    // sqrt is not const; the compiler folds it
    CONTRAST * (1.0 / NORM.sqrt())
}

/// 1 / footprint; a zero, negative or NaN footprint means no filtering (infinity).
#[inline(always)]
fn inverse_footprint(footprint_m: f64) -> f64 {
    if footprint_m > 0.0 {
        1.0 / footprint_m
    } else {
        f64::INFINITY
    }
}

/// How much of octave `o` is present at `inv_fp` pixels per metre (see [`lod_weight`]).
#[inline(always)]
fn octave_lod(o: usize, inv_fp: f64) -> f64 {
    let cells_per_px = OCTAVE_CELLS_M[o] * inv_fp;
    ((cells_per_px - LOD_ZERO_CELLS_PER_PX)
        * (1.0 / (LOD_FULL_CELLS_PER_PX - LOD_ZERO_CELLS_PER_PX)))
        .clamp(0.0, 1.0)
}

/// The lattice corners last read, per octave, for [`SurfaceTexture::albedo_cached`]: along a
/// row of pixels the coarse octaves stay in one cell for tens of pixels, so their four
/// lattice reads are done once per cell instead of once per pixel. A lattice colour depends
/// only on the (offset) cell, so one cache serves every surface of a row.
#[derive(Debug, Clone)]
pub struct NoiseCache {
    cells: [(i64, i64); OCTAVE_CELLS_M.len()],
    corners: [[[f32; 4]; 4]; OCTAVE_CELLS_M.len()],
}

impl Default for NoiseCache {
    fn default() -> Self {
        Self::new()
    }
}

impl NoiseCache {
    /// An empty cache (no cell can match it).
    pub fn new() -> Self {
        Self {
            cells: [(i64::MIN, i64::MIN); OCTAVE_CELLS_M.len()],
            corners: [[[0.0; 4]; 4]; OCTAVE_CELLS_M.len()],
        }
    }
}

/// `x + s * (y - z)` per lane, in the same IEEE single-precision operations (a subtract,
/// a multiply, an add) as the scalar code, so the result is bit-identical; SSE2 on x86_64,
/// where it is always present.
#[inline(always)]
fn add_scaled_diff4(x: [f32; 4], s: f32, y: [f32; 4], z: [f32; 4]) -> [f32; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            _mm_add_ps, _mm_loadu_ps, _mm_mul_ps, _mm_set1_ps, _mm_storeu_ps, _mm_sub_ps,
        };
        let mut out = [0.0f32; 4];
        // SAFETY: SSE2 is part of the x86_64 baseline; the loads and the store are of
        // four-f32 arrays that live on the stack (unaligned access is allowed).
        unsafe {
            let (vx, vy, vz) = (
                _mm_loadu_ps(x.as_ptr()),
                _mm_loadu_ps(y.as_ptr()),
                _mm_loadu_ps(z.as_ptr()),
            );
            let r = _mm_add_ps(vx, _mm_mul_ps(_mm_set1_ps(s), _mm_sub_ps(vy, vz)));
            _mm_storeu_ps(out.as_mut_ptr(), r);
        }
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut out = [0.0f32; 4];
        for c in 0..4 {
            out[c] = x[c] + s * (y[c] - z[c]);
        }
        out
    }
}

/// `a + t * (b - a)` per lane, bit-identical to the scalar code.
#[inline(always)]
fn lerp4(a: [f32; 4], b: [f32; 4], t: f32) -> [f32; 4] {
    add_scaled_diff4(a, t, b, a)
}

/// `acc + w * (n - 0.5)` per lane, bit-identical to the scalar code.
#[inline(always)]
fn accumulate4(acc: [f32; 4], n: [f32; 4], w: f32) -> [f32; 4] {
    add_scaled_diff4(acc, w, n, [0.5; 4])
}

impl SurfaceTexture {
    /// [`SurfaceTexture::albedo_at_contrast`], bit for bit, faster: the lattice corners of
    /// each octave's cell come from `cache` when the previous lookup was in the same cell,
    /// and the four-channel arithmetic runs in one vector register. The renderer's path;
    /// `albedo_at_contrast` stays as the plain reference the tests compare it with.
    #[inline]
    pub fn albedo_cached(
        &self,
        u_m: f64,
        v_m: f64,
        footprint_m: f64,
        contrast: f32,
        cache: &mut NoiseCache,
    ) -> [f64; 3] {
        let inv_fp = inverse_footprint(footprint_m);
        let mut acc = [0.0f32; 4];
        let octaves = if contrast == 0.0 {
            0
        } else {
            OCTAVE_CELLS_M.len()
        };
        for o in 0..octaves {
            let lod = octave_lod(o, inv_fp);
            if lod <= 0.0 {
                break;
            }
            let inv_cell = INV_CELLS_M[o];
            let [shx, shy] = OCTAVE_SHIFTS[o];
            let offset = octave_offsets(self.h1, self.h2, o);
            let (ix, fx) = floor_i64_fast(u_m * inv_cell + shx);
            let (iy, fy) = floor_i64_fast(v_m * inv_cell + shy);
            let ix = ix.wrapping_add(offset.0);
            let iy = iy.wrapping_add(offset.1);
            if cache.cells[o] != (ix, iy) {
                cache.cells[o] = (ix, iy);
                cache.corners[o] = [
                    lattice(ix, iy),
                    lattice(ix.wrapping_add(1), iy),
                    lattice(ix, iy.wrapping_add(1)),
                    lattice(ix.wrapping_add(1), iy.wrapping_add(1)),
                ];
            }
            let [c00, c10, c01, c11] = cache.corners[o];
            let sx = smooth(fx as f32);
            let sy = smooth(fy as f32);
            let a = lerp4(c00, c10, sx);
            let b = lerp4(c01, c11, sx);
            let n = lerp4(a, b, sy);
            acc = accumulate4(acc, n, OCTAVE_WEIGHTS[o] * lod as f32);
        }
        self.tinted(acc, contrast)
    }
}

/// A deterministic stream of numbers in [0, 1) from `seed`, for the tests.
#[cfg(test)]
pub(crate) fn unit_random(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = hash_u64(state);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn the_cached_albedo_is_the_reference_bit_for_bit() {
        // random walks along rows (the renderer's access pattern), jumps between surfaces,
        // every footprint from "no filtering" to "only the coarsest octave", and far
        // coordinates; one cache across all of it
        let mut next = unit_random(0x5EED);
        let textures: Vec<SurfaceTexture> = (0..6)
            .map(|s| {
                let t = SurfaceTexture::new(s);
                if s % 2 == 1 {
                    t.with_tint([0.3, 0.9, 0.55])
                } else {
                    t
                }
            })
            .collect();
        let mut cache = NoiseCache::new();
        let (mut u, mut v) = (0.0f64, 0.0f64);
        for i in 0..200_000 {
            if i % 640 == 0 {
                u = (next() - 0.5) * 40.0;
                v = (next() - 0.5) * 40.0;
                if i % 6400 == 0 {
                    u *= 1e4;
                }
            }
            u += next() * 0.01;
            v += (next() - 0.5) * 0.002;
            let tex = &textures[(next() * 6.0) as usize % 6];
            let footprint = match i % 7 {
                0 => 0.0,
                1 => -1.0,
                2 => f64::NAN,
                _ => next() * 0.1,
            };
            let contrast = match i % 5 {
                0 => 1.0,
                1 => 0.0,
                _ => next() as f32,
            };
            let reference = tex.albedo_at_contrast(u, v, footprint, contrast);
            let fast = tex.albedo_cached(u, v, footprint, contrast, &mut cache);
            assert_eq!(
                reference.map(f64::to_bits),
                fast.map(f64::to_bits),
                "u {u} v {v} footprint {footprint} contrast {contrast}"
            );
            if contrast == 1.0 {
                assert_eq!(
                    reference.map(f64::to_bits),
                    tex.albedo(u, v, footprint).map(f64::to_bits)
                );
            }
        }
    }

    #[test]
    fn zero_contrast_is_the_flat_tint_and_contrast_scales_the_noise() {
        let tex = SurfaceTexture::new(31).with_tint([0.8, 0.5, 0.9]);
        let flat = tex.tint().map(|t| t * f64::from(MEAN));
        let mut spread = [0.0f64; 3];
        for i in 0..2000 {
            let u = f64::from(i) * 0.0037;
            let a = tex.albedo_at_contrast(u, 0.4, 0.002, 0.0);
            for c in 0..3 {
                assert!((a[c] - flat[c]).abs() < 1e-6, "{a:?} vs {flat:?}");
            }
            let full = tex.albedo_at_contrast(u, 0.4, 0.002, 1.0);
            let half = tex.albedo_at_contrast(u, 0.4, 0.002, 0.5);
            for c in 0..3 {
                // away from the clamp, half the contrast is half the distance from the mean
                if (0.01..0.99).contains(&full[c]) {
                    let want = flat[c] + 0.5 * (full[c] - flat[c]);
                    assert!((half[c] - want).abs() < 1e-5, "{half:?} {full:?}");
                }
                spread[c] += (full[c] - flat[c]).abs();
            }
        }
        assert!(spread.iter().all(|s| *s > 20.0), "{spread:?}");
    }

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
    fn the_fast_floor_is_the_plain_one() {
        let mut state = 7u64;
        for i in 0..100_000 {
            state = hash_u64(state);
            let x = match i % 4 {
                0 => f64::from_bits(state),
                1 => ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e6,
                2 => ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 4e19,
                _ => (state % 2001) as f64 - 1000.0,
            };
            let (a, b) = (floor_i64(x), floor_i64_fast(x));
            assert_eq!((a.0, a.1.to_bits()), (b.0, b.1.to_bits()), "{x}");
        }
        for x in [
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
            -0.0,
            4.6e18,
            -4.6e18,
            9.3e18,
        ] {
            let (a, b) = (floor_i64(x), floor_i64_fast(x));
            assert_eq!((a.0, a.1.to_bits()), (b.0, b.1.to_bits()), "{x}");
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
        assert!(
            mean_diff_levels > 4.0,
            "mean step {mean_diff_levels} levels"
        );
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
