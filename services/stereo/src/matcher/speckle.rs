//! Speckle filter: removes small 4-connected regions of similar disparity.

use rayon::prelude::*;

/// The weak-texture rule of the speckle filter: a region of at least the plain window's
/// pixels but fewer than `window_px` is removed too when its texture gradient (per pixel
/// `g = sum_c |I_c(x + 1) - I_c(x - 1)|`, `grad`, laid out like the disparity map) averages
/// below `min_mean_sum` over its pixels. On a plain surface camera noise makes islands of
/// consistent disparity about twice the matching window in size; their pixels have no
/// gradient but the noise's. A weakly textured true surface of that size is lost with them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WeakTexture<'a> {
    /// the texture gradient per pixel, `[y][x]`
    pub(crate) grad: &'a [u16],
    /// regions with fewer pixels than this are judged by their texture
    pub(crate) window_px: usize,
    /// the smallest accepted mean of `grad` over a region (the per-channel threshold times
    /// the planes `grad` sums over)
    pub(crate) min_mean_sum: f64,
}

impl WeakTexture<'_> {
    /// Whether the rule does anything for a map of `len` pixels under the plain window
    /// `window_px`: its gradient covers the map and its window is the larger.
    fn applies(&self, len: usize, window_px: usize) -> bool {
        self.grad.len() == len && self.window_px > window_px
    }

    /// Whether a region of `size` pixels whose gradient sums to `grad_sum` is removed.
    #[inline]
    fn removes(&self, size: u64, grad_sum: u64) -> bool {
        size < self.window_px as u64 && (grad_sum as f64) < self.min_mean_sum * size as f64
    }
}

/// Preallocated buffers of the speckle filter.
#[derive(Debug, Clone)]
pub(crate) struct SpeckleBuffers {
    width: usize,
    height: usize,
    /// rows per band of the parallel labelling
    band_rows: usize,
    /// run scratch of each labelling band
    runs: Vec<RunScratch>,
    /// union-find over the runs of every band (global run = the band's offset + its run):
    /// after the bands, each run points at its band root; after the border merge, every
    /// linked band root at its final root
    gparent: Vec<u32>,
    /// pixels per region, by global root run
    gsize: Vec<u32>,
    /// texture gradient summed over a region, by global root run (weak-texture rule only,
    /// and only for the regions it judges)
    gsum: Vec<u64>,
    /// first global run of each band
    offset: Vec<usize>,
    /// band roots linked to another root across a band border (capacity: every border pixel)
    linked: Vec<u32>,
    /// [`Self::filter`]'s labelling may use AVX-512 (the kernel choice at construction)
    avx512: bool,
}

/// Root of `p` (path halving). Every parent pointer goes to a smaller or equal index.
#[inline(always)]
fn find(parent: &mut [u32], mut p: usize) -> usize {
    loop {
        let q = parent[p] as usize;
        if q == p {
            return p;
        }
        let r = parent[q] as usize;
        parent[p] = r as u32;
        p = r;
    }
}

/// Per-band scratch of [`label_band`]: the band's runs (maximal horizontal sequences of
/// connected pixels), with room for one run per pixel so a frame never allocates.
#[derive(Debug, Clone, Default)]
pub(crate) struct RunScratch {
    /// first pixel of each run (band-local index)
    start: Vec<u32>,
    /// one past the last pixel of each run (band-local index)
    end: Vec<u32>,
    /// union-find parent per run (always `<=` the run's own index); after the resolve
    /// pass, the run's band root
    parent: Vec<u32>,
    /// pixels per region, indexed by the region's root run
    size: Vec<u32>,
    /// runs in use (`0..nr`); 0 when the band was not labelled
    nr: usize,
    /// the runs of the band's first row: `0..first_row_end`
    first_row_end: usize,
    /// the runs of the band's last row: `last_row_first..nr`
    last_row_first: usize,
    /// rows of the band
    rows: usize,
    /// bit x of the row: pixel x does not continue a run from x - 1 (x = 0, no estimate,
    /// or too far from its left neighbour)
    brk: Vec<u64>,
    /// bit x: pixel x is near the pixel above (both with an estimate)
    up: Vec<u64>,
    /// bit x: pixel x has an estimate
    fin: Vec<u64>,
}

