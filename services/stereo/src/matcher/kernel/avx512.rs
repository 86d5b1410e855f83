//! Hand-written AVX-512 (F/BW) kernels for `u16` costs:
//! - [`row_u16`], one row step: the window-sum update, the right-view minimum, the argmin,
//!   the second best for uniqueness and the subpixel neighbours in one pass over the d
//!   lanes, 32 lanes per vector, `NV` vectors per pixel (`NV = ceil(nd / 32)`), kept in
//!   registers across x;
//! - [`band_fused`], a whole band with the column-sum update fused into the row step (the
//!   path of every default and grey configuration), and its left-right check 16 pixels a
//!   step (`lr_check_row`, a gather).
//!
//! Same semantics as the portable [`super::row`]; the fast == reference tests hold both.

use std::arch::x86_64::*;

use super::{Band, Ctx};

/// Lanes of one vector.
const L: usize = 32;

/// Mask of the first `n` (clamped to 0..=32) lanes.
#[inline(always)]
fn first_lanes(n: isize) -> u32 {
    if n <= 0 {
        0
    } else if n >= L as isize {
        u32::MAX
    } else {
        (1u32 << n) - 1
    }
}

/// Lowest u16 over the 32 lanes.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,sse4.1")]
fn hmin(v: __m512i) -> u16 {
    (_mm_cvtsi128_si32(hmin_pos(v)) & 0xFFFF) as u16
}

/// The `phminposuw` of the 32 lanes: the lowest u16 in lane 0 (and its position among the
/// last 8 in lane 1).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,sse4.1")]
fn hmin_pos(v: __m512i) -> __m128i {
    let lo = _mm512_castsi512_si256(v);
    let hi = _mm512_extracti64x4_epi64::<1>(v);
    let a = _mm256_min_epu16(lo, hi);
    let b = _mm_min_epu16(_mm256_castsi256_si128(a), _mm256_extracti128_si256::<1>(a));
    _mm_minpos_epu16(b)
}

/// The first lane of `v` equal to its minimum `cbest` (broadcast in `bc`), or `None` when
/// the uniqueness check (`uniq` = 1 - ratio) drops the pixel.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,sse4.1")]
fn first_min_unique<const NV: usize>(
    v: &[__m512i; NV],
    bc: __m512i,
    cbest: u16,
    uniq: Option<f32>,
) -> Option<usize> {
    let all = _mm512_set1_epi16(-1);
    let mut eq = [0u32; NV];
    for (e, vj) in eq.iter_mut().zip(v) {
        *e = _mm512_cmpeq_epu16_mask(*vj, bc);
    }
    let mut ls = 0usize;
    for (j, &e) in eq.iter().enumerate() {
        if e != 0 {
            ls = j * L + e.trailing_zeros() as usize;
            break;
        }
    }
    if uniq == Some(1.0) {
        // ratio 0: dropped iff some lane with |l - ls| > 1 ties with the minimum, i.e.
        // an equal lane above ls + 1 (ls is the first equal lane). A minimum of u16::MAX
        // means c2 = u16::MAX, which the general rule keeps.
        if cbest != u16::MAX {
            let mut tie = 0u32;
            for (j, &e) in eq.iter().enumerate() {
                let t = ls as isize + 2 - (j * L) as isize;
                tie |= e & !first_lanes(t);
            }
            if tie != 0 {
                return None;
            }
        }
    } else if let Some(factor) = uniq {
        let mut m2 = all;
        for (j, vj) in v.iter().enumerate() {
            // lanes ls - 1 ..= ls + 1 of this vector
            let sh = ls as isize + 1 - (j * L) as isize;
            let ex = if (0..(L as isize + 2)).contains(&sh) {
                ((0b111u64 << sh) >> 2) as u32
            } else {
                0
            };
            m2 = _mm512_min_epu16(m2, _mm512_mask_mov_epi16(*vj, ex, all));
        }
        let c2 = hmin(m2);
        if c2 != u16::MAX && f32::from(cbest) >= factor * f32::from(c2) {
            return None;
        }
    }
    Some(ls)
}

