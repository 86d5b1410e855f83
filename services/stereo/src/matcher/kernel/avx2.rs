//! Hand-written AVX2 kernel for `u16` costs: [`band_fused`], a whole band with the
//! column-sum update fused into the row step, the AVX2 counterpart of
//! [`super::avx512::band_fused`] (same semantics, the fast == reference tests hold both).
//!
//! AVX2 has neither mask registers nor masked loads of 16-bit lanes, so this kernel pads
//! instead of masking: 16 lanes per vector, `NV` vectors per pixel (`NV * 16 >= nd`, see
//! [`super::fused_lanes`]), the column sums stored with a stride of `NV * 16` lanes and the
//! reversed right planes with a stride `rs >= w + dmin + NV * 16` (zeros past `w`), so every
//! load and store is a whole vector inside its slice. The padding lanes (`>= nd`) hold
//! costs of the zero padding, never read: before the minimum every lane past the valid
//! ones reads `u16::MAX`, as in the AVX-512 kernel.

use std::arch::x86_64::*;

use super::{Band, Ctx};

/// Lanes of one vector.
const L: usize = 16;

/// Lowest u16 of the 16 lanes in lane 0 of the result (`phminposuw`).
#[inline]
#[target_feature(enable = "avx2,sse4.1")]
fn hmin_pos(v: __m256i) -> __m128i {
    let m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    _mm_minpos_epu16(m)
}

/// Lowest u16 of the 16 lanes.
#[inline]
#[target_feature(enable = "avx2,sse4.1")]
fn hmin(v: __m256i) -> u16 {
    (_mm_cvtsi128_si32(hmin_pos(v)) & 0xFFFF) as u16
}

/// One bit per lane of two 0 / -1 lane vectors: bit `i` is lane `i` of `a`, bit `16 + i`
/// lane `i` of `b`.
#[inline]
#[target_feature(enable = "avx2")]
fn mask32(a: __m256i, b: __m256i) -> u32 {
    // packs: quads [a 0..8, b 0..8, a 8..16, b 8..16]; the permute puts them in lane order
    let p = _mm256_packs_epi16(a, b);
    _mm256_movemask_epi8(_mm256_permute4x64_epi64::<0xD8>(p)) as u32
}

/// `a` one lane up: lane 0 from lane 15 of `below`, lane `i` from lane `i - 1` of `a`.
#[inline]
#[target_feature(enable = "avx2")]
fn shift_up(below: __m256i, a: __m256i) -> __m256i {
    // t = [below's upper half, a's lower half]
    let t = _mm256_permute2x128_si256::<0x21>(below, a);
    _mm256_alignr_epi8::<14>(a, t)
}

/// Window sums in u32 (`[lanes 0..8, lanes 8..16]`) narrowed with unsigned saturation to
/// u16 (the sums are never negative, so the signed-input pack saturates the same way).
#[inline]
#[target_feature(enable = "avx2")]
fn narrow_sat(lo: __m256i, hi: __m256i) -> __m256i {
    // packus: quads [lo 0..4, hi 0..4, lo 4..8, hi 4..8] → lane order
    _mm256_permute4x64_epi64::<0xD8>(_mm256_packus_epi32(lo, hi))
}

/// The lanes of `v` as values (a spill; read a few lanes once per pixel).
#[inline]
#[target_feature(enable = "avx2")]
fn spill<const NV: usize>(v: &[__m256i; NV]) -> [[u16; L]; NV] {
    let mut buf = [[0u16; L]; NV];
    for (b, vj) in buf.iter_mut().zip(v) {
        // SAFETY: b is 16 u16 = 32 bytes, an unaligned store of one vector
        unsafe { _mm256_storeu_si256(b.as_mut_ptr().cast(), *vj) };
    }
    buf
}