impl RunScratch {
    /// Scratch for bands of up to `pixels` pixels in rows of `width`.
    pub(crate) fn new(width: usize, pixels: usize) -> Self {
        let words = width.div_ceil(64);
        Self {
            start: vec![0; pixels],
            end: vec![0; pixels],
            parent: vec![0; pixels],
            size: vec![0; pixels],
            nr: 0,
            first_row_end: 0,
            last_row_first: 0,
            rows: 0,
            brk: vec![0; words],
            up: vec![0; words],
            fin: vec![0; words],
        }
    }
}

/// The bit masks of one row `d` (and the row above, `above`, if any) for [`label_band`]:
/// `brk`, `up` and `fin` as documented on [`RunScratch`]. Bits past the row are 0, except
/// `brk` (set).
#[allow(clippy::too_many_arguments)]
fn row_masks(
    avx512: bool,
    d: &[f32],
    above: Option<&[f32]>,
    range_px: f32,
    brk: &mut [u64],
    up: &mut [u64],
    fin: &mut [u64],
) {
    brk.fill(u64::MAX);
    up.fill(0);
    fin.fill(0);
    #[cfg(target_arch = "x86_64")]
    {
        if avx512 && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512 F was detected just now
            unsafe { row_masks_avx512(d, above, range_px, brk, up, fin) };
            return;
        }
    }
    let _ = avx512;
    row_masks_scalar(d, above, range_px, brk, up, fin);
}

/// [`row_masks`]' bits, set into the masks it reset.
fn row_masks_scalar(
    d: &[f32],
    above: Option<&[f32]>,
    range_px: f32,
    brk: &mut [u64],
    up: &mut [u64],
    fin: &mut [u64],
) {
    for (x, &a) in d.iter().enumerate() {
        let (k, bit) = (x / 64, 1u64 << (x % 64));
        if !a.is_finite() {
            continue;
        }
        fin[k] |= bit;
        if x > 0 && d[x - 1].is_finite() && (d[x - 1] - a).abs() <= range_px {
            brk[k] &= !bit;
        }
        if let Some(u) = above {
            if u[x].is_finite() && (u[x] - a).abs() <= range_px {
                up[k] |= bit;
            }
        }
    }
}

/// [`row_masks_scalar`], 16 pixels a step (the same comparisons on the same values), into
/// the masks [`row_masks`] reset.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn row_masks_avx512(
    d: &[f32],
    above: Option<&[f32]>,
    range_px: f32,
    brk: &mut [u64],
    up: &mut [u64],
    fin: &mut [u64],
) {
    use std::arch::x86_64::*;
    let w = d.len();
    if brk.len() < w.div_ceil(64)
        || up.len() < brk.len()
        || fin.len() < brk.len()
        || above.is_some_and(|u| u.len() < w)
    {
        return row_masks_scalar(d, above, range_px, brk, up, fin);
    }
    let inf = _mm512_set1_ps(f32::INFINITY);
    let r = _mm512_set1_ps(range_px);
    let abs = |v: __m512| {
        _mm512_castsi512_ps(_mm512_and_si512(
            _mm512_castps_si512(v),
            _mm512_set1_epi32(0x7FFF_FFFF),
        ))
    };
    let mut x0 = 0usize;
    while x0 < w {
        let n = (w - x0).min(16);
        let m: __mmask16 = if n == 16 { 0xFFFF } else { (1u16 << n) - 1 };
        // SAFETY: lanes < n are inside d (and above); the left neighbours at x0 - 1 + lane
        // are inside for x0 > 0, and lane 0 is masked off for x0 = 0
        let (a, left) = unsafe {
            let a = _mm512_maskz_loadu_ps(m, d.as_ptr().add(x0));
            let left = if x0 == 0 {
                _mm512_maskz_loadu_ps(m & !1, d.as_ptr().wrapping_add(x0).wrapping_sub(1))
            } else {
                _mm512_maskz_loadu_ps(m, d.as_ptr().add(x0 - 1))
            };
            (a, left)
        };
        // |v| < inf: finite (false for NaN too)
        let fa = _mm512_mask_cmp_ps_mask::<_CMP_LT_OQ>(m, abs(a), inf);
        let fl = _mm512_mask_cmp_ps_mask::<_CMP_LT_OQ>(
            m & if x0 == 0 { !1 } else { !0 },
            abs(left),
            inf,
        );
        let near_l = _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(fa & fl, abs(_mm512_sub_ps(left, a)), r);
        let (k, sh) = (x0 / 64, x0 % 64);
        fin[k] |= u64::from(fa) << sh;
        brk[k] &= !(u64::from(near_l) << sh);
        if let Some(u) = above {
            // SAFETY: lanes < n are inside `above` (checked length)
            let b = unsafe { _mm512_maskz_loadu_ps(m, u.as_ptr().add(x0)) };
            let fb = _mm512_mask_cmp_ps_mask::<_CMP_LT_OQ>(fa, abs(b), inf);
            let near_u = _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(fb, abs(_mm512_sub_ps(b, a)), r);
            up[k] |= u64::from(near_u) << sh;
        }
        x0 += n;
    }
}