/// Lane `i` of `v` (u16), by a register permute: a spill and scalar reload stalls on store
/// forwarding.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2")]
fn lane_u16<const NV: usize>(v: &[__m512i; NV], i: usize) -> i32 {
    let idx = _mm512_set1_epi16((i % L) as i16);
    let p = _mm512_permutexvar_epi16(idx, v[i / L]);
    _mm_cvtsi128_si32(_mm512_castsi512_si128(p)) & 0xFFFF
}

/// One output row for `u16` costs with `NV` vectors per pixel. Only called when AVX-512
/// F/BW/VL were detected and `NV == ceil(nd / 32)`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,sse4.1,bmi1,bmi2")]
pub(super) fn row_u16<const NV: usize>(
    ctx: &Ctx<'_>,
    band: &mut Band<u16>,
    y: usize,
    out: &mut [f32],
) {
    let g = ctx.g;
    let (w, h, m, nd, dmin) = (g.w, g.h, g.m, g.nd, g.dmin);
    // bounds the unchecked accesses below rely on
    if band.colsum.len() < w * nd
        || band.right_cost.len() < g.rs
        || band.right_disp.len() < g.rs
        || g.rs < w + dmin + nd
        || band.dint.len() < w
        || band.gcol.len() < w
        || band.snum.len() < w
        || band.sden.len() < w
        || out.len() < w
        || ctx.dvals.len() < nd
        || NV * L < nd
    {
        return super::row(ctx, band, y, out);
    }
    let Band {
        colsum,
        right_cost,
        right_disp,
        dint,
        gcol,
        snum,
        sden,
        ..
    } = band;
    let mut nd_mask = [0u32; NV];
    for (j, mk) in nd_mask.iter_mut().enumerate() {
        *mk = first_lanes(nd as isize - (j * L) as isize);
    }
    let cs = colsum.as_ptr();
    // SAFETY (for every masked load/store below): the pointer is `base + offset` with
    // `offset < len` of the slice whenever the mask is non-zero, and only the lanes inside
    // the slice are enabled; masked-off lanes are not accessed.
    macro_rules! load_col {
        ($x:expr, $j:expr) => {
            unsafe { _mm512_maskz_loadu_epi16(nd_mask[$j], cs.add($x * nd + $j * L).cast()) }
        };
    }
    let mut dv = [_mm512_setzero_si512(); NV];
    for (j, d) in dv.iter_mut().enumerate() {
        // SAFETY: as above, dvals.len() >= nd
        *d = unsafe { _mm512_maskz_loadu_epi16(nd_mask[j], ctx.dvals.as_ptr().add(j * L).cast()) };
    }
    let all = _mm512_set1_epi16(-1);
    right_cost.fill(u16::MAX);
    right_disp.fill(u16::MAX);
    let mut bx: [__m512i; NV] = [_mm512_setzero_si512(); NV];
    let mut tsum: u32 = 0;
    for i in 0..=2 * m {
        let xc = i.saturating_sub(m).min(w - 1);
        for (j, b) in bx.iter_mut().enumerate() {
            *b = _mm512_add_epi16(*b, load_col!(xc, j));
        }
        tsum += gcol[xc];
    }
    let row_border = ctx.baseline && (y < m || y + m >= h);
    for x in 0..w {
        if x > 0 {
            let xa = (x + m).min(w - 1);
            let xs = x.saturating_sub(m + 1);
            if xa != xs {
                for (j, b) in bx.iter_mut().enumerate() {
                    *b = _mm512_sub_epi16(_mm512_add_epi16(*b, load_col!(xa, j)), load_col!(xs, j));
                }
                tsum = tsum + gcol[xa] - gcol[xs];
            }
        }
        dint[x] = -1;
        out[x] = f32::INFINITY;
        if x < m + dmin {
            continue;
        }
        let nvalid = (x - m - dmin + 1).min(nd);
        let mut vm = [0u32; NV];
        // invalid lanes read as u16::MAX (they sort after every valid lane on ties)
        let mut v = [all; NV];
        for j in 0..NV {
            vm[j] = first_lanes(nvalid as isize - (j * L) as isize);
            v[j] = _mm512_mask_mov_epi16(all, vm[j], bx[j]);
        }
        if ctx.lr.is_some() {
            let k = w - 1 - x + dmin;
            for j in 0..NV {
                if vm[j] == 0 {
                    break;
                }
                // SAFETY: k + j * L + lanes < k + nvalid <= rs (checked above)
                unsafe {
                    let pc = right_cost.as_mut_ptr().add(k + j * L);
                    let pd = right_disp.as_mut_ptr().add(k + j * L);
                    let rc = _mm512_maskz_loadu_epi16(vm[j], pc.cast());
                    let better = _mm512_mask_cmplt_epu16_mask(vm[j], v[j], rc);
                    _mm512_mask_storeu_epi16(pc.cast(), better, v[j]);
                    _mm512_mask_storeu_epi16(pd.cast(), better, dv[j]);
                }
            }
        }
        if row_border || (ctx.baseline && x + m >= w) {
            continue;
        }
        if let Some(limit) = ctx.texture {
            if (tsum as f32) < limit {
                continue;
            }
        }
        let mut mn = v[0];
        for vj in v.iter().skip(1) {
            mn = _mm512_min_epu16(mn, *vj);
        }
        let cbest = hmin(mn);
        let bc = _mm512_set1_epi16(cbest as i16);
        let Some(ls) = first_min_unique(&v, bc, cbest, ctx.uniq) else {
            continue;
        };
        // the parabola is evaluated after the row (vectorised, off the per-pixel chain)
        let (mut num, mut den) = (0i32, 0i32);
        if ctx.subpixel && ls >= 1 && ls + 1 < nvalid {
            let (cm, cp) = (lane_u16(&v, ls - 1), lane_u16(&v, ls + 1));
            num = cm - cp;
            den = 2 * (cm + cp - 2 * i32::from(cbest));
        }
        snum[x] = num;
        sden[x] = den;
        dint[x] = (dmin + ls) as i32;
    }
    // as super::parabola: the costs are < 2^16, so num and den are exact in i32 and f32
    for (((o, &d), &nu), &de) in out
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
    if let Some(max_diff) = ctx.lr {
        for x in 0..w {
            let d = dint[x];
            if d < 0 {
                continue;
            }
            let k = w - 1 - (x - d as usize);
            let dr = right_disp[k];
            if dr == u16::MAX || (d - i32::from(dr)).unsigned_abs() as f32 > max_diff {
                out[x] = f32::INFINITY;
            }
        }
    }
}

