//! The fast path: preprocessing in parallel row chunks, then SAD over row bands, each band
//! with its own running column sums stored `[x][d]` (vectorised over d), the right image
//! reversed so that `R(x - d)` is contiguous in d.
//!
//! The band kernel is written once, generic over the cost type (`u16` when the largest
//! window cost fits, else `u32`) and the channel count, and compiled three times: with
//! AVX-512 (F/BW/VL), with AVX2, and portable. [`Isa::detect`] picks one at run time. With
//! `u16` costs and planes whose differences sum in bytes ([`fused_kind`]) a hand-written
//! band kernel fuses the column-sum update into the row step (window sums, right-view
//! minimum, argmin, uniqueness, subpixel neighbours): [`avx512::band_fused`] with mask
//! registers, [`avx2::band_fused`] with padded column sums instead (stride [`fused_lanes`]
//! rounded to whole vectors). The preprocessing (planes, gradient, prefilter) is compiled
//! per instruction set as well.

use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

use super::preprocess::{base_rows, filter_row};
use super::speckle::{label_band, RunScratch};
use super::{BorderMode, MatcherConfig};

/// A cost value type: `u16` or `u32`, with wrapping arithmetic (the exact sums always fit,
/// so the running updates are exact).
pub(crate) trait Cost:
    Copy + Send + Sync + Ord + Default + std::fmt::Debug + 'static
{
    const MAX: Self;
    /// whether window sums can exceed `u16::MAX` and must be saturated before use
    const SATURATE: bool;
    fn from_u16(v: u16) -> Self;
    /// `min(self, u16::MAX)`
    fn sat16(self) -> Self;
    fn to_u32(self) -> u32;
    fn wadd(self, o: Self) -> Self;
    fn wsub(self, o: Self) -> Self;
    /// One output row with the AVX-512 kernel: hand-written for `u16`, the generic
    /// [`row`] for `u32`.
    ///
    /// # Safety
    /// Only call when AVX-512 F/BW/VL were detected at run time.
    #[cfg(target_arch = "x86_64")]
    unsafe fn row_avx512(ctx: &Ctx<'_>, band: &mut Band<Self>, y: usize, out: &mut [f32]);
}

impl Cost for u16 {
    const MAX: Self = u16::MAX;
    const SATURATE: bool = false;
    #[inline(always)]
    fn sat16(self) -> Self {
        self
    }
    #[inline(always)]
    fn from_u16(v: u16) -> Self {
        v
    }
    #[inline(always)]
    fn to_u32(self) -> u32 {
        u32::from(self)
    }
    #[inline(always)]
    fn wadd(self, o: Self) -> Self {
        self.wrapping_add(o)
    }
    #[inline(always)]
    fn wsub(self, o: Self) -> Self {
        self.wrapping_sub(o)
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row_avx512(ctx: &Ctx<'_>, band: &mut Band<Self>, y: usize, out: &mut [f32]) {
        // SAFETY: the caller guarantees AVX-512 F/BW/VL; NV = ceil(nd / 32) by the match
        unsafe {
            match ctx.g.nd.div_ceil(32) {
                1 => avx512::row_u16::<1>(ctx, band, y, out),
                2 => avx512::row_u16::<2>(ctx, band, y, out),
                3 => avx512::row_u16::<3>(ctx, band, y, out),
                4 => avx512::row_u16::<4>(ctx, band, y, out),
                5 => avx512::row_u16::<5>(ctx, band, y, out),
                6 => avx512::row_u16::<6>(ctx, band, y, out),
                7 => avx512::row_u16::<7>(ctx, band, y, out),
                8 => avx512::row_u16::<8>(ctx, band, y, out),
                _ => row(ctx, band, y, out),
            }
        }
    }
}

impl Cost for u32 {
    const MAX: Self = u32::MAX;
    const SATURATE: bool = true;
    #[inline(always)]
    fn sat16(self) -> Self {
        self.min(u32::from(u16::MAX))
    }
    #[inline(always)]
    fn from_u16(v: u16) -> Self {
        u32::from(v)
    }
    #[inline(always)]
    fn to_u32(self) -> u32 {
        self
    }
    #[inline(always)]
    fn wadd(self, o: Self) -> Self {
        self.wrapping_add(o)
    }
    #[inline(always)]
    fn wsub(self, o: Self) -> Self {
        self.wrapping_sub(o)
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row_avx512(ctx: &Ctx<'_>, band: &mut Band<Self>, y: usize, out: &mut [f32]) {
        row(ctx, band, y, out);
    }
}

/// The instruction set the band kernel was compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Isa {
    /// AVX-512 F/BW/VL (512-bit vectors)
    Avx512,
    /// AVX2 (256-bit vectors)
    Avx2,
    /// whatever the build target allows (SSE2 on x86_64, NEON on aarch64)
    Portable,
}

impl Isa {
    /// Every kernel this CPU can run, best first (ignores `FREESPACE_STEREO_ISA`).
    pub(crate) fn available() -> Vec<Self> {
        let mut v = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512vl")
            {
                v.push(Isa::Avx512);
            }
            if is_x86_feature_detected!("avx2") {
                v.push(Isa::Avx2);
            }
        }
        v.push(Isa::Portable);
        v
    }

    /// The best kernel this CPU runs. `FREESPACE_STEREO_ISA=avx2|portable` caps it (for
    /// measurements and tests).
    pub(crate) fn detect() -> Self {
        let cap = std::env::var("FREESPACE_STEREO_ISA").ok();
        let allow = |name: &str| -> bool {
            match cap.as_deref() {
                Some("portable") => false,
                Some("avx2") => name == "avx2",
                _ => true,
            }
        };
        #[cfg(target_arch = "x86_64")]
        {
            if allow("avx512")
                && is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512vl")
            {
                return Isa::Avx512;
            }
            if allow("avx2") && is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        let _ = allow;
        Isa::Portable
    }

    /// Short name for logs and benches.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

/// Scratch of one row band.
#[derive(Debug, Clone)]
pub(crate) struct Band<T> {
    /// first row
    y0: usize,
    /// one past the last row
    y1: usize,
    /// running column sums `[x][d]`
    colsum: Vec<T>,
    /// running window sums `[d]` of the current x
    boxc: Vec<T>,
    /// the window sums saturated at `u16::MAX` (u32 costs only)
    boxs: Vec<T>,
    /// right view: best cost and its disparity, indexed `w - 1 - x_r`
    right_cost: Vec<T>,
    right_disp: Vec<u16>,
    /// integer winner per x of the current row (-1 = none)
    dint: Vec<i32>,
    /// texture: running column sums of the gradient
    gcol: Vec<u32>,
    /// prefilter scratch
    scratch: Vec<i32>,
    /// deferred subpixel parabola per x: numerator and denominator (0 = none)
    snum: Vec<i32>,
    sden: Vec<i32>,
}

impl<T: Cost> Band<T> {
    fn new(y0: usize, y1: usize, g: &Geometry) -> Self {
        Self {
            y0,
            y1,
            colsum: vec![T::default(); g.w * g.cs],
            boxc: vec![T::default(); g.nd],
            boxs: vec![T::default(); g.nd],
            right_cost: vec![T::MAX; g.rs],
            right_disp: vec![u16::MAX; g.rs],
            dint: vec![-1; g.w],
            gcol: vec![0; g.w],
            scratch: vec![0; g.w],
            snum: vec![0; g.w],
            sden: vec![0; g.w],
        }
    }
}

/// Bands of one cost type.
#[derive(Debug, Clone)]
enum Bands {
    U16(Vec<Band<u16>>),
    U32(Vec<Band<u32>>),
}

/// Image geometry and search range.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Geometry {
    w: usize,
    h: usize,
    /// channels
    c: usize,
    /// half mask
    m: usize,
    dmin: usize,
    /// number of disparities
    nd: usize,
    /// stride of the column sums, lanes: `nd`, or `nd` rounded up to whole vectors for the
    /// fused AVX2 kernel ([`fused_lanes`])
    cs: usize,
    /// stride of one reversed right plane row: `w + dmin + cs` (zero padding past `w`)
    rs: usize,
}

/// Everything the fast path owns.
#[derive(Debug, Clone)]
pub(crate) struct Workspace {
    g: Geometry,
    band_rows: usize,
    base_l: Vec<u8>,
    base_r: Vec<u8>,
    grad: Vec<u16>,
    fl: Vec<u8>,
    fr: Vec<u8>,
    lanes: Vec<u32>,
    dvals: Vec<u16>,
    bands: Bands,
    isa: Isa,
    /// the fused band kernel runs (`Some(wide)`: window sums in u32, saturated)
    fused: Option<bool>,
    /// factor the luminance plane (C = 4) is pre-scaled by for the fused kernel
    luma_scale: u8,
}

/// Whether a fused band kernel covers `cfg` (`Some(wide)`): AVX-512 or AVX2, at most 256
/// disparities, every plane difference summable in bytes (colour: the three colour planes
/// <= 85 each, the weighted luminance <= 255; grey: always), column sums < 2^15.
pub(crate) fn fused_kind(cfg: &MatcherConfig, isa: Isa) -> Option<bool> {
    let cmax = u64::from(cfg.channel_max());
    let bytes_ok = match cfg.channels() {
        1 => true,
        c => 3 * cmax <= 255 && (c == 3 || u64::from(cfg.luma_weight) * cmax <= 255),
    };
    let col_ok = u64::from(cfg.block_size) * cfg.max_pixel_cost() < 1 << 15;
    (isa != Isa::Portable && cfg.num_disparities <= 256 && bytes_ok && col_ok)
        .then(|| cfg.max_window_cost() > u64::from(u16::MAX))
}

/// Vectors of 16 lanes per pixel of the fused AVX2 kernel for `nd` disparities (one of
/// the instantiated 1, 2, 4, 8, 16): its column sums' stride is 16 times this.
pub(crate) fn fused_lanes(nd: usize) -> usize {
    match nd.div_ceil(16) {
        0 | 1 => 1,
        2 => 2,
        3 | 4 => 4,
        5..=8 => 8,
        _ => 16,
    }
}

/// The left-right limit in integers: for an integer difference `n` (< 2^24),
/// `n as f32 > max_diff` <=> `n > floor(max_diff)`.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
fn lr_limit_int(max_diff: f32) -> u32 {
    if max_diff >= 16_777_216.0 {
        u32::MAX
    } else {
        max_diff.floor() as u32
    }
}

impl Workspace {
    /// Allocates everything for `cfg` (validated) at `w x h`, with bands for `threads` and
    /// the kernel for `isa` (one this CPU runs: [`Isa::detect`], or in tests
    /// [`Isa::available`]).
    pub(crate) fn with_isa(
        cfg: &MatcherConfig,
        w: usize,
        h: usize,
        threads: usize,
        isa: Isa,
    ) -> Self {
        let c = cfg.channels();
        let dmin = cfg.min_disparity as usize;
        let nd = cfg.num_disparities as usize;
        let fused = fused_kind(cfg, isa);
        let cs = match (isa, fused) {
            (Isa::Avx2, Some(_)) => 16 * fused_lanes(nd),
            _ => nd,
        };
        let g = Geometry {
            w,
            h,
            c,
            m: cfg.block_size as usize / 2,
            dmin,
            nd,
            cs,
            rs: w + dmin + cs,
        };
        // at least 4 bands, two per thread, each at least one mask high
        let n_bands = (2 * threads)
            .max(4)
            .min(h.div_ceil(cfg.block_size as usize))
            .max(1);
        let band_rows = h.div_ceil(n_bands);
        let ranges: Vec<(usize, usize)> = (0..h.div_ceil(band_rows))
            .map(|i| (i * band_rows, ((i + 1) * band_rows).min(h)))
            .collect();
        let bands = if fused.is_some() || cfg.max_window_cost() <= u64::from(u16::MAX) {
            Bands::U16(ranges.iter().map(|&(a, b)| Band::new(a, b, &g)).collect())
        } else {
            Bands::U32(ranges.iter().map(|&(a, b)| Band::new(a, b, &g)).collect())
        };
        Self {
            g,
            band_rows,
            base_l: vec![0; h * c * w],
            base_r: vec![0; h * c * w],
            grad: vec![0; h * w],
            fl: vec![0; h * c * w],
            fr: vec![0; h * c * g.rs],
            lanes: (0..nd as u32).collect(),
            dvals: (0..nd).map(|l| (dmin + l) as u16).collect(),
            bands,
            isa,
            fused,
            luma_scale: if fused.is_some() && c == 4 {
                cfg.luma_weight as u8
            } else {
                1
            },
        }
    }

    pub(crate) fn width(&self) -> usize {
        self.g.w
    }

    pub(crate) fn height(&self) -> usize {
        self.g.h
    }

    /// The kernel chosen at construction.
    pub(crate) fn isa(&self) -> Isa {
        self.isa
    }

    /// Rows per band.
    pub(crate) fn band_rows(&self) -> usize {
        self.band_rows
    }

    /// The last frame's texture gradient of the left image, `[y][x]`: `sum_c |I_c(x + 1) -
    /// I_c(x - 1)|` over the texture planes ([`MatcherConfig::texture_channels`]).
    pub(crate) fn grad(&self) -> &[u16] {
        &self.grad
    }

    /// One frame (inside the matcher's pool). Buffer lengths are checked by the caller.
    /// With `speckle`, every band's output is also labelled for the speckle filter (the
    /// labelling bands must be the matcher's bands).
    pub(crate) fn run(
        &mut self,
        cfg: &MatcherConfig,
        left: &[u8],
        right: &[u8],
        out: &mut [f32],
        speckle: Option<SpeckleLabels<'_>>,
    ) {
        let g = self.g;
        let br = self.band_rows;
        let (w, h, c) = (g.w, g.h, g.c);
        // phase 1: channel planes and the texture gradient
        let (base_l, base_r, grad) = (&mut self.base_l, &mut self.base_r, &mut self.grad);
        let isa = self.isa;
        rayon::join(
            || {
                base_l
                    .par_chunks_mut(c * w * br)
                    .zip(left.par_chunks(3 * w * br))
                    .zip(grad.par_chunks_mut(w * br))
                    .for_each(|((p, src), gr)| base_rows_isa(isa, c, w, src, p, Some(gr)));
            },
            || {
                base_r
                    .par_chunks_mut(c * w * br)
                    .zip(right.par_chunks(3 * w * br))
                    .for_each(|(p, src)| base_rows_isa(isa, c, w, src, p, None));
            },
        );
        // phase 2: prefilter; the right planes reversed
        let (base_l, base_r) = (&self.base_l, &self.base_r);
        let ls = self.luma_scale;
        match &mut self.bands {
            Bands::U16(b) => filter_phase(
                isa,
                cfg,
                &g,
                ls,
                br,
                base_l,
                base_r,
                &mut self.fl,
                &mut self.fr,
                b,
            ),
            Bands::U32(b) => filter_phase(
                isa,
                cfg,
                &g,
                ls,
                br,
                base_l,
                base_r,
                &mut self.fl,
                &mut self.fr,
                b,
            ),
        }
        // phase 3: SAD and the refinements per band
        let ctx = Ctx {
            g,
            fl: &self.fl,
            fr: &self.fr,
            grad: &self.grad,
            lanes: &self.lanes,
            dvals: &self.dvals,
            lr: cfg.lr_check.then_some(cfg.lr_max_diff),
            uniq: cfg.uniqueness.then_some(1.0 - cfg.uniqueness_ratio),
            texture: cfg.texture.then(|| cfg.texture_limit()),
            subpixel: cfg.subpixel,
            baseline: cfg.border == BorderMode::Baseline,
            plane_max: cfg.channel_max(),
            lw: if self.fused.is_some() {
                1
            } else {
                cfg.luma_weight as u16
            },
        };
        let _ = h;
        let fused = self.fused;
        match &mut self.bands {
            Bands::U16(b) => band_phase(b, out, w, br, speckle, |band, o| match fused {
                #[cfg(target_arch = "x86_64")]
                Some(wide) => run_fused(isa, &ctx, wide, band, o),
                _ => run_band(isa, &ctx, band, o),
            }),
            Bands::U32(b) => band_phase(b, out, w, br, speckle, |band, o| {
                run_band(isa, &ctx, band, o)
            }),
        }
    }
}

/// What the band phase labels for the speckle filter, band by band while the band's output
/// is still in cache ([`super::speckle::label_band`]).
#[derive(Debug)]
pub(crate) struct SpeckleLabels<'a> {
    /// run scratch per band
    pub(crate) runs: &'a mut [RunScratch],
    /// the labelling may use AVX-512 (the kernel's choice)
    pub(crate) avx512: bool,
    /// largest disparity step inside one region, px
    pub(crate) range_px: f32,
}

/// Phase 3: `kernel` on every band in parallel, each followed by its speckle labelling.
fn band_phase<T: Cost>(
    bands: &mut [Band<T>],
    out: &mut [f32],
    w: usize,
    band_rows: usize,
    speckle: Option<SpeckleLabels<'_>>,
    kernel: impl Fn(&mut Band<T>, &mut [f32]) + Sync,
) {
    let chunk = w * band_rows;
    match speckle {
        Some(sp) => bands
            .par_iter_mut()
            .zip(out.par_chunks_mut(chunk))
            .zip(sp.runs.par_iter_mut())
            .for_each(|((band, o), r)| {
                kernel(band, o);
                label_band(o, r, w, sp.range_px, sp.avx512);
            }),
        None => bands
            .par_iter_mut()
            .zip(out.par_chunks_mut(chunk))
            .for_each(|(band, o)| kernel(band, o)),
    }
}

/// [`base_rows`] compiled for the selected instruction set.
fn base_rows_isa(
    isa: Isa,
    mode: usize,
    w: usize,
    src: &[u8],
    planes: &mut [u8],
    grad: Option<&mut [u16]>,
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,bmi1,bmi2")]
    fn avx512(m: usize, w: usize, s: &[u8], p: &mut [u8], g: Option<&mut [u16]>) {
        base_rows(m, w, s, p, g);
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,bmi1,bmi2")]
    fn avx2(m: usize, w: usize, s: &[u8], p: &mut [u8], g: Option<&mut [u16]>) {
        base_rows(m, w, s, p, g);
    }
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Isa::Avx512 is only chosen after runtime detection of these features.
        Isa::Avx512 => unsafe { avx512(mode, w, src, planes, grad) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Isa::Avx2 is only chosen after runtime detection of AVX2.
        Isa::Avx2 => unsafe { avx2(mode, w, src, planes, grad) },
        _ => base_rows(mode, w, src, planes, grad),
    }
}

/// Prefilters the rows of one band: left planes in image order, right planes reversed.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn filter_band_body<T: Cost>(
    cfg: &MatcherConfig,
    g: &Geometry,
    luma_scale: u8,
    base_l: &[u8],
    base_r: &[u8],
    l: &mut [u8],
    r: &mut [u8],
    band: &mut Band<T>,
) {
    let (w, h, c, rs) = (g.w, g.h, g.c, g.rs);
    for y in band.y0..band.y1 {
        let k = y - band.y0;
        let lo = &mut l[k * c * w..(k + 1) * c * w];
        filter_row(cfg, base_l, w, h, y, lo, w, false, &mut band.scratch);
        let ro = &mut r[k * c * rs..(k + 1) * c * rs];
        filter_row(cfg, base_r, w, h, y, ro, rs, true, &mut band.scratch);
        if c == 4 && luma_scale > 1 {
            // exact: |s a - s b| = s |a - b|, and s a <= 255 (see fused_kind)
            for v in lo[3 * w..4 * w]
                .iter_mut()
                .chain(&mut ro[3 * rs..3 * rs + w])
            {
                *v *= luma_scale;
            }
        }
    }
}

/// Phase 2 over the bands' row ranges (the bands lend their prefilter scratch).
#[allow(clippy::too_many_arguments)]
fn filter_phase<T: Cost>(
    isa: Isa,
    cfg: &MatcherConfig,
    g: &Geometry,
    luma_scale: u8,
    br: usize,
    base_l: &[u8],
    base_r: &[u8],
    fl: &mut [u8],
    fr: &mut [u8],
    bands: &mut [Band<T>],
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,bmi1,bmi2")]
    #[allow(clippy::too_many_arguments)]
    fn avx512<T: Cost>(
        cfg: &MatcherConfig,
        g: &Geometry,
        ls: u8,
        base_l: &[u8],
        base_r: &[u8],
        l: &mut [u8],
        r: &mut [u8],
        band: &mut Band<T>,
    ) {
        filter_band_body(cfg, g, ls, base_l, base_r, l, r, band);
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,bmi1,bmi2")]
    #[allow(clippy::too_many_arguments)]
    fn avx2<T: Cost>(
        cfg: &MatcherConfig,
        g: &Geometry,
        ls: u8,
        base_l: &[u8],
        base_r: &[u8],
        l: &mut [u8],
        r: &mut [u8],
        band: &mut Band<T>,
    ) {
        filter_band_body(cfg, g, ls, base_l, base_r, l, r, band);
    }
    let (w, c, rs) = (g.w, g.c, g.rs);
    fl.par_chunks_mut(c * w * br)
        .zip(fr.par_chunks_mut(c * rs * br))
        .zip(bands.par_iter_mut())
        .for_each(|((l, r), band)| match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: Isa::Avx512 is only chosen after runtime detection of these features.
            Isa::Avx512 => unsafe { avx512(cfg, g, luma_scale, base_l, base_r, l, r, band) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: Isa::Avx2 is only chosen after runtime detection of AVX2.
            Isa::Avx2 => unsafe { avx2(cfg, g, luma_scale, base_l, base_r, l, r, band) },
            _ => filter_band_body(cfg, g, luma_scale, base_l, base_r, l, r, band),
        });
}

/// Read-only inputs of the band kernel.
#[derive(Debug)]
pub(crate) struct Ctx<'a> {
    g: Geometry,
    /// left planes `[y][c][x]`
    fl: &'a [u8],
    /// right planes reversed `[y][c][k]`, `k = w - 1 - x`, stride `rs`
    fr: &'a [u8],
    /// texture gradient `[y][x]`
    grad: &'a [u16],
    /// 0..nd
    lanes: &'a [u32],
    /// dmin + lane
    dvals: &'a [u16],
    /// left-right check: largest |d_L - d_R|
    lr: Option<f32>,
    /// uniqueness: 1 - ratio
    uniq: Option<f32>,
    /// texture: limit on the window sum of the gradient
    texture: Option<f32>,
    subpixel: bool,
    baseline: bool,
    /// weight of the luminance plane (C = 4) in the generic kernel (the fused one reads the
    /// plane pre-scaled)
    lw: u16,
    /// largest value of a prefiltered plane
    plane_max: u32,
}

/// The fused band kernel of `isa` for `(NV, C, wide)`; only called when [`fused_kind`]
/// chose it (so `isa` was detected: AVX-512 F/BW/VL or AVX2).
#[cfg(target_arch = "x86_64")]
fn run_fused(isa: Isa, ctx: &Ctx<'_>, wide: bool, band: &mut Band<u16>, out: &mut [f32]) {
    if isa == Isa::Avx2 {
        run_fused_avx2(ctx, wide, band, out);
        return;
    }
    macro_rules! go {
        ($nv:literal) => {
            // SAFETY: fused_kind only returns Some after runtime detection of AVX-512
            unsafe {
                match (ctx.g.c, wide) {
                    (1, false) => avx512::band_fused::<$nv, 1, false>(ctx, band, out),
                    (1, true) => avx512::band_fused::<$nv, 1, true>(ctx, band, out),
                    (3, false) => avx512::band_fused::<$nv, 3, false>(ctx, band, out),
                    (3, true) => avx512::band_fused::<$nv, 3, true>(ctx, band, out),
                    (_, false) => avx512::band_fused::<$nv, 4, false>(ctx, band, out),
                    (_, true) => avx512::band_fused::<$nv, 4, true>(ctx, band, out),
                }
            }
        };
    }
    match ctx.g.nd.div_ceil(32) {
        1 => go!(1),
        2 => go!(2),
        3 | 4 => go!(4),
        _ => go!(8),
    }
}

/// [`run_fused`] for AVX2: `NV = fused_lanes(nd)`, the column sums' stride `16 NV`.
#[cfg(target_arch = "x86_64")]
fn run_fused_avx2(ctx: &Ctx<'_>, wide: bool, band: &mut Band<u16>, out: &mut [f32]) {
    macro_rules! go {
        ($nv:literal) => {
            // SAFETY: fused_kind only returns Some for Isa::Avx2 after runtime detection
            // of AVX2 (Isa::detect / Isa::available), which implies SSE4.1; BMI1/2 are
            // enabled for the kernel's scalar code only and every AVX2 CPU has them
            unsafe {
                match (ctx.g.c, wide) {
                    (1, false) => avx2::band_fused::<$nv, 1, false>(ctx, band, out),
                    (1, true) => avx2::band_fused::<$nv, 1, true>(ctx, band, out),
                    (3, false) => avx2::band_fused::<$nv, 3, false>(ctx, band, out),
                    (3, true) => avx2::band_fused::<$nv, 3, true>(ctx, band, out),
                    (_, false) => avx2::band_fused::<$nv, 4, false>(ctx, band, out),
                    (_, true) => avx2::band_fused::<$nv, 4, true>(ctx, band, out),
                }
            }
        };
    }
    match fused_lanes(ctx.g.nd) {
        1 => go!(1),
        2 => go!(2),
        4 => go!(4),
        8 => go!(8),
        _ => go!(16),
    }
}

fn run_band<T: Cost>(isa: Isa, ctx: &Ctx<'_>, band: &mut Band<T>, out: &mut [f32]) {
    match (isa, ctx.g.c) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Isa::Avx512 is only chosen after runtime detection of these features.
        (Isa::Avx512, 3) => unsafe { band_avx512::<T, 3>(ctx, band, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx512, 4) => unsafe { band_avx512::<T, 4>(ctx, band, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx512, _) => unsafe { band_avx512::<T, 1>(ctx, band, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Isa::Avx2 is only chosen after runtime detection of AVX2.
        (Isa::Avx2, 3) => unsafe { band_avx2::<T, 3>(ctx, band, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx2, 4) => unsafe { band_avx2::<T, 4>(ctx, band, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx2, _) => unsafe { band_avx2::<T, 1>(ctx, band, out) },
        (_, 3) => band_body::<T, 3>(ctx, band, out, row::<T>),
        (_, 4) => band_body::<T, 4>(ctx, band, out, row::<T>),
        _ => band_body::<T, 1>(ctx, band, out, row::<T>),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,bmi1,bmi2,popcnt")]
fn band_avx512<T: Cost, const C: usize>(ctx: &Ctx<'_>, band: &mut Band<T>, out: &mut [f32]) {
    // SAFETY: this function is only entered after AVX-512 F/BW/VL were detected.
    band_body::<T, C>(ctx, band, out, |c, b, y, o| unsafe {
        T::row_avx512(c, b, y, o)
    });
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,popcnt")]
fn band_avx2<T: Cost, const C: usize>(ctx: &Ctx<'_>, band: &mut Band<T>, out: &mut [f32]) {
    band_body::<T, C>(ctx, band, out, row::<T>);
}

#[inline(always)]
fn ad(a: u8, b: u8) -> u16 {
    u16::from(a.max(b) - a.min(b))
}

/// The `C` right-plane slices of row `r` for left pixel `x`: `R_c(x - d)` for every lane.
#[inline(always)]
fn right_lanes<'a, const C: usize>(ctx: &Ctx<'a>, r: usize, x: usize) -> [&'a [u8]; C] {
    let g = &ctx.g;
    let k = g.w - 1 - x + g.dmin;
    std::array::from_fn(|c| {
        let start = (r * g.c + c) * g.rs + k;
        &ctx.fr[start..start + g.nd]
    })
}

#[inline(always)]
fn left_px<const C: usize>(ctx: &Ctx<'_>, r: usize, x: usize) -> [u8; C] {
    let g = &ctx.g;
    std::array::from_fn(|c| ctx.fl[(r * g.c + c) * g.w + x])
}

/// `cs += pixel cost of row r` for one x (`lw`: weight of the luminance plane of C = 4).
#[inline(always)]
fn col_add<T: Cost, const C: usize>(cs: &mut [T], a: [u8; C], r: [&[u8]; C], lw: u16) {
    if C == 4 {
        let it = cs.iter_mut().zip(r[0]).zip(r[1]).zip(r[2]).zip(r[3]);
        for ((((c, &p0), &p1), &p2), &p3) in it {
            let s = ad(a[0], p0) + ad(a[1], p1) + ad(a[2], p2) + lw * ad(a[3], p3);
            *c = c.wadd(T::from_u16(s));
        }
    } else if C == 3 {
        for (((c, &p0), &p1), &p2) in cs.iter_mut().zip(r[0]).zip(r[1]).zip(r[2]) {
            let s = ad(a[0], p0) + ad(a[1], p1) + ad(a[2], p2);
            *c = c.wadd(T::from_u16(s));
        }
    } else {
        for (c, &p0) in cs.iter_mut().zip(r[0]) {
            *c = c.wadd(T::from_u16(ad(a[0], p0)));
        }
    }
}

/// `cs += pixel cost of row ra - pixel cost of row rs` for one x.
#[inline(always)]
fn col_update<T: Cost, const C: usize>(
    cs: &mut [T],
    a: [u8; C],
    r: [&[u8]; C],
    b: [u8; C],
    s: [&[u8]; C],
    lw: u16,
) {
    if C == 4 {
        let it = cs
            .iter_mut()
            .zip(r[0].iter().zip(r[1]).zip(r[2].iter().zip(r[3])))
            .zip(s[0].iter().zip(s[1]).zip(s[2].iter().zip(s[3])));
        for ((c, ((&p0, &p1), (&p2, &p3))), ((&q0, &q1), (&q2, &q3))) in it {
            let add = ad(a[0], p0) + ad(a[1], p1) + ad(a[2], p2) + lw * ad(a[3], p3);
            let sub = ad(b[0], q0) + ad(b[1], q1) + ad(b[2], q2) + lw * ad(b[3], q3);
            *c = c.wadd(T::from_u16(add)).wsub(T::from_u16(sub));
        }
    } else if C == 3 {
        let it = cs
            .iter_mut()
            .zip(r[0])
            .zip(r[1])
            .zip(r[2])
            .zip(s[0])
            .zip(s[1])
            .zip(s[2]);
        for ((((((c, &p0), &p1), &p2), &q0), &q1), &q2) in it {
            let add = ad(a[0], p0) + ad(a[1], p1) + ad(a[2], p2);
            let sub = ad(b[0], q0) + ad(b[1], q1) + ad(b[2], q2);
            *c = c.wadd(T::from_u16(add)).wsub(T::from_u16(sub));
        }
    } else {
        for ((c, &p0), &q0) in cs.iter_mut().zip(r[0]).zip(s[0]) {
            *c = c
                .wadd(T::from_u16(ad(a[0], p0)))
                .wsub(T::from_u16(ad(b[0], q0)));
        }
    }
}

#[inline(always)]
fn box_update<T: Cost>(bx: &mut [T], add: &[T], sub: &[T]) {
    for ((b, &a), &s) in bx.iter_mut().zip(add).zip(sub) {
        *b = b.wadd(a).wsub(s);
    }
}

#[inline(always)]
fn box_add<T: Cost>(bx: &mut [T], add: &[T]) {
    for (b, &a) in bx.iter_mut().zip(add) {
        *b = b.wadd(a);
    }
}

/// The right view's running winner: for lane l the right pixel is `x - d_l`.
#[inline(always)]
fn right_update<T: Cost>(b: &[T], rc: &mut [T], rd: &mut [u16], dv: &[u16]) {
    for (((&c, r), d), &dl) in b.iter().zip(rc.iter_mut()).zip(rd.iter_mut()).zip(dv) {
        let better = c < *r;
        *r = if better { c } else { *r };
        *d = if better { dl } else { *d };
    }
}

/// Lowest cost and its lane (ties to the smaller lane).
#[inline(always)]
fn argmin<T: Cost>(b: &[T], lanes: &[u32]) -> (usize, u32) {
    let mut best = u32::MAX;
    for (&c, &l) in b.iter().zip(lanes) {
        best = best.min((c.to_u32() << 8) | l);
    }
    ((best & 0xFF) as usize, best >> 8)
}

/// Lowest cost over the lanes with |l - ls| > 1 (`T::MAX` if there are none).
#[inline(always)]
fn second_best<T: Cost>(b: &[T], lanes: &[u32], ls: usize) -> T {
    let ls = ls as u32;
    let mut best = T::MAX;
    for (&c, &l) in b.iter().zip(lanes) {
        let v = if l.abs_diff(ls) > 1 { c } else { T::MAX };
        best = best.min(v);
    }
    best
}

/// Rows `y0 - m ..= y0 + m`, clamped.
#[inline(always)]
fn clamp_row(y: isize, h: usize) -> usize {
    y.clamp(0, h as isize - 1) as usize
}

#[inline(always)]
fn band_body<T: Cost, const C: usize>(
    ctx: &Ctx<'_>,
    band: &mut Band<T>,
    out: &mut [f32],
    row_fn: impl Fn(&Ctx<'_>, &mut Band<T>, usize, &mut [f32]),
) {
    let g = ctx.g;
    let (w, h, m, nd) = (g.w, g.h, g.m as isize, g.nd);
    let (y0, y1) = (band.y0, band.y1);
    // initial column sums for row y0
    band.colsum.fill(T::default());
    band.gcol.fill(0);
    for j in -m..=m {
        let r = clamp_row(y0 as isize + j, h);
        for (x, cs) in band.colsum.chunks_exact_mut(nd).enumerate() {
            col_add::<T, C>(
                cs,
                left_px::<C>(ctx, r, x),
                right_lanes::<C>(ctx, r, x),
                ctx.lw,
            );
        }
        if ctx.texture.is_some() {
            for (s, &v) in band.gcol.iter_mut().zip(&ctx.grad[r * w..(r + 1) * w]) {
                *s += u32::from(v);
            }
        }
    }
    for y in y0..y1 {
        if y > y0 {
            let ra = clamp_row(y as isize + m, h);
            let rsub = clamp_row(y as isize - m - 1, h);
            if ra != rsub {
                for (x, cs) in band.colsum.chunks_exact_mut(nd).enumerate() {
                    col_update::<T, C>(
                        cs,
                        left_px::<C>(ctx, ra, x),
                        right_lanes::<C>(ctx, ra, x),
                        left_px::<C>(ctx, rsub, x),
                        right_lanes::<C>(ctx, rsub, x),
                        ctx.lw,
                    );
                }
                if ctx.texture.is_some() {
                    let add = &ctx.grad[ra * w..(ra + 1) * w];
                    let sub = &ctx.grad[rsub * w..(rsub + 1) * w];
                    for ((s, &a), &b) in band.gcol.iter_mut().zip(add).zip(sub) {
                        *s = *s + u32::from(a) - u32::from(b);
                    }
                }
            }
        }
        let row_out = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        row_fn(ctx, band, y, row_out);
    }
}

/// One output row from the current column sums.
#[inline(always)]
pub(crate) fn row<T: Cost>(ctx: &Ctx<'_>, band: &mut Band<T>, y: usize, out: &mut [f32]) {
    let g = ctx.g;
    let (w, h, m, nd, dmin) = (g.w, g.h, g.m, g.nd, g.dmin);
    let Band {
        colsum,
        boxc,
        boxs,
        right_cost,
        right_disp,
        dint,
        gcol,
        ..
    } = band;
    let col = |x: usize| &colsum[x * nd..(x + 1) * nd];
    right_cost.fill(T::MAX);
    right_disp.fill(u16::MAX);
    boxc.fill(T::default());
    let mut tsum: u32 = 0;
    for i in 0..=2 * m {
        let xc = i.saturating_sub(m).min(w - 1);
        box_add(boxc, col(xc));
        tsum += gcol[xc];
    }
    let row_border = ctx.baseline && (y < m || y + m >= h);
    for x in 0..w {
        if x > 0 {
            let xa = (x + m).min(w - 1);
            let xs = x.saturating_sub(m + 1);
            if xa != xs {
                box_update(boxc, col(xa), col(xs));
                tsum = tsum + gcol[xa] - gcol[xs];
            }
        }
        dint[x] = -1;
        out[x] = f32::INFINITY;
        if x < m + dmin {
            continue;
        }
        let nvalid = (x - m - dmin + 1).min(nd);
        let b = if T::SATURATE {
            for (o, &v) in boxs.iter_mut().zip(&boxc[..nvalid]) {
                *o = v.sat16();
            }
            &boxs[..nvalid]
        } else {
            &boxc[..nvalid]
        };
        if ctx.lr.is_some() {
            let k = w - 1 - x + dmin;
            right_update(
                b,
                &mut right_cost[k..k + nvalid],
                &mut right_disp[k..k + nvalid],
                &ctx.dvals[..nvalid],
            );
        }
        if row_border || (ctx.baseline && x + m >= w) {
            continue;
        }
        if let Some(limit) = ctx.texture {
            if (tsum as f32) < limit {
                continue;
            }
        }
        let (ls, cbest) = argmin(b, &ctx.lanes[..nvalid]);
        if let Some(factor) = ctx.uniq {
            let c2 = second_best(b, &ctx.lanes[..nvalid], ls);
            if c2 != T::MAX && (cbest as f32) >= factor * (c2.to_u32() as f32) {
                continue;
            }
        }
        let d0 = (dmin + ls) as f32;
        out[x] = if ctx.subpixel && ls >= 1 && ls + 1 < nvalid {
            d0 + parabola(b[ls - 1].to_u32(), cbest, b[ls + 1].to_u32())
        } else {
            d0
        };
        dint[x] = (dmin + ls) as i32;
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

/// Offset of the parabola's vertex through `(-1, cm), (0, c0), (1, cp)`, with `c0` the
/// strict minimum on the left and the minimum on the right.
#[inline(always)]
pub(crate) fn parabola(cm: u32, c0: u32, cp: u32) -> f32 {
    let num = i64::from(cm) - i64::from(cp);
    let den = 2 * (i64::from(cm) + i64::from(cp) - 2 * i64::from(c0));
    if den <= 0 {
        0.0
    } else {
        num as f32 / den as f32
    }
}