/// Whether any bit in `lo..hi` of `words` is set.
#[inline]
fn any_bit(words: &[u64], lo: usize, hi: usize) -> bool {
    if lo >= hi {
        return false;
    }
    let (k0, k1) = (lo / 64, (hi - 1) / 64);
    let first = u64::MAX << (lo % 64);
    let last = u64::MAX >> (63 - (hi - 1) % 64);
    if k0 == k1 {
        return words[k0] & first & last != 0;
    }
    words[k0] & first != 0 || words[k0 + 1..k1].iter().any(|&v| v != 0) || words[k1] & last != 0
}

/// Labels one band of rows (`disp`: the band's pixels, rows of `w`) into `runs`: every run
/// of the band, each resolved to its band root (the region's first run in raster order) and
/// each root's pixel count.
///
/// Run-based: each row is cut into runs of horizontally connected pixels (from bit masks of
/// the row, 16 pixels a step where AVX-512 is there); a run is joined (union-find over
/// runs, the earlier run wins) with every run of the row above that it touches through at
/// least one vertically connected pixel pair. A row costs one pass over its masks, one step
/// per break and one union per touching pair of runs, where a pixel-wise union-find
/// branches on both neighbours of every pixel.
///
/// `avx512`: the masks may use AVX-512 (the matcher's kernel choice, so a capped
/// `FREESPACE_STEREO_ISA` also caps this; used only when the CPU has it).
pub(crate) fn label_band(
    disp: &[f32],
    runs: &mut RunScratch,
    w: usize,
    range_px: f32,
    avx512: bool,
) {
    runs.nr = 0;
    runs.first_row_end = 0;
    runs.last_row_first = 0;
    runs.rows = 0;
    let n = disp.len();
    if w == 0
        || n == 0
        || !n.is_multiple_of(w)
        || runs.start.len() < n
        || runs.brk.len() < w.div_ceil(64)
    {
        // scratch for another size: by construction never; an unlabelled band is not
        // filtered
        return;
    }
    let h = n / w;
    let RunScratch {
        start,
        end,
        parent: rp,
        size,
        nr,
        first_row_end,
        last_row_first,
        rows,
        brk,
        up: upm,
        fin,
    } = runs;
    // runs of the previous row: indices up_first..up_last
    let (mut up_first, mut up_last) = (0usize, 0usize);
    let mut k_run = 0usize;
    for y in 0..h {
        let row = y * w;
        let d = &disp[row..row + w];
        let above = (y > 0).then(|| &disp[row - w..row]);
        row_masks(avx512, d, above, range_px, brk, upm, fin);
        let first = k_run;
        // every break with an estimate starts a run; a run ends at the next break. Only
        // the breaks that start or end a run are visited (not every pixel of a hole).
        let mut open: Option<usize> = None;
        let mut fin_prev = 0u64;
        for (k, (&bw, &fw)) in brk.iter().zip(fin.iter()).enumerate() {
            // a break matters where the pixel or its left neighbour has an estimate
            let mut bits = bw & (fw | (fw << 1) | (fin_prev >> 63));
            fin_prev = fw;
            while bits != 0 {
                let x = k * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if x >= w {
                    break;
                }
                if let Some(s0) = open.take() {
                    // k_run < n: at most one run per pixel
                    start[k_run] = (row + s0) as u32;
                    end[k_run] = (row + x) as u32;
                    rp[k_run] = k_run as u32;
                    k_run += 1;
                }
                if fw >> (x % 64) & 1 != 0 {
                    open = Some(x);
                }
            }
        }
        if let Some(s0) = open {
            start[k_run] = (row + s0) as u32;
            end[k_run] = (row + w) as u32;
            rp[k_run] = k_run as u32;
            k_run += 1;
        }
        let last = k_run;
        if y == 0 {
            *first_row_end = last;
        }
        if y + 1 == h {
            *last_row_first = first;
        }
        if y > 0 {
            // two pointers over this row's runs and the row above's, both in x order
            let mut u = up_first;
            for r in first..last {
                let (rs, re) = (start[r] as usize - row, end[r] as usize - row);
                // skip upper runs that end before this run begins
                while u < up_last && (end[u] as usize - (row - w)) <= rs {
                    u += 1;
                }
                let mut v = u;
                while v < up_last {
                    let (us, ue) = (start[v] as usize - (row - w), end[v] as usize - (row - w));
                    if us >= re {
                        break;
                    }
                    if any_bit(upm, us.max(rs), ue.min(re)) {
                        let a = find(rp, r);
                        let b = find(rp, v);
                        if a != b {
                            let (lo_r, hi_r) = if a < b { (a, b) } else { (b, a) };
                            rp[hi_r] = lo_r as u32;
                        }
                    }
                    if ue > re {
                        // this upper run reaches into the next run too
                        break;
                    }
                    v += 1;
                }
                u = v;
            }
        }
        up_first = first;
        up_last = last;
    }
    // resolve in index order: a parent precedes its child, so it already holds its root
    for r in 0..k_run {
        let q = rp[r] as usize;
        let root = if q == r { r } else { rp[q] as usize };
        rp[r] = root as u32;
        if root == r {
            size[r] = 0;
        }
        size[root] += end[r] - start[r];
    }
    *nr = k_run;
    *rows = h;
}

