//! The renderer's texture pass: the albedo of a run of pixels (its noise term scaled by each
//! pixel's contrast), times each pixel's gain, plus each pixel's additive light, rounded to
//! RGB bytes, eight pixels at a time in AVX2 where the CPU has it.
//!
//! The vector path computes every pixel in the same IEEE operations, in the same order, as
//! [`SurfaceTexture::albedo_at_contrast`] (f64 coordinates, f32 noise, no fused
//! multiply-add) and `to_u8(albedo * gain + add)`, so its bytes equal the scalar path's bit
//! for bit; the tests compare the two on random batches. A lookup whose contrast is 0 (and
//! a group of eight that all are) skips the octaves: its albedo is the flat tint.
//! A group of eight with a coordinate beyond ±1000 km (or not finite) goes the scalar way,
//! which keeps the vector floor inside the i32 range and NaN handling in one place.
//! `FREESPACE_RENDER_ISA=portable` forces the scalar path (for comparisons).

use super::{NoiseCache, SurfaceTexture};

/// One pixel of the texture pass.
#[derive(Debug, Clone, Copy)]
pub struct Lookup<'a> {
    /// The surface's texture.
    pub tex: &'a SurfaceTexture,
    /// Surface-local texture coordinates, metres.
    pub uv_m: [f64; 2],
    /// Size of the pixel on the surface, metres (0 for no filtering).
    pub footprint_m: f64,
    /// Factor from albedo to byte value (the shading times 255).
    pub gain: f64,
    /// Factor on the texture's noise term: 1 is the full texture, 0 a flat colour.
    pub contrast: f32,
    /// Light added after the gain, byte units (a specular highlight, a reflection); 0 for
    /// none.
    pub add: f64,
}

impl Lookup<'_> {
    /// This pixel's bytes, one at a time: `albedo_cached` times the gain plus the added
    /// light, rounded.
    #[inline]
    fn shade_scalar(&self, cache: &mut NoiseCache) -> [u8; 3] {
        let albedo = self.tex.albedo_cached(
            self.uv_m[0],
            self.uv_m[1],
            self.footprint_m,
            self.contrast,
            cache,
        );
        albedo.map(|a| to_u8(a * self.gain + self.add))
    }
}

/// Clamp to [0, 255], then round half up; NaN becomes 0.
#[inline]
pub fn to_u8(x: f64) -> u8 {
    (x.clamp(0.0, 255.0) + 0.5) as u8
}

/// Which code the texture pass runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShadeIsa {
    /// One pixel at a time (every CPU).
    Portable,
    /// Eight pixels at a time (x86_64 with AVX2).
    Avx2,
}

impl ShadeIsa {
    /// The best this CPU runs, unless `FREESPACE_RENDER_ISA=portable` says otherwise.
    /// Checked once per process.
    pub fn detect() -> Self {
        static ISA: std::sync::OnceLock<ShadeIsa> = std::sync::OnceLock::new();
        *ISA.get_or_init(|| {
            let portable = std::env::var("FREESPACE_RENDER_ISA").is_ok_and(|v| v == "portable");
            if !portable && avx2_available() {
                ShadeIsa::Avx2
            } else {
                ShadeIsa::Portable
            }
        })
    }
}

fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Writes the RGB bytes of `lookups` to `out_rgb` (three bytes per lookup; the shorter of
/// the two sets the count), on the best code this CPU runs.
pub fn shade_rgb(lookups: &[Lookup<'_>], out_rgb: &mut [u8], cache: &mut NoiseCache) {
    shade_rgb_with(ShadeIsa::detect(), lookups, out_rgb, cache);
}

/// [`shade_rgb`] on the given code path; `Avx2` on a CPU without it runs the portable code.
pub fn shade_rgb_with(
    isa: ShadeIsa,
    lookups: &[Lookup<'_>],
    out_rgb: &mut [u8],
    cache: &mut NoiseCache,
) {
    let n = lookups.len().min(out_rgb.len() / 3);
    let (lookups, out_rgb) = (&lookups[..n], &mut out_rgb[..3 * n]);
    #[cfg(target_arch = "x86_64")]
    if isa == ShadeIsa::Avx2 && avx2_available() {
        let mut groups = lookups.chunks_exact(8);
        let mut outs = out_rgb.chunks_exact_mut(24);
        for (group, out) in (&mut groups).zip(&mut outs) {
            // SAFETY: AVX2 is present (checked just above).
            let done = unsafe { avx2::shade8(group, out) };
            if !done {
                shade_scalar(group, out, cache);
            }
        }
        shade_scalar(groups.remainder(), outs.into_remainder(), cache);
        return;
    }
    let _ = isa;
    shade_scalar(lookups, out_rgb, cache);
}

fn shade_scalar(lookups: &[Lookup<'_>], out_rgb: &mut [u8], cache: &mut NoiseCache) {
    for (px, l) in out_rgb.chunks_exact_mut(3).zip(lookups) {
        px.copy_from_slice(&l.shade_scalar(cache));
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::super::{
        lattice, octave_offsets, tint_gain, Lookup, INV_CELLS_M, LATTICE_PLANES,
        LOD_FULL_CELLS_PER_PX, LOD_ZERO_CELLS_PER_PX, LUMA_SHARE, MEAN, OCTAVE_CELLS_M,
        OCTAVE_SHIFTS, OCTAVE_WEIGHTS, PERM32, TABLE,
    };

    /// Coordinates beyond this (metres) go the scalar way: the finest octave's cell index
    /// stays far inside the i32 range.
    const RANGE_M: f64 = 1.0e6;
    const OCTAVES: usize = OCTAVE_CELLS_M.len();

    /// Eight f64 lanes as two halves.
    #[derive(Clone, Copy)]
    struct D8(__m256d, __m256d);

    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn load8(a: &[f64; 8]) -> D8 {
        // SAFETY (caller): AVX is present; the pointers are of eight-f64 arrays.
        unsafe {
            D8(
                _mm256_loadu_pd(a.as_ptr()),
                _mm256_loadu_pd(a.as_ptr().add(4)),
            )
        }
    }

    /// The two f64 halves as eight f32 (round to nearest, as `as f32`).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn to_f32(x: D8) -> __m256 {
        _mm256_set_m128(_mm256_cvtpd_ps(x.1), _mm256_cvtpd_ps(x.0))
    }

    /// The two f64 halves (integer-valued, inside the i32 range) as eight i32.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn to_i32(x: D8) -> __m256i {
        _mm256_set_m128i(_mm256_cvtpd_epi32(x.1), _mm256_cvtpd_epi32(x.0))
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn lerp(a: __m256, b: __m256, t: __m256) -> __m256 {
        _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)))
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn smooth(t: __m256) -> __m256 {
        let three = _mm256_set1_ps(3.0);
        let two = _mm256_set1_ps(2.0);
        _mm256_mul_ps(
            _mm256_mul_ps(t, t),
            _mm256_sub_ps(three, _mm256_mul_ps(two, t)),
        )
    }

    /// `table[idx]` per lane; every index is masked to the table.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn gather_i32(table: &[i32; TABLE], idx: __m256i) -> __m256i {
        let idx = _mm256_and_si256(idx, _mm256_set1_epi32(TABLE as i32 - 1));
        // SAFETY: AVX2 is enabled; every index is in 0..TABLE (masked above).
        unsafe { _mm256_i32gather_epi32::<4>(table.as_ptr(), idx) }
    }

    /// `table[idx]` per lane, for indices already in 0..TABLE (permutation values).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn gather_f32(table: &[f32; TABLE], idx: __m256i) -> __m256 {
        // SAFETY: AVX2 is enabled; the indices are permutation values, all in 0..TABLE.
        unsafe { _mm256_i32gather_ps::<4>(table.as_ptr(), idx) }
    }

    /// Floor of `x` and the fraction `x - floor(x)`, per lane (exact for |x| < 2^52, equal
    /// to the scalar `floor_i64_fast`).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn floor_frac(x: D8) -> (D8, D8) {
        let f = D8(_mm256_floor_pd(x.0), _mm256_floor_pd(x.1));
        (f, D8(_mm256_sub_pd(x.0, f.0), _mm256_sub_pd(x.1, f.1)))
    }

    /// `x * a + b` per lane in two operations (no fusing, as the scalar code).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mul_add(x: D8, a: f64, b: f64) -> D8 {
        let (a, b) = (_mm256_set1_pd(a), _mm256_set1_pd(b));
        D8(
            _mm256_add_pd(_mm256_mul_pd(x.0, a), b),
            _mm256_add_pd(_mm256_mul_pd(x.1, a), b),
        )
    }

    /// `clamp(x, lo, hi)` per lane, for non-NaN `x` (as `f64::clamp`).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn clamp(x: __m256d, lo: f64, hi: f64) -> __m256d {
        _mm256_min_pd(_mm256_max_pd(x, _mm256_set1_pd(lo)), _mm256_set1_pd(hi))
    }

    /// The corners of every lane's cell by gathering: the lattice colour of cell (x, y) is
    /// `LATTICE_PLANES[c][(PERM[x] ^ y) & mask]` (see `lattice`).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn gathered_corners(ix: __m256i, iy: __m256i) -> [[__m256; 4]; 3] {
        let one = _mm256_set1_epi32(1);
        let mask = _mm256_set1_epi32(TABLE as i32 - 1);
        let ix1 = _mm256_add_epi32(ix, one);
        let iy1 = _mm256_add_epi32(iy, one);
        let a0 = gather_i32(&PERM32, ix);
        let a1 = gather_i32(&PERM32, ix1);
        let j = [
            _mm256_and_si256(_mm256_xor_si256(a0, iy), mask),
            _mm256_and_si256(_mm256_xor_si256(a1, iy), mask),
            _mm256_and_si256(_mm256_xor_si256(a0, iy1), mask),
            _mm256_and_si256(_mm256_xor_si256(a1, iy1), mask),
        ];
        let mut out = [[_mm256_setzero_ps(); 4]; 3];
        for (plane, out) in LATTICE_PLANES.0.iter().zip(&mut out) {
            for (o, &j) in out.iter_mut().zip(&j) {
                *o = gather_f32(plane, j);
            }
        }
        out
    }

    /// The smallest of the eight lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn min_lane(x: __m256i) -> i32 {
        let m = _mm256_min_epi32(x, _mm256_permute2x128_si256::<1>(x, x));
        let m = _mm256_min_epi32(m, _mm256_shuffle_epi32::<0b01_00_11_10>(m));
        let m = _mm256_min_epi32(m, _mm256_shuffle_epi32::<0b10_11_00_01>(m));
        _mm256_cvtsi256_si32(m)
    }

    /// The corners without gathers when every lane's cell is within one cell of the
    /// smallest in x and in y (a coarse octave across eight neighbouring pixels): the 3 x 3
    /// lattice colours around the smallest cell are read once and each lane picks its four.
    /// None when the lanes spread wider.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn near_corners(ix: __m256i, iy: __m256i) -> Option<[[__m256; 4]; 3]> {
        let (x0, y0) = (min_lane(ix), min_lane(iy));
        let dx = _mm256_sub_epi32(ix, _mm256_set1_epi32(x0));
        let dy = _mm256_sub_epi32(iy, _mm256_set1_epi32(y0));
        let not_01 = _mm256_set1_epi32(!1);
        if _mm256_testz_si256(_mm256_or_si256(dx, dy), not_01) == 0 {
            return None;
        }
        let (x0, y0) = (i64::from(x0), i64::from(y0));
        let mut out = [[_mm256_setzero_ps(); 4]; 3];
        if _mm256_testz_si256(_mm256_or_si256(dx, dy), _mm256_set1_epi32(-1)) != 0 {
            // one cell for all eight: its four corners, broadcast
            let g = [
                lattice(x0, y0),
                lattice(x0 + 1, y0),
                lattice(x0, y0 + 1),
                lattice(x0 + 1, y0 + 1),
            ];
            for (c, out) in out.iter_mut().enumerate() {
                for (o, g) in out.iter_mut().zip(&g) {
                    *o = _mm256_set1_ps(g[c]);
                }
            }
            return Some(out);
        }
        let one = _mm256_set1_epi32(1);
        let mx = _mm256_castsi256_ps(_mm256_cmpeq_epi32(dx, one));
        let my = _mm256_castsi256_ps(_mm256_cmpeq_epi32(dy, one));
        let mut g = [[[0.0f32; 4]; 3]; 3];
        for (i, col) in (0i64..).zip(&mut g) {
            for (j, c) in (0i64..).zip(col) {
                *c = lattice(x0 + i, y0 + j);
            }
        }
        for (c, out) in out.iter_mut().enumerate() {
            for (k, o) in out.iter_mut().enumerate() {
                // corner k of the lane's cell: (k & 1, k >> 1) from it
                let (i, j) = (k & 1, k >> 1);
                let r0 = _mm256_blendv_ps(
                    _mm256_set1_ps(g[i][j][c]),
                    _mm256_set1_ps(g[i + 1][j][c]),
                    mx,
                );
                let r1 = _mm256_blendv_ps(
                    _mm256_set1_ps(g[i][j + 1][c]),
                    _mm256_set1_ps(g[i + 1][j + 1][c]),
                    mx,
                );
                *o = _mm256_blendv_ps(r0, r1, my);
            }
        }
        Some(out)
    }

    /// 1 / footprint per lane, infinity (no filtering) where it is not positive or NaN (as
    /// `inverse_footprint`).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn inv_footprint(f: __m256d) -> __m256d {
        let positive = _mm256_cmp_pd::<_CMP_GT_OQ>(f, _mm256_setzero_pd());
        let inv = _mm256_div_pd(_mm256_set1_pd(1.0), f);
        _mm256_blendv_pd(_mm256_set1_pd(f64::INFINITY), inv, positive)
    }

    /// `to_u8(albedo * gain + add)` per lane, as i32.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn byte(albedo: __m256d, gain: __m256d, add: __m256d) -> __m128i {
        let x = clamp(_mm256_add_pd(_mm256_mul_pd(albedo, gain), add), 0.0, 255.0);
        _mm256_cvttpd_epi32(_mm256_add_pd(x, _mm256_set1_pd(0.5)))
    }

    /// Shades eight lookups into 24 bytes, bit for bit as the scalar path. Returns false,
    /// writing nothing, when a coordinate is not finite or beyond `RANGE_M`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn shade8(group: &[Lookup<'_>], out: &mut [u8]) -> bool {
        if group.len() != 8 || out.len() != 24 {
            return false;
        }
        let mut u = [0.0f64; 8];
        let mut v = [0.0f64; 8];
        let mut fp = [0.0f64; 8];
        let mut gain = [0.0f64; 8];
        let mut add = [0.0f64; 8];
        let mut contrast = [0.0f32; 8];
        let mut tint = [[0.0f64; 8]; 3];
        let mut off = [[[0i32; 8]; 2]; OCTAVES];
        let first = group[0].tex;
        let same = group.iter().all(|l| std::ptr::eq(l.tex, first));
        for (k, l) in group.iter().enumerate() {
            let [lu, lv] = l.uv_m;
            if !(lu.abs() < RANGE_M && lv.abs() < RANGE_M) {
                return false;
            }
            u[k] = lu;
            v[k] = lv;
            fp[k] = l.footprint_m;
            gain[k] = l.gain;
            add[k] = l.add;
            contrast[k] = l.contrast;
            for (c, t) in tint.iter_mut().enumerate() {
                t[k] = l.tex.tint[c];
            }
        }
        // each lane's lattice offsets per octave (below TABLE: exact in i32); one surface
        // for all eight, the usual case, computes them once
        let lanes: &[Lookup<'_>] = if same { &group[..1] } else { group };
        for (k, l) in lanes.iter().enumerate() {
            for (o, lane_off) in off.iter_mut().enumerate() {
                let (ox, oy) = octave_offsets(l.tex.h1, l.tex.h2, o);
                let (ox, oy) = (ox as i32, oy as i32);
                if same {
                    *lane_off = [[ox; 8], [oy; 8]];
                } else {
                    lane_off[0][k] = ox;
                    lane_off[1][k] = oy;
                }
            }
        }
        // a plain group (every contrast 0, as in the scalar path) skips the octaves
        let octaves = if contrast.iter().all(|&c| c == 0.0) {
            0
        } else {
            OCTAVES
        };
        // SAFETY: AVX2 is enabled; the loads are of eight-f64 arrays on the stack.
        let (u, v, fp, gain, add) =
            unsafe { (load8(&u), load8(&v), load8(&fp), load8(&gain), load8(&add)) };
        // SAFETY: AVX is enabled; the load is of an eight-f32 array on the stack.
        let contrast = unsafe { _mm256_loadu_ps(contrast.as_ptr()) };
        let zero = _mm256_setzero_pd();
        // 1 / footprint, infinity (no filtering) where the footprint is not positive
        let inv_fp = D8(inv_footprint(fp.0), inv_footprint(fp.1));
        let mut acc = [_mm256_setzero_ps(); 3];
        let half = _mm256_set1_ps(0.5);
        for o in 0..octaves {
            // level of detail, as `octave_lod`: (cells - zero) * (1 / (full - zero)),
            // clamped; 0 where the scalar loop stops (every later octave is 0 as well, its
            // cells being smaller), which adds nothing here
            let cells = D8(
                _mm256_mul_pd(_mm256_set1_pd(OCTAVE_CELLS_M[o]), inv_fp.0),
                _mm256_mul_pd(_mm256_set1_pd(OCTAVE_CELLS_M[o]), inv_fp.1),
            );
            let scale = _mm256_set1_pd(1.0 / (LOD_FULL_CELLS_PER_PX - LOD_ZERO_CELLS_PER_PX));
            let zc = _mm256_set1_pd(LOD_ZERO_CELLS_PER_PX);
            let lod = D8(
                clamp(_mm256_mul_pd(_mm256_sub_pd(cells.0, zc), scale), 0.0, 1.0),
                clamp(_mm256_mul_pd(_mm256_sub_pd(cells.1, zc), scale), 0.0, 1.0),
            );
            let present = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(lod.0, zero))
                | _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(lod.1, zero));
            if present == 0 {
                break;
            }
            let [shx, shy] = OCTAVE_SHIFTS[o];
            let (flx, fx) = floor_frac(mul_add(u, INV_CELLS_M[o], shx));
            let (fly, fy) = floor_frac(mul_add(v, INV_CELLS_M[o], shy));
            let [ox, oy] = &off[o];
            // SAFETY: AVX is enabled; the loads are of eight-i32 arrays on the stack.
            let (ox, oy) = unsafe {
                (
                    _mm256_loadu_si256(ox.as_ptr().cast()),
                    _mm256_loadu_si256(oy.as_ptr().cast()),
                )
            };
            let ix = _mm256_add_epi32(to_i32(flx), ox);
            let iy = _mm256_add_epi32(to_i32(fly), oy);
            // the corners of each lane's cell, [channel][c00, c10, c01, c11]
            let corners = if same {
                near_corners(ix, iy).unwrap_or_else(|| gathered_corners(ix, iy))
            } else {
                gathered_corners(ix, iy)
            };
            let sx = smooth(to_f32(fx));
            let sy = smooth(to_f32(fy));
            let w = _mm256_mul_ps(_mm256_set1_ps(OCTAVE_WEIGHTS[o]), to_f32(lod));
            for (acc, [c00, c10, c01, c11]) in acc.iter_mut().zip(corners) {
                let a = lerp(c00, c10, sx);
                let b = lerp(c01, c11, sx);
                let n = lerp(a, b, sy);
                *acc = _mm256_add_ps(*acc, _mm256_mul_ps(w, _mm256_sub_ps(n, half)));
            }
        }
        // `SurfaceTexture::tinted`, then the gain, the added light and the rounding of `to_u8`
        let luma = _mm256_mul_ps(
            _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), acc[2]),
            _mm256_set1_ps(1.0 / 3.0),
        );
        let luma_part = _mm256_mul_ps(_mm256_set1_ps(LUMA_SHARE), luma);
        let k = _mm256_mul_ps(_mm256_set1_ps(tint_gain()), contrast);
        let mut bytes = [[0i32; 8]; 3];
        for c in 0..3 {
            let mixed = _mm256_add_ps(
                luma_part,
                _mm256_mul_ps(_mm256_set1_ps(1.0 - LUMA_SHARE), acc[c]),
            );
            let value = _mm256_add_ps(_mm256_set1_ps(MEAN), _mm256_mul_ps(k, mixed));
            let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(value));
            let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(value));
            // SAFETY: AVX is enabled; the loads are of eight-f64 arrays on the stack.
            let t = unsafe { load8(&tint[c]) };
            let albedo = D8(
                clamp(_mm256_mul_pd(t.0, lo), 0.0, 1.0),
                clamp(_mm256_mul_pd(t.1, hi), 0.0, 1.0),
            );
            let b = _mm256_set_m128i(byte(albedo.1, gain.1, add.1), byte(albedo.0, gain.0, add.0));
            // SAFETY: AVX is enabled; the store is to an eight-i32 array on the stack.
            unsafe { _mm256_storeu_si256(bytes[c].as_mut_ptr().cast(), b) };
        }
        for (k, px) in out.chunks_exact_mut(3).enumerate() {
            for c in 0..3 {
                // in 0..=255 after the clamp
                px[c] = bytes[c][k] as u8;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::super::unit_random;
    use super::*;

    /// Random batches in the renderer's access patterns (runs along a surface, jumps, mixed
    /// surfaces in one group) and every odd case: footprints zero, negative, NaN, infinite
    /// and huge; coordinates far, beyond the vector range, infinite and NaN; gains negative,
    /// infinite and NaN; contrasts 1, 0 (whole groups and single lanes) and between;
    /// seed tints and overridden ones; added light zero, positive, negative, huge and NaN.
    #[test]
    fn the_vector_pass_is_the_portable_one_byte_for_byte() {
        let mut next = unit_random(0xBA7C);
        let textures: Vec<SurfaceTexture> = (0..5)
            .map(|s| {
                let t = SurfaceTexture::new(s * 77);
                if s >= 3 {
                    t.with_tint([0.2 * s as f64 - 0.4, 0.95, 0.05])
                } else {
                    t
                }
            })
            .collect();
        let mut vector_cache = NoiseCache::new();
        let mut portable_cache = NoiseCache::new();
        let mut groups_checked = 0;
        for batch in 0..4000 {
            let n = 1 + (next() * 70.0) as usize;
            let (mut u, mut v) = ((next() - 0.5) * 30.0, (next() - 0.5) * 30.0);
            if batch % 50 == 0 {
                u *= 1e5; // past the vector range for some lanes
            }
            let step = next() * 0.02;
            let base_fp = next() * 0.03;
            let mixed = batch % 3 == 0;
            // per batch: the full texture (today's look), plain groups, or per-lane mixes
            let contrast_mode = batch % 4;
            let add_mode = batch % 5;
            let lookups: Vec<Lookup<'_>> = (0..n)
                .map(|k| {
                    u += step;
                    v += (next() - 0.5) * 0.004;
                    let tex = if mixed {
                        &textures[(next() * 5.0) as usize % 5]
                    } else {
                        &textures[batch % 5]
                    };
                    let footprint_m = match (batch + k) % 29 {
                        0 => 0.0,
                        1 => -0.01,
                        2 => f64::NAN,
                        3 => f64::INFINITY,
                        4 => 1e9,
                        _ => base_fp * (0.5 + next()),
                    };
                    let gain = match (batch * 7 + k) % 31 {
                        0 => -5.0,
                        1 => f64::INFINITY,
                        2 => f64::NAN,
                        3 => 1e6,
                        _ => 100.0 + next() * 200.0,
                    };
                    let uv_m = match (batch * 3 + k) % 97 {
                        0 => [f64::NAN, v],
                        1 => [u, f64::INFINITY],
                        2 => [-u * 1e12, v],
                        _ => [u, v],
                    };
                    let contrast = match contrast_mode {
                        0 => 1.0,
                        1 => 0.0,
                        2 => next() as f32,
                        _ => [0.0, 1.0, 0.05, next() as f32][(next() * 4.0) as usize % 4],
                    };
                    let add = match (add_mode, (batch + 3 * k) % 23) {
                        (0, _) => 0.0,
                        (_, 0) => f64::NAN,
                        (_, 1) => -40.0,
                        (_, 2) => 1e7,
                        _ => next() * 120.0,
                    };
                    Lookup {
                        tex,
                        uv_m,
                        footprint_m,
                        gain,
                        contrast,
                        add,
                    }
                })
                .collect();
            let mut vector = vec![0u8; 3 * n];
            let mut portable = vec![1u8; 3 * n];
            shade_rgb_with(ShadeIsa::Avx2, &lookups, &mut vector, &mut vector_cache);
            shade_rgb_with(
                ShadeIsa::Portable,
                &lookups,
                &mut portable,
                &mut portable_cache,
            );
            for (k, (a, b)) in vector.chunks(3).zip(portable.chunks(3)).enumerate() {
                assert_eq!(a, b, "batch {batch} pixel {k}: {:?}", lookups[k]);
            }
            groups_checked += n / 8;
        }
        assert!(groups_checked > 10_000, "{groups_checked}");
    }

    #[test]
    fn the_bytes_are_the_reference_albedo_times_the_gain() {
        let tex = SurfaceTexture::new(9);
        let lookups: Vec<Lookup<'_>> = (0..40)
            .map(|k| Lookup {
                tex: &tex,
                uv_m: [0.3 + f64::from(k) * 0.004, -1.2],
                footprint_m: 0.004,
                gain: 230.0,
                contrast: [1.0, 0.3, 0.0][k as usize % 3],
                add: f64::from(k % 4) * 7.5,
            })
            .collect();
        let mut out = vec![0u8; 3 * lookups.len()];
        shade_rgb(&lookups, &mut out, &mut NoiseCache::new());
        for (l, px) in lookups.iter().zip(out.chunks(3)) {
            let want = tex
                .albedo_at_contrast(l.uv_m[0], l.uv_m[1], l.footprint_m, l.contrast)
                .map(|a| to_u8(a * 230.0 + l.add));
            assert_eq!(px, want);
        }
        // a short output buffer sets the count; the rest is untouched
        let mut short = vec![7u8; 10];
        shade_rgb(&lookups, &mut short, &mut NoiseCache::new());
        assert_eq!(short[..9], out[..9]);
        assert_eq!(short[9], 7);
    }

    #[test]
    fn nan_and_out_of_range_become_bytes_not_panics() {
        assert_eq!(to_u8(f64::NAN), 0);
        assert_eq!(to_u8(-3.0), 0);
        assert_eq!(to_u8(1e300), 255);
        assert_eq!(to_u8(127.5), 128);
    }
}