/// Mask of the first `n` (clamped to 0..=64) byte lanes.
#[inline(always)]
fn first_lanes64(n: isize) -> u64 {
    if n <= 0 {
        0
    } else if n >= 64 {
        u64::MAX
    } else {
        (1u64 << n) - 1
    }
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

/// The pixel cost of left pixel `x` on row `r` for every lane, `NV` u16 vectors: the byte
/// absolute differences of planes 0..3 summed in u8 (each plane <= 85 by the fused
/// kernel's precondition), widened, plus plane 3 (pre-scaled by its weight, <= 255).
///
/// # Safety
/// `r` is a row of the planes, `x < w`, the planes hold `C` planes of at least `r + 1`
/// rows with strides `w` (left) and `rs >= w + dmin + nd` (right), and `m64[q]` enables
/// only lanes `< nd - 64 q`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2")]
unsafe fn pixel_cost<const NV: usize, const C: usize>(
    p: &Planes,
    m64: &[u64; 4],
    r: usize,
    x: usize,
    o: &mut [__m512i; NV],
) {
    let k = p.w - 1 - x + p.dmin;
    for q in 0..NV.div_ceil(2) {
        let mut acc = _mm512_setzero_si512();
        for c in 0..C.min(3) {
            // SAFETY: by the caller's contract
            let (a, b) = unsafe {
                let a = _mm512_set1_epi8(*p.fl.add((r * C + c) * p.w + x) as i8);
                let b = _mm512_maskz_loadu_epi8(
                    m64[q],
                    p.fr.add((r * C + c) * p.rs + k + 64 * q).cast(),
                );
                (a, b)
            };
            let d = _mm512_or_si512(_mm512_subs_epu8(a, b), _mm512_subs_epu8(b, a));
            acc = _mm512_add_epi8(acc, d);
        }
        let mut lo = _mm512_cvtepu8_epi16(_mm512_castsi512_si256(acc));
        let mut hi = _mm512_cvtepu8_epi16(_mm512_extracti64x4_epi64::<1>(acc));
        if C == 4 {
            // SAFETY: as above
            let (a, b) = unsafe {
                let a = _mm512_set1_epi8(*p.fl.add((r * C + 3) * p.w + x) as i8);
                let b = _mm512_maskz_loadu_epi8(
                    m64[q],
                    p.fr.add((r * C + 3) * p.rs + k + 64 * q).cast(),
                );
                (a, b)
            };
            let d = _mm512_or_si512(_mm512_subs_epu8(a, b), _mm512_subs_epu8(b, a));
            lo = _mm512_add_epi16(lo, _mm512_cvtepu8_epi16(_mm512_castsi512_si256(d)));
            hi = _mm512_add_epi16(hi, _mm512_cvtepu8_epi16(_mm512_extracti64x4_epi64::<1>(d)));
        }
        o[2 * q] = lo;
        if 2 * q + 1 < NV {
            o[2 * q + 1] = hi;
        }
    }
}

/// The change of the pixel cost of left pixel `x` from row `rsub` to row `ra` for every
/// lane, `NV` i16 vectors, for one plane (`C = 1`) whose values are at most 127: both
/// absolute differences are <= 127, so their difference is exact in an i8 and only it is
/// widened (sign-extended), once instead of both costs.
///
/// # Safety
/// As [`pixel_cost`] for both rows, with one plane.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2")]
unsafe fn pixel_delta1<const NV: usize>(
    p: &Planes,
    m64: &[u64; 4],
    ra: usize,
    rsub: usize,
    x: usize,
    o: &mut [__m512i; NV],
) {
    let k = p.w - 1 - x + p.dmin;
    for q in 0..NV.div_ceil(2) {
        // SAFETY: by the caller's contract
        let (a, b, c, d) = unsafe {
            (
                _mm512_set1_epi8(*p.fl.add(ra * p.w + x) as i8),
                _mm512_maskz_loadu_epi8(m64[q], p.fr.add(ra * p.rs + k + 64 * q).cast()),
                _mm512_set1_epi8(*p.fl.add(rsub * p.w + x) as i8),
                _mm512_maskz_loadu_epi8(m64[q], p.fr.add(rsub * p.rs + k + 64 * q).cast()),
            )
        };
        let add = _mm512_or_si512(_mm512_subs_epu8(a, b), _mm512_subs_epu8(b, a));
        let sub = _mm512_or_si512(_mm512_subs_epu8(c, d), _mm512_subs_epu8(d, c));
        let delta = _mm512_sub_epi8(add, sub);
        o[2 * q] = _mm512_cvtepi8_epi16(_mm512_castsi512_si256(delta));
        if 2 * q + 1 < NV {
            o[2 * q + 1] = _mm512_cvtepi8_epi16(_mm512_extracti64x4_epi64::<1>(delta));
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
/// Preconditions (checked by the caller, [`super::fused_kind`]): AVX-512 F/BW/VL,
/// `NV * 32 >= nd`, `C == ctx.g.c`, planes 0..3 <= 85 and plane 3 pre-scaled <= 255.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,sse4.1,bmi1,bmi2")]
pub(super) fn band_fused<const NV: usize, const C: usize, const WIDE: bool>(
    ctx: &Ctx<'_>,
    band: &mut Band<u16>,
    out: &mut [f32],
) {
    let g = ctx.g;
    let (w, h, m, nd, dmin, rs) = (g.w, g.h, g.m, g.nd, g.dmin, g.rs);
    let (y0, y1) = (band.y0, band.y1);
    // bounds the unchecked accesses below rely on; by construction they always hold, and
    // a violation gives no estimates rather than an unchecked access
    if band.colsum.len() < w * nd
        || band.right_cost.len() < rs
        || band.right_disp.len() < rs
        || rs < w + dmin + nd
        || band.dint.len() < w
        || band.gcol.len() < w
        || band.snum.len() < w
        || band.sden.len() < w
        || out.len() < (y1 - y0) * w
        || ctx.dvals.len() < nd
        || ctx.fl.len() < h * C * w
        || ctx.fr.len() < h * C * rs
        || ctx.grad.len() < h * w
        || NV * L < nd
        || g.c != C
        || y1 > h
        || NV > 8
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
    let mut m64 = [0u64; 4];
    for (q, mk) in m64.iter_mut().enumerate() {
        *mk = first_lanes64(nd as isize - (64 * q) as isize);
    }
    let mut nd_mask = [0u32; NV];
    for (j, mk) in nd_mask.iter_mut().enumerate() {
        *mk = first_lanes(nd as isize - (j * L) as isize);
    }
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
    // SAFETY (every masked column load/store): x < w, lanes < nd, colsum.len() >= w * nd
    macro_rules! load_col {
        ($x:expr) => {{
            let mut v = [_mm512_setzero_si512(); NV];
            for (j, vj) in v.iter_mut().enumerate() {
                *vj =
                    unsafe { _mm512_maskz_loadu_epi16(nd_mask[j], cs.add($x * nd + j * L).cast()) };
            }
            v
        }};
    }
    macro_rules! store_col {
        ($x:expr, $v:expr) => {{
            for (j, vj) in $v.iter().enumerate() {
                unsafe {
                    _mm512_mask_storeu_epi16(cs.add($x * nd + j * L).cast(), nd_mask[j], *vj)
                };
            }
        }};
    }
    let mut dv = [_mm512_setzero_si512(); NV];
    for (j, d) in dv.iter_mut().enumerate() {
        // SAFETY: dvals.len() >= nd
        *d = unsafe { _mm512_maskz_loadu_epi16(nd_mask[j], ctx.dvals.as_ptr().add(j * L).cast()) };
    }
    let all = _mm512_set1_epi16(-1);
    // two-source lane shift by one: lane 0 from lane 31 of the lower vector, lane i from
    // lane i - 1 of this one
    let shift_up = _mm512_set_epi16(
        62, 61, 60, 59, 58, 57, 56, 55, 54, 53, 52, 51, 50, 49, 48, 47, 46, 45, 44, 43, 42, 41, 40,
        39, 38, 37, 36, 35, 34, 33, 32, 31,
    );
    let clamp_row = |y: isize| y.clamp(0, h as isize - 1) as usize;
    let mi = m as isize;
    // initial column sums for row y0
    gcol.fill(0);
    let mut pc = [_mm512_setzero_si512(); NV];
    for x in 0..w {
        let mut acc = [_mm512_setzero_si512(); NV];
        for j in -mi..=mi {
            let r = clamp_row(y0 as isize + j);
            // SAFETY: r < h, x < w; the plane lengths were checked
            unsafe { pixel_cost::<NV, C>(&planes, &m64, r, x, &mut pc) };
            for (a, p) in acc.iter_mut().zip(&pc) {
                *a = _mm512_add_epi16(*a, *p);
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
    let row_border_any = ctx.baseline;
    // `tsum < ceil(limit)` <=> `tsum as f32 < limit` for integer tsum < 2^24 (the window
    // sum of the gradient is at most 21^2 * 765) and limit >= 0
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
        let (mut pa, mut ps) = ([_mm512_setzero_si512(); NV], [_mm512_setzero_si512(); NV]);
        // column xc of this row: updated (once, in increasing order) or loaded
        macro_rules! get_col {
            ($xc:expr) => {{
                let xc: usize = $xc;
                if xc >= next {
                    let mut v = [_mm512_setzero_si512(); NV];
                    while next <= xc {
                        v = load_col!(next);
                        if delta8 {
                            // SAFETY: ra, rsub < h, next < w; one plane <= 127 (delta8)
                            unsafe { pixel_delta1::<NV>(&planes, &m64, ra, rsub, next, &mut pa) };
                            for (vj, a) in v.iter_mut().zip(&pa) {
                                *vj = _mm512_add_epi16(*vj, *a);
                            }
                        } else {
                            // SAFETY: ra, rsub < h, next < w
                            unsafe {
                                pixel_cost::<NV, C>(&planes, &m64, ra, next, &mut pa);
                                pixel_cost::<NV, C>(&planes, &m64, rsub, next, &mut ps);
                            }
                            for ((vj, a), s) in v.iter_mut().zip(&pa).zip(&ps) {
                                *vj = _mm512_sub_epi16(_mm512_add_epi16(*vj, *a), *s);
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
        let mut bx: [__m512i; NV] = [_mm512_setzero_si512(); NV];
        let mut bw: [[__m512i; 2]; NV] = [[_mm512_setzero_si512(); 2]; NV];
        let mut tsum: u32 = 0;
        for i in 0..=2 * m {
            let xc = i.saturating_sub(m).min(w - 1);
            let c = get_col!(xc);
            for j in 0..NV {
                if WIDE {
                    bw[j][0] = _mm512_add_epi32(
                        bw[j][0],
                        _mm512_cvtepu16_epi32(_mm512_castsi512_si256(c[j])),
                    );
                    bw[j][1] = _mm512_add_epi32(
                        bw[j][1],
                        _mm512_cvtepu16_epi32(_mm512_extracti64x4_epi64::<1>(c[j])),
                    );
                } else {
                    bx[j] = _mm512_add_epi16(bx[j], c[j]);
                }
            }
            tsum += gcol[xc];
        }
        let row_border = row_border_any && (y < m || y + m >= h);
        let orow = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        // One pixel; `inner`: its window and its whole search range lie inside the image
        // (no clamp, no lane mask), the tests for them folded away.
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
                                let d = _mm512_sub_epi16(ca[j], cs_[j]);
                                bw[j][0] = _mm512_add_epi32(
                                    bw[j][0],
                                    _mm512_cvtepi16_epi32(_mm512_castsi512_si256(d)),
                                );
                                bw[j][1] = _mm512_add_epi32(
                                    bw[j][1],
                                    _mm512_cvtepi16_epi32(_mm512_extracti64x4_epi64::<1>(d)),
                                );
                            } else {
                                bx[j] = _mm512_sub_epi16(_mm512_add_epi16(bx[j], ca[j]), cs_[j]);
                            }
                        }
                        tsum = tsum + gcol[xa] - gcol[xs];
                    }
                }
                if WIDE {
                    for j in 0..NV {
                        let lo = _mm512_cvtusepi32_epi16(bw[j][0]);
                        let hi = _mm512_cvtusepi32_epi16(bw[j][1]);
                        bx[j] = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi);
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
                let mut vm = nd_mask;
                if !inner && nvalid < nd {
                    for (j, mk) in vm.iter_mut().enumerate() {
                        *mk = first_lanes(nvalid as isize - (j * L) as isize);
                    }
                }
                let mut v = bx;
                if nvalid < NV * L {
                    // lanes past nvalid (and past nd) read as u16::MAX
                    for j in 0..NV {
                        v[j] = _mm512_mask_mov_epi16(all, vm[j], bx[j]);
                    }
                }
                if ctx.lr.is_some() {
                    // one lane up: lane l now stands for x_r = x - dmin - l (lane 0 is new, the
                    // lane shifted out was final and is in right_disp already). Registers, not
                    // memory: a load of the running minimum one element below the previous
                    // pixel's store cannot be forwarded and would serialise the pixels.
                    for j in (0..NV).rev() {
                        let (pb, pd) = if j == 0 {
                            (all, all)
                        } else {
                            (rb[j - 1], rd[j - 1])
                        };
                        rb[j] = _mm512_permutex2var_epi16(pb, shift_up, rb[j]);
                        rd[j] = _mm512_permutex2var_epi16(pd, shift_up, rd[j]);
                    }
                    let k = w - 1 - x + dmin;
                    for j in 0..NV {
                        let better = _mm512_mask_cmplt_epu16_mask(vm[j], v[j], rb[j]);
                        rb[j] = _mm512_mask_mov_epi16(rb[j], better, v[j]);
                        rd[j] = _mm512_mask_mov_epi16(rd[j], better, dv[j]);
                        // every lane < nd: the last pixel to store an x_r stores its final
                        // winner (lanes of x_r < m were never updated and hold u16::MAX, the
                        // fill); SAFETY: k + j * L + lanes < k + nd <= rs (checked above)
                        unsafe {
                            _mm512_mask_storeu_epi16(
                                right_disp.as_mut_ptr().add(k + j * L).cast(),
                                nd_mask[j],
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
                    mn = _mm512_min_epu16(mn, *vj);
                }
                let pmin = hmin_pos(mn);
                let cbest = (_mm_cvtsi128_si32(pmin) & 0xFFFF) as u16;
                let bc = _mm512_broadcastw_epi16(pmin);
                if NV <= 2 && ctx.uniq.is_none_or(|u| u == 1.0) {
                    // up to 64 lanes: no branch on the costs. A mispredicted branch here
                    // would wait for the whole per-pixel chain (window sum, minimum, argmin,
                    // neighbours) and stop the next pixels from overlapping with it.
                    let mut e64 = u64::from(_mm512_cmpeq_epu16_mask(v[0], bc));
                    if NV == 2 {
                        e64 |= u64::from(_mm512_cmpeq_epu16_mask(v[NV - 1], bc)) << 32;
                    }
                    // the first equal lane (there is one: cbest is a lane's value)
                    let ls = (e64.trailing_zeros() as usize).min(NV * L - 1);
                    // uniqueness at ratio 0: dropped iff an equal lane lies above ls + 1
                    let keep_below = 1u64.checked_shl(ls as u32 + 2).map_or(u64::MAX, |b| b - 1);
                    let tie = ctx.uniq.is_some() && cbest != u16::MAX && e64 & !keep_below != 0;
                    let (mut num, mut den) = (0i32, 0i32);
                    if ctx.subpixel {
                        // neighbours ls -/+ 1 (clamped into the lanes; unused when out of range)
                        // with one two-source permute
                        let lo = ls.saturating_sub(1) as i32;
                        let hi = (ls + 1).min(NV * L - 1) as i32;
                        let idx = _mm512_set1_epi32(lo | (hi << 16));
                        let p = _mm512_permutex2var_epi16(v[0], idx, v[NV - 1]);
                        let both = _mm_cvtsi128_si32(_mm512_castsi512_si128(p)) as u32;
                        let (cm, cp) = ((both & 0xFFFF) as i32, (both >> 16) as i32);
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
                let Some(ls) = first_min_unique(&v, bc, cbest, ctx.uniq) else {
                    continue;
                };
                let (mut num, mut den) = (0i32, 0i32);
                if ctx.subpixel && ls >= 1 && ls + 1 < nvalid {
                    let (cm, cp) = if NV <= 2 {
                        // both neighbours with one two-source permute (lanes ls -/+ 1 < 64)
                        let idx = _mm512_set1_epi32((ls as i32 - 1) | ((ls as i32 + 1) << 16));
                        let p = _mm512_permutex2var_epi16(v[0], idx, v[NV - 1]);
                        let both = _mm_cvtsi128_si32(_mm512_castsi512_si128(p)) as u32;
                        ((both & 0xFFFF) as i32, (both >> 16) as i32)
                    } else {
                        (lane_u16(&v, ls - 1), lane_u16(&v, ls + 1))
                    };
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

/// The left-right check of one row, 16 pixels a step: pixel `x` with `d = dint[x] >= 0` is
/// dropped (`orow[x] = +inf`) when the right view's winner `d_R` at `x - d` (stored at
/// `right_disp[w - 1 - (x - d)]`, `u16::MAX` = none) is none or `|d - d_R| > lr_int`; a
/// pixel with `d > x` (never from the kernel) is left as it is.
/// Requires `right_disp.len() > w = dint.len() = orow.len()` (the gather reads 4 bytes at an
/// index of at most `w - 1`).
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2")]
fn lr_check_row(dint: &[i32], right_disp: &[u16], orow: &mut [f32], lr_int: u32) {
    let w = dint.len();
    if orow.len() != w || right_disp.len() <= w || w >= i32::MAX as usize {
        // by construction never; no check is no estimate
        orow.fill(f32::INFINITY);
        return;
    }
    let inf = _mm512_set1_ps(f32::INFINITY);
    let lim = _mm512_set1_epi32(lr_int.min(i32::MAX as u32) as i32);
    let none = _mm512_set1_epi32(i32::from(u16::MAX));
    let lanes = _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
    let base = right_disp.as_ptr().cast::<u8>();
    let mut x0 = 0usize;
    while x0 < w {
        let n = (w - x0).min(16);
        let m: __mmask16 = if n == 16 { 0xFFFF } else { (1u16 << n) - 1 };
        // SAFETY: lanes < n read and write dint[x0..x0 + n] / orow[x0..x0 + n], inside
        let d = unsafe { _mm512_maskz_loadu_epi32(m, dint.as_ptr().add(x0).cast()) };
        let x = _mm512_add_epi32(_mm512_set1_epi32(x0 as i32), lanes);
        // a valid lane has 0 <= d <= x (the kernel's winners always do; a lane outside is
        // left as it is and gathers nothing)
        let valid = _mm512_mask_cmpge_epi32_mask(m, d, _mm512_setzero_si512());
        let valid = _mm512_mask_cmple_epi32_mask(valid, d, x);
        // k = w - 1 - (x - d), in [0, w - 1] for a valid lane
        let k = _mm512_add_epi32(_mm512_sub_epi32(_mm512_set1_epi32(w as i32 - 1), x), d);
        // SAFETY: only valid lanes gather, 4 bytes at byte 2k: 2k + 4 <= 2w + 2 <= 2 len
        // (len > w checked above)
        let g = unsafe {
            _mm512_mask_i32gather_epi32::<2>(_mm512_setzero_si512(), valid, k, base.cast())
        };
        let dr = _mm512_and_si512(g, none);
        let diff = _mm512_abs_epi32(_mm512_sub_epi32(d, dr));
        let bad = valid & (_mm512_cmpeq_epi32_mask(dr, none) | _mm512_cmpgt_epi32_mask(diff, lim));
        // SAFETY: bad only has lanes < n
        unsafe { _mm512_mask_storeu_ps(orow.as_mut_ptr().add(x0), bad, inf) };
        x0 += n;
    }
}