impl SpeckleBuffers {
    /// Buffers for `width x height` maps, labelled in bands of `band_rows` rows.
    pub(crate) fn new(width: usize, height: usize, band_rows: usize) -> Self {
        let n = width * height;
        let band_rows = band_rows.clamp(1, height.max(1));
        let bands = height.div_ceil(band_rows);
        Self {
            width,
            height,
            band_rows,
            runs: (0..bands)
                .map(|_| RunScratch::new(width, band_rows * width))
                .collect(),
            gparent: vec![0; n],
            gsize: vec![0; n],
            gsum: vec![0; n],
            offset: vec![0; bands],
            linked: Vec::with_capacity(width * bands),
            avx512: super::kernel::Isa::detect() == super::kernel::Isa::Avx512,
        }
    }

    /// Whether [`Self::filter`] does anything for a map of `len` pixels and `window_px`.
    pub(crate) fn active(&self, len: usize, window_px: usize) -> bool {
        let n = self.width * self.height;
        window_px > 1 && len == n && n > 0 && n < u32::MAX as usize
    }

    /// Rows per labelling band.
    pub(crate) fn band_rows(&self) -> usize {
        self.band_rows
    }

    /// The run scratch of every band, to be labelled band by band with [`label_band`]
    /// (band `i`: the `i`-th chunk of `band_rows * width` pixels) before
    /// [`Self::merge_and_clear`].
    pub(crate) fn label_buffers(&mut self) -> &mut [RunScratch] {
        &mut self.runs
    }