/// The first lane of `v` equal to its minimum `cbest` (broadcast in `bc`), or `None` when
/// the uniqueness check (`uniq` = 1 - ratio) drops the pixel. `idx[j]` holds the lane
/// numbers `16 j + i`.
#[inline]
#[target_feature(enable = "avx2,sse4.1")]
fn first_min_unique<const NV: usize>(
    v: &[__m256i; NV],
    idx: &[__m256i; NV],
    bc: __m256i,
    cbest: u16,
    uniq: Option<f32>,
) -> Option<usize> {
    let all = _mm256_set1_epi16(-1);
    let mut eq = [_mm256_setzero_si256(); NV];
    for (e, vj) in eq.iter_mut().zip(v) {
        *e = _mm256_cmpeq_epi16(*vj, bc);
    }
    let mut ls = 0usize;
    for (j, e) in eq.iter().enumerate() {
        let bits = _mm256_movemask_epi8(*e) as u32;
        if bits != 0 {
            // two mask bits per 16-bit lane
            ls = j * L + (bits.trailing_zeros() / 2) as usize;
            break;
        }
    }
    if uniq == Some(1.0) {
        // ratio 0: dropped iff an equal lane lies above ls + 1 (ls is the first equal
        // lane). A minimum of u16::MAX means c2 = u16::MAX, which the general rule keeps.
        if cbest != u16::MAX {
            let above = _mm256_set1_epi16((ls + 1) as i16);
            let mut tie = _mm256_setzero_si256();
            for (e, ij) in eq.iter().zip(idx) {
                tie = _mm256_or_si256(tie, _mm256_and_si256(*e, _mm256_cmpgt_epi16(*ij, above)));
            }
            if _mm256_testz_si256(tie, tie) == 0 {
                return None;
            }
        }
    } else if let Some(factor) = uniq {
        // the lowest cost over the lanes with |l - ls| > 1
        let lsv = _mm256_set1_epi16(ls as i16);
        let two = _mm256_set1_epi16(2);
        let mut m2 = all;
        for (vj, ij) in v.iter().zip(idx) {
            let near = _mm256_cmpgt_epi16(two, _mm256_abs_epi16(_mm256_sub_epi16(*ij, lsv)));
            m2 = _mm256_min_epu16(m2, _mm256_or_si256(*vj, near));
        }
        let c2 = hmin(m2);
        if c2 != u16::MAX && f32::from(cbest) >= factor * f32::from(c2) {
            return None;
        }
    }
    Some(ls)
}

/// Read-only view of the planes for the fused kernel, with the lengths its unchecked loads
/// were checked against.
struct Planes {
    fl: *const u8,
    fr: *const u8,
    w: usize,
    rs: usize,
    dmin: usize,
}

/// `|a - b|` of bytes.
#[inline]
#[target_feature(enable = "avx2")]
fn absdiff8(a: __m256i, b: __m256i) -> __m256i {
    _mm256_or_si256(_mm256_subs_epu8(a, b), _mm256_subs_epu8(b, a))
}

/// `|a - b|` of bytes, 128 bits.
#[inline]
#[target_feature(enable = "avx2")]
fn absdiff8x(a: __m128i, b: __m128i) -> __m128i {
    _mm_or_si128(_mm_subs_epu8(a, b), _mm_subs_epu8(b, a))
}