    /// Sets every pixel of a region with fewer than `window_px` pixels to +inf; a region
    /// is a 4-connected set of finite pixels whose neighbours differ by at most `range_px`.
    ///
    /// Connected components by union-find over runs, in parallel bands of rows (inside the
    /// caller's rayon pool): each band labels its runs ([`label_band`]) and resolves each
    /// to its band root with the root's pixel count. The band borders are then merged
    /// serially (one union per touching pair of runs across the border, counts added to the
    /// surviving root) and the linked roots flattened; a last parallel pass clears the runs
    /// whose final root counts too few. The components are those of a flood fill with the
    /// same neighbour rule (the rule is symmetric). With `weak`, a region too small for its
    /// weak texture goes as well ([`WeakTexture`]). Returns the pixels left with an
    /// estimate (`None` when inactive).
    pub(crate) fn filter(
        &mut self,
        disp: &mut [f32],
        window_px: usize,
        range_px: f32,
        weak: Option<WeakTexture<'_>>,
    ) -> Option<usize> {
        if !self.active(disp.len(), window_px) {
            return None;
        }
        let (w, chunk, avx512) = (self.width, self.band_rows * self.width, self.avx512);
        disp.par_chunks(chunk)
            .zip(self.runs.par_iter_mut())
            .for_each(|(d, r)| label_band(d, r, w, range_px, avx512));
        Some(self.merge_and_clear(disp, window_px, range_px, weak))
    }

    /// The second half of [`Self::filter`], after every band of `disp` was labelled with
    /// [`label_band`] into [`Self::label_buffers`] (and `disp` not changed since): merges
    /// the bands, clears the small regions and returns the pixels left with an estimate.
    /// Only call when [`Self::active`].
    pub(crate) fn merge_and_clear(
        &mut self,
        disp: &mut [f32],
        window_px: usize,
        range_px: f32,
        weak: Option<WeakTexture<'_>>,
    ) -> usize {
        let w = self.width;
        let chunk = self.band_rows * w;
        let Self {
            runs,
            gparent,
            gsize,
            gsum,
            offset,
            linked,
            ..
        } = self;
        // the bands' runs in one union-find
        let mut total = 0usize;
        for (off, r) in offset.iter_mut().zip(runs.iter()) {
            *off = total;
            for i in 0..r.nr {
                let root = r.parent[i] as usize;
                gparent[total + i] = (total + root) as u32;
                if root == i {
                    gsize[total + i] = r.size[i];
                    gsum[total + i] = 0;
                }
            }
            total += r.nr;
        }
        // merge across the band borders: the last row of band b - 1 and the first of band b
        let near = |a: f32, b: f32| a.is_finite() && b.is_finite() && (b - a).abs() <= range_px;
        linked.clear();
        for b in 1..runs.len() {
            let (upper, lower) = (&runs[b - 1], &runs[b]);
            if upper.nr == 0 || lower.nr == 0 {
                continue;
            }
            let y = b * self.band_rows;
            let (row_u, row_l) = ((y - 1) * w, y * w);
            let up_base = (upper.rows - 1) * w;
            let mut u = upper.last_row_first;
            for r in 0..lower.first_row_end {
                let (rs, re) = (lower.start[r] as usize, lower.end[r] as usize);
                while u < upper.nr && (upper.end[u] as usize - up_base) <= rs {
                    u += 1;
                }
                let mut v = u;
                while v < upper.nr {
                    let (us, ue) = (
                        upper.start[v] as usize - up_base,
                        upper.end[v] as usize - up_base,
                    );
                    if us >= re {
                        break;
                    }
                    let touch =
                        (us.max(rs)..ue.min(re)).any(|x| near(disp[row_l + x], disp[row_u + x]));
                    if touch {
                        let a = find(gparent, offset[b] + r);
                        let c = find(gparent, offset[b - 1] + v);
                        if a != c {
                            let (lo, hi) = if a < c { (a, c) } else { (c, a) };
                            gparent[hi] = lo as u32;
                            gsize[lo] += gsize[hi];
                            // at most one link per border pixel: within the capacity
                            linked.push(hi as u32);
                        }
                    }
                    if ue > re {
                        break;
                    }
                    v += 1;
                }
                u = v;
            }
        }
        // flatten: every linked root points at its final root, so for every run
        // gparent[gparent[r]] is its final root
        for &r in linked.iter() {
            let root = find(gparent, r as usize);
            gparent[r as usize] = root as u32;
        }
        let limit = u32::try_from(window_px).unwrap_or(u32::MAX);
        // the weak-texture rule: the gradient of every region it judges, summed over its
        // runs (serially: a region's runs lie in several bands)
        let weak = weak.filter(|wt| wt.applies(disp.len(), window_px));
        if let Some(wt) = &weak {
            for (b, (r, &off)) in runs.iter().zip(offset.iter()).enumerate() {
                for i in 0..r.nr {
                    let root = gparent[gparent[off + i] as usize] as usize;
                    let size = gsize[root];
                    if size >= limit && (size as usize) < wt.window_px {
                        let (s0, e0) = (
                            b * chunk + r.start[i] as usize,
                            b * chunk + r.end[i] as usize,
                        );
                        gsum[root] += wt.grad[s0..e0].iter().map(|&g| u64::from(g)).sum::<u64>();
                    }
                }
            }
        }
        let (gparent, gsize, gsum) = (&*gparent, &*gsize, &*gsum);
        disp.par_chunks_mut(chunk)
            .zip(runs.par_iter())
            .zip(offset.par_iter())
            .map(|((d, r), &off)| {
                if r.nr == 0 {
                    // not labelled: left as it is
                    return d.iter().filter(|v| v.is_finite()).count();
                }
                let mut kept = 0usize;
                for i in 0..r.nr {
                    let root = gparent[gparent[off + i] as usize] as usize;
                    let (s0, e0) = (r.start[i] as usize, r.end[i] as usize);
                    let size = gsize[root];
                    if size < limit
                        || weak.is_some_and(|wt| wt.removes(u64::from(size), gsum[root]))
                    {
                        d[s0..e0].fill(f32::INFINITY);
                    } else {
                        kept += e0 - s0;
                    }
                }
                kept
            })
            .sum()
    }
}

/// The plain flood-fill speckle filter (the oracle for [`SpeckleBuffers::filter`], used by
/// the reference matcher); allocates.
pub(crate) fn flood_fill_filter(
    disp: &mut [f32],
    w: usize,
    h: usize,
    window_px: usize,
    range_px: f32,
    weak: Option<WeakTexture<'_>>,
) {
    if window_px <= 1 || disp.len() != w * h {
        return;
    }
    let weak = weak.filter(|wt| wt.applies(disp.len(), window_px));
    let mut labels = vec![0u32; w * h];
    let mut is_speckle = vec![false; w * h + 1];
    let mut stack: Vec<u32> = Vec::new();
    let mut next: u32 = 1;
    for seed in 0..w * h {
        if !disp[seed].is_finite() || labels[seed] != 0 {
            continue;
        }
        let label = next;
        next += 1;
        labels[seed] = label;
        stack.clear();
        stack.push(seed as u32);
        let mut count = 0usize;
        let mut grad_sum = 0u64;
        while let Some(p) = stack.pop() {
            let p = p as usize;
            count += 1;
            if let Some(wt) = &weak {
                grad_sum += u64::from(wt.grad[p]);
            }
            let (x, y) = (p % w, p / w);
            let dp = disp[p];
            let visit = |q: usize, stack: &mut Vec<u32>, labels: &mut [u32]| {
                let dq = disp[q];
                if labels[q] == 0 && dq.is_finite() && (dq - dp).abs() <= range_px {
                    labels[q] = label;
                    stack.push(q as u32);
                }
            };
            if x > 0 {
                visit(p - 1, &mut stack, &mut labels);
            }
            if x + 1 < w {
                visit(p + 1, &mut stack, &mut labels);
            }
            if y > 0 {
                visit(p - w, &mut stack, &mut labels);
            }
            if y + 1 < h {
                visit(p + w, &mut stack, &mut labels);
            }
        }
        is_speckle[label as usize] =
            count < window_px || weak.is_some_and(|wt| wt.removes(count as u64, grad_sum));
    }
    for (d, &l) in disp.iter_mut().zip(&labels) {
        if l != 0 && is_speckle[l as usize] {
            *d = f32::INFINITY;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_small_regions_and_keeps_large_ones() {
        let (w, h) = (20, 10);
        let mut d = vec![5.0f32; w * h];
        // a 2x2 island of 30 inside the 5-plane
        for y in 2..4 {
            for x in 2..4 {
                d[y * w + x] = 30.0;
            }
        }
        let mut s = SpeckleBuffers::new(w, h, 3);
        s.filter(&mut d, 10, 1.0, None);
        assert!(d[2 * w + 2].is_infinite());
        assert_eq!(d[0], 5.0);
        assert_eq!(d.iter().filter(|v| v.is_finite()).count(), w * h - 4);
    }

    /// A xorshift64 stream from `seed` (non-zero).
    fn xorshift(mut state: u64) -> impl FnMut() -> u64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        }
    }

    /// Union-find equals the flood fill on random maps with holes, slopes and noise.
    #[test]
    fn union_find_equals_flood_fill() {
        let mut rnd = xorshift(0x9E37_79B9_7F4A_7C15);
        // random widths, and the word edges of the row masks
        let edges = [63usize, 64, 65, 128, 129];
        for case in 0usize..65 {
            let w = edges
                .get(case.wrapping_sub(60))
                .copied()
                .unwrap_or(1 + (rnd() % 70) as usize);
            let h = 1 + (rnd() % 50) as usize;
            let levels = 1 + rnd() % 8;
            let holes = rnd() % 4;
            let d: Vec<f32> = (0..w * h)
                .map(|i| {
                    let r = rnd();
                    if r % 8 < holes {
                        f32::INFINITY
                    } else {
                        (r >> 8) as f32 % levels as f32 * 0.75 + (i % w) as f32 * 0.01
                    }
                })
                .collect();
            // a texture gradient with weak and strong patches
            let grad: Vec<u16> = (0..w * h)
                .map(|i| {
                    if (i / 7 + i / (3 * w)) % 3 == 0 {
                        40
                    } else {
                        (rnd() % 6) as u16
                    }
                })
                .collect();
            let cases = [(2, 1.0f32), (5, 0.5), (20, 1.0), (100, 2.0), (1000, 0.0)];
            let weak_rules = [None, Some((40, 4.0)), Some((8, 10.0)), Some((400, 12.0))];
            for (((window, range), band_rows), rule) in cases
                .into_iter()
                .zip([1, 2, 3, 7, 64])
                .flat_map(|c| weak_rules.map(move |r| (c, r)))
            {
                let weak = rule.map(|(window_px, min_mean_sum)| WeakTexture {
                    grad: &grad,
                    window_px,
                    min_mean_sum,
                });
                let mut a = d.clone();
                let mut b = d.clone();
                let mut s = SpeckleBuffers::new(w, h, band_rows);
                s.filter(&mut a, window, range, weak);
                // twice: buffers are reused
                let mut a2 = d.clone();
                s.filter(&mut a2, window, range, weak);
                flood_fill_filter(&mut b, w, h, window, range, weak);
                let same = |x: &[f32], y: &[f32]| {
                    x.iter()
                        .zip(y)
                        .all(|(p, q)| p == q || (p.is_infinite() && q.is_infinite()))
                };
                assert!(
                    same(&a, &b),
                    "case {case} {w}x{h} window {window} range {range} bands {band_rows} weak {rule:?}"
                );
                assert!(same(&a2, &b), "case {case} (second call)");
            }
        }
    }

    /// The row masks of the vector path equal the scalar ones (holes, NaN, infinities, steps
    /// at the range, every width up to 3 words).
    #[test]
    fn row_masks_fast_equal_scalar() {
        let mut rnd = xorshift(0x2545_F491_4F6C_DD1D);
        let pick = |r: u64| match r % 10 {
            0 => f32::INFINITY,
            1 => f32::NAN,
            2 => f32::NEG_INFINITY,
            k => (k as f32) * 0.5,
        };
        for w in 1usize..=190 {
            let words = w.div_ceil(64);
            let d: Vec<f32> = (0..w).map(|_| pick(rnd())).collect();
            let u: Vec<f32> = (0..w).map(|_| pick(rnd())).collect();
            for above in [None, Some(&u[..])] {
                let mut a = (vec![0; words], vec![0; words], vec![0; words]);
                let mut b = (vec![0; words], vec![0; words], vec![0; words]);
                row_masks(true, &d, above, 1.0, &mut a.0, &mut a.1, &mut a.2);
                row_masks(false, &d, above, 1.0, &mut b.0, &mut b.1, &mut b.2);
                assert_eq!(a, b, "width {w}, above {}", above.is_some());
            }
        }
    }

    #[test]
    fn any_bit_finds_exactly_the_bits_in_range() {
        let words = [0u64, 1 << 5, 0, 1 << 63];
        let set = [64 + 5, 192 + 63];
        for lo in 0..256 {
            for hi in lo..=256 {
                let want = set.iter().any(|&b| (lo..hi).contains(&b));
                assert_eq!(any_bit(&words, lo, hi), want, "{lo}..{hi}");
            }
        }
    }

    #[test]
    fn a_gentle_slope_is_one_region() {
        let (w, h) = (50, 3);
        let mut d: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 * 0.5).collect();
        let mut s = SpeckleBuffers::new(w, h, 1);
        s.filter(&mut d, 100, 1.0, None);
        assert!(d.iter().all(|v| v.is_finite()));
        s.filter(&mut d, 151, 1.0, None);
        assert!(d.iter().all(|v| v.is_infinite()));
    }

    /// Two equal 12x12 islands in an empty map, one on noise-level gradient and one on
    /// texture: the weak-texture rule removes the first only, and only while it is smaller
    /// than the rule's window; the plain window keeps both.
    #[test]
    fn the_weak_texture_rule_removes_only_weakly_textured_islands() {
        let (w, h) = (40, 20);
        let mut d = vec![f32::INFINITY; w * h];
        let mut grad = vec![0u16; w * h];
        for y in 4..16 {
            for x in 2..14 {
                d[y * w + x] = 20.0;
                grad[y * w + x] = 3 * 2; // 2 grey levels per channel over 3 channels
            }
            for x in 24..36 {
                d[y * w + x] = 30.0;
                grad[y * w + x] = 3 * 12;
            }
        }
        let rule = |window_px| WeakTexture {
            grad: &grad,
            window_px,
            min_mean_sum: 3.0 * 4.0,
        };
        let finite = |d: &[f32]| d.iter().filter(|v| v.is_finite()).count();
        let mut s = SpeckleBuffers::new(w, h, 4);
        let mut a = d.clone();
        s.filter(&mut a, 100, 1.0, None);
        assert_eq!(
            finite(&a),
            2 * 144,
            "the plain window keeps both 144-pixel islands"
        );
        let mut a = d.clone();
        s.filter(&mut a, 100, 1.0, Some(rule(200)));
        assert_eq!(finite(&a), 144);
        assert!(a[4 * w + 2].is_infinite() && a[4 * w + 24].is_finite());
        let mut a = d.clone();
        s.filter(&mut a, 100, 1.0, Some(rule(144)));
        assert_eq!(finite(&a), 2 * 144, "a region of the rule's window is kept");
        let mut b = d.clone();
        flood_fill_filter(&mut b, w, h, 100, 1.0, Some(rule(200)));
        assert_eq!(finite(&b), 144);
    }
}