/// The pixel cost of left pixel `x` on row `r` for every lane, `NV` u16 vectors: the byte
/// absolute differences of planes 0..3 summed in u8 (each plane <= 85 by the fused
/// kernel's precondition), widened, plus plane 3 (pre-scaled by its weight, <= 255).
///
/// # Safety
/// `r` is a row of the planes, `x < w`, the planes hold `C` planes of at least `r + 1`
/// rows with strides `w` (left) and `rs >= w + dmin + 16 NV` (right).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn pixel_cost<const NV: usize, const C: usize>(
    p: &Planes,
    r: usize,
    x: usize,
    o: &mut [__m256i; NV],
) {
    let k = p.w - 1 - x + p.dmin;
    for q in 0..NV.div_ceil(2) {
        // SAFETY (every load): row r of plane c, bytes k + 32 q .. k + 32 q + 32 (or + 16)
        // <= k + 16 NV <= rs, by the caller's contract
        let left = |c: usize| unsafe { *p.fl.add((r * C + c) * p.w + x) as i8 };
        let right = |c: usize| unsafe { p.fr.add((r * C + c) * p.rs + k + 32 * q) };
        if 2 * q + 1 < NV {
            let mut acc = _mm256_setzero_si256();
            for c in 0..C.min(3) {
                let b = unsafe { _mm256_loadu_si256(right(c).cast()) };
                acc = _mm256_add_epi8(acc, absdiff8(_mm256_set1_epi8(left(c)), b));
            }
            let mut lo = _mm256_cvtepu8_epi16(_mm256_castsi256_si128(acc));
            let mut hi = _mm256_cvtepu8_epi16(_mm256_extracti128_si256::<1>(acc));
            if C == 4 {
                let b = unsafe { _mm256_loadu_si256(right(3).cast()) };
                let d = absdiff8(_mm256_set1_epi8(left(3)), b);
                lo = _mm256_add_epi16(lo, _mm256_cvtepu8_epi16(_mm256_castsi256_si128(d)));
                hi = _mm256_add_epi16(hi, _mm256_cvtepu8_epi16(_mm256_extracti128_si256::<1>(d)));
            }
            o[2 * q] = lo;
            o[2 * q + 1] = hi;
        } else {
            // the last 16 lanes of an odd NV
            let mut acc = _mm_setzero_si128();
            for c in 0..C.min(3) {
                let b = unsafe { _mm_loadu_si128(right(c).cast()) };
                acc = _mm_add_epi8(acc, absdiff8x(_mm_set1_epi8(left(c)), b));
            }
            let mut lo = _mm256_cvtepu8_epi16(acc);
            if C == 4 {
                let b = unsafe { _mm_loadu_si128(right(3).cast()) };
                let d = absdiff8x(_mm_set1_epi8(left(3)), b);
                lo = _mm256_add_epi16(lo, _mm256_cvtepu8_epi16(d));
            }
            o[2 * q] = lo;
        }
    }
}

/// The change of the pixel cost of left pixel `x` from row `rsub` to row `ra` for every
/// lane, `NV` i16 vectors, for one plane (`C = 1`) whose values are at most 127: both
/// absolute differences are <= 127, so their difference is exact in an i8 and only it is
/// widened (sign-extended).
///
/// # Safety
/// As [`pixel_cost`] for both rows, with one plane.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn pixel_delta1<const NV: usize>(
    p: &Planes,
    ra: usize,
    rsub: usize,
    x: usize,
    o: &mut [__m256i; NV],
) {
    let k = p.w - 1 - x + p.dmin;
    for q in 0..NV.div_ceil(2) {
        // SAFETY: as in pixel_cost, by the caller's contract
        let (la, ls) = unsafe {
            (
                *p.fl.add(ra * p.w + x) as i8,
                *p.fl.add(rsub * p.w + x) as i8,
            )
        };
        let (pa, ps) = unsafe {
            (
                p.fr.add(ra * p.rs + k + 32 * q),
                p.fr.add(rsub * p.rs + k + 32 * q),
            )
        };
        if 2 * q + 1 < NV {
            let (b, d) = unsafe { (_mm256_loadu_si256(pa.cast()), _mm256_loadu_si256(ps.cast())) };
            let add = absdiff8(_mm256_set1_epi8(la), b);
            let sub = absdiff8(_mm256_set1_epi8(ls), d);
            let delta = _mm256_sub_epi8(add, sub);
            o[2 * q] = _mm256_cvtepi8_epi16(_mm256_castsi256_si128(delta));
            o[2 * q + 1] = _mm256_cvtepi8_epi16(_mm256_extracti128_si256::<1>(delta));
        } else {
            let (b, d) = unsafe { (_mm_loadu_si128(pa.cast()), _mm_loadu_si128(ps.cast())) };
            let add = absdiff8x(_mm_set1_epi8(la), b);
            let sub = absdiff8x(_mm_set1_epi8(ls), d);
            o[2 * q] = _mm256_cvtepi8_epi16(_mm_sub_epi8(add, sub));
        }
    }
}

/// The whole band with the column-sum update fused into the row step: column `x + m` of
/// the new row is updated (`+ cost(row y + m) - cost(row y - m - 1)`) right before the
/// window sum takes it in, so every column is loaded and stored once per row and the
/// window's columns stay in L1. Column sums are u16 (exact: `M * max pixel cost < 2^15`
/// by the caller's choice); window sums are u16 (`WIDE = false`, exact) or u32 narrowed
/// with saturation to u16 (`WIDE = true`, the saturated cost of the definition).
///
/// Preconditions (checked by the caller, [`super::fused_kind`]): AVX2, `NV * 16 >= nd`,
/// the column sums' stride `NV * 16` and `rs >= w + dmin + NV * 16`, `C == ctx.g.c`,
/// planes 0..3 <= 85 and plane 3 pre-scaled <= 255. A violated bound gives no estimates.
#[target_feature(enable = "avx2,sse4.1,bmi1,bmi2")]
pub(super) fn band_fused<const NV: usize, const C: usize, const WIDE: bool>(
    ctx: &Ctx<'_>,
    band: &mut Band<u16>,
    out: &mut [f32],
) {
    let g = ctx.g;
    let (w, h, m, nd, dmin, rs) = (g.w, g.h, g.m, g.nd, g.dmin, g.rs);
    let (y0, y1) = (band.y0, band.y1);
    // the column sums' stride, lanes
    let ndp = NV * L;
    if g.cs != ndp
        || nd > ndp
        || band.colsum.len() < w * ndp
        || band.right_disp.len() < rs
        || rs < w + dmin + ndp
        || band.dint.len() < w
        || band.gcol.len() < w
        || band.snum.len() < w
        || band.sden.len() < w
        || out.len() < (y1 - y0) * w
        || ctx.dvals.len() < nd
        || ctx.fl.len() < h * C * w
        || ctx.fr.len() < h * C * rs
        || ctx.grad.len() < h * w
        || g.c != C
        || y1 > h
        || NV > 16
    {
        out.fill(f32::INFINITY);
        return;
    }
    let delta8 = C == 1 && ctx.plane_max <= 127;
    let planes = Planes {
        fl: ctx.fl.as_ptr(),
        fr: ctx.fr.as_ptr(),
        w,
        rs,
        dmin,
    };
    let Band {
        colsum,
        right_disp,
        dint,
        gcol,
        snum,
        sden,
        ..
    } = band;
    let cs = colsum.as_mut_ptr();
    // SAFETY (every column load/store): x < w, lanes < ndp, colsum.len() >= w * ndp
    macro_rules! load_col {
        ($x:expr) => {{
            let mut v = [_mm256_setzero_si256(); NV];
            for (j, vj) in v.iter_mut().enumerate() {
                *vj = unsafe { _mm256_loadu_si256(cs.add($x * ndp + j * L).cast()) };
            }
            v
        }};
    }
    macro_rules! store_col {
        ($x:expr, $v:expr) => {{
            for (j, vj) in $v.iter().enumerate() {
                unsafe { _mm256_storeu_si256(cs.add($x * ndp + j * L).cast(), *vj) };
            }
        }};
    }
    let all = _mm256_set1_epi16(-1);
    // lane numbers, the disparities (padding lanes: u16::MAX, never stored as a winner) and
    // the lanes past nd
    let mut idx = [_mm256_setzero_si256(); NV];
    let mut dv = [all; NV];
    let mut pad = [_mm256_setzero_si256(); NV];
    {
        let mut ib = [[0u16; L]; NV];
        let mut db = [[u16::MAX; L]; NV];
        for l in 0..ndp {
            ib[l / L][l % L] = l as u16;
            if l < nd {
                db[l / L][l % L] = ctx.dvals[l];
            }
        }
        for j in 0..NV {
            // SAFETY: 16 u16 = one vector each
            unsafe {
                idx[j] = _mm256_loadu_si256(ib[j].as_ptr().cast());
                dv[j] = _mm256_loadu_si256(db[j].as_ptr().cast());
            }
            pad[j] = _mm256_cmpgt_epi16(idx[j], _mm256_set1_epi16(nd as i16 - 1));
        }
    }
    let padded = nd < ndp;
    let clamp_row = |y: isize| y.clamp(0, h as isize - 1) as usize;
    let mi = m as isize;
    // initial column sums for row y0
    gcol.fill(0);
    let mut pc = [_mm256_setzero_si256(); NV];
    for x in 0..w {
        let mut acc = [_mm256_setzero_si256(); NV];
        for j in -mi..=mi {
            let r = clamp_row(y0 as isize + j);
            // SAFETY: r < h, x < w; the plane lengths were checked
            unsafe { pixel_cost::<NV, C>(&planes, r, x, &mut pc) };
            for (a, p) in acc.iter_mut().zip(&pc) {
                *a = _mm256_add_epi16(*a, *p);
            }
        }
        store_col!(x, acc);
    }
    if ctx.texture.is_some() {
        for j in -mi..=mi {
            let r = clamp_row(y0 as isize + j);
            for (s, &v) in gcol.iter_mut().zip(&ctx.grad[r * w..(r + 1) * w]) {
                *s += u32::from(v);
            }
        }
    }
    // `tsum < ceil(limit)` <=> `tsum as f32 < limit` for integer tsum < 2^24 and limit >= 0
    let tlimit = ctx.texture.map_or(0, |limit| limit.ceil() as u32);
    let lr_int = ctx.lr.map_or(u32::MAX, super::lr_limit_int);
    for y in y0..y1 {
        let ra = clamp_row(y as isize + mi);
        let rsub = clamp_row(y as isize - mi - 1);
        let upd = y > y0 && ra != rsub;
        if upd && ctx.texture.is_some() {
            let add = &ctx.grad[ra * w..(ra + 1) * w];
            let sub = &ctx.grad[rsub * w..(rsub + 1) * w];
            for ((s, &a), &b) in gcol.iter_mut().zip(add).zip(sub) {
                *s = *s + u32::from(a) - u32::from(b);
            }
        }
        // next column still to update on this row
        let mut next = if upd { 0usize } else { w };
        let (mut pa, mut ps) = ([_mm256_setzero_si256(); NV], [_mm256_setzero_si256(); NV]);
        // column xc of this row: updated (once, in increasing order) or loaded
        macro_rules! get_col {
            ($xc:expr) => {{
                let xc: usize = $xc;
                if xc >= next {
                    let mut v = [_mm256_setzero_si256(); NV];
                    while next <= xc {
                        v = load_col!(next);
                        if delta8 {
                            // SAFETY: ra, rsub < h, next < w; one plane <= 127 (delta8)
                            unsafe { pixel_delta1::<NV>(&planes, ra, rsub, next, &mut pa) };
                            for (vj, a) in v.iter_mut().zip(&pa) {
                                *vj = _mm256_add_epi16(*vj, *a);
                            }
                        } else {
                            // SAFETY: ra, rsub < h, next < w
                            unsafe {
                                pixel_cost::<NV, C>(&planes, ra, next, &mut pa);
                                pixel_cost::<NV, C>(&planes, rsub, next, &mut ps);
                            }
                            for ((vj, a), s) in v.iter_mut().zip(&pa).zip(&ps) {
                                *vj = _mm256_sub_epi16(_mm256_add_epi16(*vj, *a), *s);
                            }
                        }
                        store_col!(next, v);
                        next += 1;
                    }
                    v
                } else {
                    load_col!(xc)
                }
            }};
        }
        right_disp.fill(u16::MAX);
        // the right view's running winner in registers: lane l holds the best cost (and
        // its disparity) so far of right pixel x_r = x - dmin - l
        let mut rb = [all; NV];
        let mut rd = [all; NV];
        let mut bx = [_mm256_setzero_si256(); NV];
        let mut bw = [[_mm256_setzero_si256(); 2]; NV];
        let mut tsum: u32 = 0;
        for i in 0..=2 * m {
            let xc = i.saturating_sub(m).min(w - 1);
            let c = get_col!(xc);
            for j in 0..NV {
                if WIDE {
                    bw[j][0] = _mm256_add_epi32(
                        bw[j][0],
                        _mm256_cvtepu16_epi32(_mm256_castsi256_si128(c[j])),
                    );
                    bw[j][1] = _mm256_add_epi32(
                        bw[j][1],
                        _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(c[j])),
                    );
                } else {
                    bx[j] = _mm256_add_epi16(bx[j], c[j]);
                }
            }
            tsum += gcol[xc];
        }
        let row_border = ctx.baseline && (y < m || y + m >= h);
        let orow = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        // One pixel; `inner`: its window and its whole search range lie inside the image
        // (no clamp, every lane < nd valid), the tests for them folded away.
        macro_rules! pixel {
            ($x:expr, $inner:literal) => {{
                let x: usize = $x;
                let inner: bool = $inner;
                if inner || x > 0 {
                    let xa = if inner { x + m } else { (x + m).min(w - 1) };
                    let xs = if inner {
                        x - m - 1
                    } else {
                        x.saturating_sub(m + 1)
                    };
                    if inner || xa != xs {
                        let ca = get_col!(xa);
                        let cs_ = load_col!(xs);
                        for j in 0..NV {
                            if WIDE {
                                // |difference| < 2^15: exact in i16
                                let d = _mm256_sub_epi16(ca[j], cs_[j]);
                                bw[j][0] = _mm256_add_epi32(
                                    bw[j][0],
                                    _mm256_cvtepi16_epi32(_mm256_castsi256_si128(d)),
                                );
                                bw[j][1] = _mm256_add_epi32(
                                    bw[j][1],
                                    _mm256_cvtepi16_epi32(_mm256_extracti128_si256::<1>(d)),
                                );
                            } else {
                                bx[j] = _mm256_sub_epi16(_mm256_add_epi16(bx[j], ca[j]), cs_[j]);
                            }
                        }
                        tsum = tsum + gcol[xa] - gcol[xs];
                    }
                }
                if WIDE {
                    for j in 0..NV {
                        bx[j] = narrow_sat(bw[j][0], bw[j][1]);
                    }
                }
                dint[x] = -1;
                orow[x] = f32::INFINITY;
                if !inner && x < m + dmin {
                    continue;
                }
                let nvalid = if inner {
                    nd
                } else {
                    (x - m - dmin + 1).min(nd)
                };
                // lanes past nvalid (and past nd) read as u16::MAX
                let mut v = bx;
                if !inner && nvalid < nd {
                    let last = _mm256_set1_epi16(nvalid as i16 - 1);
                    for j in 0..NV {
                        v[j] = _mm256_or_si256(bx[j], _mm256_cmpgt_epi16(idx[j], last));
                    }
                } else if padded {
                    for j in 0..NV {
                        v[j] = _mm256_or_si256(bx[j], pad[j]);
                    }
                }
                if ctx.lr.is_some() {
                    // one lane up: lane l now stands for x_r = x - dmin - l (lane 0 is new,
                    // the lane shifted out was final and is in right_disp already)
                    for j in (0..NV).rev() {
                        let (pb, pd) = if j == 0 {
                            (all, all)
                        } else {
                            (rb[j - 1], rd[j - 1])
                        };
                        rb[j] = shift_up(pb, rb[j]);
                        rd[j] = shift_up(pd, rd[j]);
                    }
                    let k = w - 1 - x + dmin;
                    for j in 0..NV {
                        // strictly better: the minimum changed (lanes reading u16::MAX never
                        // are, so the padding lanes keep the winner shifted up into them)
                        let nr = _mm256_min_epu16(v[j], rb[j]);
                        let same = _mm256_cmpeq_epi16(nr, rb[j]);
                        rd[j] = _mm256_blendv_epi8(dv[j], rd[j], same);
                        rb[j] = nr;
                        // the last pixel to store an x_r stores its final winner (lanes of
                        // x_r < m were never updated and hold u16::MAX, the fill);
                        // SAFETY: k + j * L + 16 <= k + ndp <= rs (checked above)
                        unsafe {
                            _mm256_storeu_si256(
                                right_disp.as_mut_ptr().add(k + j * L).cast(),
                                rd[j],
                            );
                        }
                    }
                }
                if row_border || (!inner && ctx.baseline && x + m >= w) {
                    continue;
                }
                if tsum < tlimit {
                    continue;
                }
                let mut mn = v[0];
                for vj in v.iter().skip(1) {
                    mn = _mm256_min_epu16(mn, *vj);
                }
                let pmin = hmin_pos(mn);
                let cbest = (_mm_cvtsi128_si32(pmin) & 0xFFFF) as u16;
                let bc = _mm256_broadcastw_epi16(pmin);
                if NV <= 4 && ctx.uniq.is_none_or(|u| u == 1.0) {
                    // up to 64 lanes: no branch on the costs (a mispredicted branch here
                    // waits for the whole per-pixel chain)
                    let zero = _mm256_setzero_si256();
                    let eq = |j: usize| {
                        if j < NV {
                            _mm256_cmpeq_epi16(v[j], bc)
                        } else {
                            zero
                        }
                    };
                    let mut e64 = u64::from(mask32(eq(0), eq(1)));
                    if NV > 2 {
                        e64 |= u64::from(mask32(eq(2), eq(3))) << 32;
                    }
                    // the first equal lane (there is one: cbest is a lane's value)
                    let ls = (e64.trailing_zeros() as usize).min(NV * L - 1);
                    // uniqueness at ratio 0: dropped iff an equal lane lies above ls + 1
                    let keep_below = 1u64.checked_shl(ls as u32 + 2).map_or(u64::MAX, |b| b - 1);
                    let tie = ctx.uniq.is_some() && cbest != u16::MAX && e64 & !keep_below != 0;
                    let (mut num, mut den) = (0i32, 0i32);
                    if ctx.subpixel {
                        // neighbours ls -/+ 1 (clamped into the lanes; unused when outside)
                        let lanes = spill(&v);
                        let lo = ls.saturating_sub(1);
                        let hi = (ls + 1).min(NV * L - 1);
                        let cm = i32::from(lanes[lo / L][lo % L]);
                        let cp = i32::from(lanes[hi / L][hi % L]);
                        let inside = i32::from(ls >= 1 && ls + 1 < nvalid);
                        num = (cm - cp) * inside;
                        den = 2 * (cm + cp - 2 * i32::from(cbest)) * inside;
                    }
                    snum[x] = num;
                    sden[x] = den;
                    // -1 when dropped, else the disparity
                    let keep = i32::from(!tie);
                    dint[x] = keep * ((dmin + ls) as i32 + 1) - 1;
                    continue;
                }
                let Some(ls) = first_min_unique(&v, &idx, bc, cbest, ctx.uniq) else {
                    continue;
                };
                let (mut num, mut den) = (0i32, 0i32);
                if ctx.subpixel && ls >= 1 && ls + 1 < nvalid {
                    let lanes = spill(&v);
                    let cm = i32::from(lanes[(ls - 1) / L][(ls - 1) % L]);
                    let cp = i32::from(lanes[(ls + 1) / L][(ls + 1) % L]);
                    num = cm - cp;
                    den = 2 * (cm + cp - 2 * i32::from(cbest));
                }
                snum[x] = num;
                sden[x] = den;
                dint[x] = (dmin + ls) as i32;
            }};
        }
        // x in [a, b) is inner: x > m (no clamp of the leaving column), x + m < w (nor of
        // the entering one) and x - m - dmin + 1 >= nd (every lane valid)
        let a = (m + 1).max(m + dmin + nd - 1).min(w);
        let b = w.saturating_sub(m).clamp(a, w);
        for x in 0..a {
            pixel!(x, false);
        }
        for x in a..b {
            pixel!(x, true);
        }
        for x in b..w {
            pixel!(x, false);
        }
        for (((o, &d), &nu), &de) in orow
            .iter_mut()
            .zip(dint.iter())
            .zip(snum.iter())
            .zip(sden.iter())
        {
            if d >= 0 {
                let f = if de > 0 { nu as f32 / de as f32 } else { 0.0 };
                *o = d as f32 + f;
            }
        }
        if ctx.lr.is_some() {
            lr_check_row(&dint[..w], &right_disp[..rs], orow, lr_int);
        }
    }
}

/// The left-right check of one row: pixel `x` with `d = dint[x] >= 0` is dropped
/// (`orow[x] = +inf`) when the right view's winner `d_R` at `x - d` (stored at
/// `right_disp[w - 1 - (x - d)]`, `u16::MAX` = none) is none or `|d - d_R| > lr_int`; a
/// pixel with `d > x` (never from the kernel) is left as it is.
fn lr_check_row(dint: &[i32], right_disp: &[u16], orow: &mut [f32], lr_int: u32) {
    let w = dint.len();
    for (x, (&d, o)) in dint.iter().zip(orow.iter_mut()).enumerate() {
        if d < 0 || d as usize > x {
            continue;
        }
        let Some(&dr) = right_disp.get(w - 1 - (x - d as usize)) else {
            continue;
        };
        if dr == u16::MAX || d.abs_diff(i32::from(dr)) > lr_int {
            *o = f32::INFINITY;
        }
    }
}
