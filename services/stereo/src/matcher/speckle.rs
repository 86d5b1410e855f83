//! Speckle filter: removes small 4-connected regions of similar disparity.

use rayon::prelude::*;

/// Preallocated buffers of the speckle filter.
#[derive(Debug, Clone)]
pub(crate) struct SpeckleBuffers {
    width: usize,
    height: usize,
    /// rows per band of the parallel labelling
    band_rows: usize,
    /// union-find parent per pixel (a global pixel index, always `<=` the pixel's own
    /// index); `NONE` for pixels without an estimate
    parent: Vec<u32>,
    /// pixels per region, indexed by the region's root pixel
    count: Vec<u32>,
    /// roots linked to another root across a band border (capacity: every border pixel)
    linked: Vec<u32>,
    /// run scratch of each labelling band
    runs: Vec<RunScratch>,
}

/// Parent of a pixel without an estimate.
const NONE: u32 = u32::MAX;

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
    /// pass, the run's root
    parent: Vec<u32>,
    /// pixels per region, indexed by the region's root run
    size: Vec<u32>,
}

impl RunScratch {
    /// Scratch for bands of up to `pixels` pixels.
    pub(crate) fn new(pixels: usize) -> Self {
        Self {
            start: Vec::with_capacity(pixels),
            end: Vec::with_capacity(pixels),
            parent: Vec::with_capacity(pixels),
            size: Vec::with_capacity(pixels),
        }
    }
}

/// Labels one band of rows (`disp`, `parent`, `count`: the band's pixels, the band's first
/// pixel at global index `base`): every pixel's parent is set to its band root (as a global
/// index: the region's first pixel in raster order) and `count[root - base]` to the root's
/// pixel count; pixels without an estimate get `NONE`.
///
/// Run-based: each row is cut into runs of horizontally connected pixels; a run is joined
/// (union-find over runs, the earlier run wins) with every run of the row above that it
/// touches through at least one vertically connected pixel pair. Every overlap of a run and
/// an upper run is scanned only up to its first connected pair, so a row costs one pass
/// over its pixels plus one union per touching pair of runs, where a pixel-wise union-find
/// branches on both neighbours of every pixel.
pub(crate) fn label_band(
    disp: &[f32],
    parent: &mut [u32],
    count: &mut [u32],
    runs: &mut RunScratch,
    w: usize,
    base: usize,
    range_px: f32,
) {
    let n = disp.len().min(parent.len()).min(count.len());
    if w == 0 || n == 0 {
        return;
    }
    let h = n / w;
    let near = |a: f32, b: f32| b.is_finite() && (b - a).abs() <= range_px;
    let RunScratch {
        start,
        end,
        parent: rp,
        size,
    } = runs;
    start.clear();
    end.clear();
    rp.clear();
    size.clear();
    // runs of the previous row: indices up_first..up_last
    let (mut up_first, mut up_last) = (0usize, 0usize);
    for y in 0..h {
        let row = y * w;
        let d = &disp[row..row + w];
        let first = start.len();
        let mut x = 0usize;
        while x < w {
            if !d[x].is_finite() {
                x += 1;
                continue;
            }
            let s = x;
            x += 1;
            while x < w && near(d[x - 1], d[x]) {
                x += 1;
            }
            let r = start.len() as u32;
            start.push((row + s) as u32);
            end.push((row + x) as u32);
            rp.push(r);
        }
        let last = start.len();
        if y > 0 {
            // two pointers over this row's runs and the row above's, both in x order
            let up = &disp[row - w..row];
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
                    let (lo, hi) = (us.max(rs), ue.min(re));
                    if (lo..hi).any(|x| near(d[x], up[x])) {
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
    let nr = start.len();
    size.resize(nr, 0);
    for r in 0..nr {
        let q = rp[r] as usize;
        let root = if q == r { r } else { rp[q] as usize };
        rp[r] = root as u32;
        size[root] += end[r] - start[r];
    }
    // write every pixel: the gaps NONE, each run its root's first pixel (global)
    let mut p = 0usize;
    for r in 0..nr {
        let (s, e) = (start[r] as usize, end[r] as usize);
        parent[p..s].fill(NONE);
        let root = rp[r] as usize;
        let rs = start[root] as usize;
        parent[s..e].fill((base + rs) as u32);
        if root == r {
            count[rs] = size[r];
        }
        p = e;
    }
    parent[p..n].fill(NONE);
}

impl SpeckleBuffers {
    /// Buffers for `width x height` maps, labelled in bands of `band_rows` rows.
    pub(crate) fn new(width: usize, height: usize, band_rows: usize) -> Self {
        let n = width * height;
        let band_rows = band_rows.clamp(1, height.max(1));
        Self {
            width,
            height,
            band_rows,
            parent: vec![NONE; n],
            count: vec![0; n],
            linked: Vec::with_capacity(width * height.div_ceil(band_rows)),
            runs: (0..height.div_ceil(band_rows))
                .map(|_| RunScratch::new(band_rows * width))
                .collect(),
        }
    }

    /// Whether [`Self::filter`] does anything for a map of `len` pixels and `window_px`.
    pub(crate) fn active(&self, len: usize, window_px: usize) -> bool {
        let n = self.width * self.height;
        window_px > 1 && len == n && n > 0 && n < NONE as usize
    }

    /// Rows per labelling band.
    pub(crate) fn band_rows(&self) -> usize {
        self.band_rows
    }

    /// The union-find parents, the region counts and the run scratch of every band, to be
    /// labelled band by band with [`label_band`] (chunks of `band_rows * width` pixels, band
    /// `i` at global index `i * band_rows * width`, with scratch `i`) before
    /// [`Self::merge_and_clear`].
    pub(crate) fn label_buffers(&mut self) -> (&mut [u32], &mut [u32], &mut [RunScratch]) {
        let n = self.width * self.height;
        (&mut self.parent[..n], &mut self.count[..n], &mut self.runs)
    }

    /// Sets every pixel of a region with fewer than `window_px` pixels to +inf; a region
    /// is a 4-connected set of finite pixels whose neighbours differ by at most `range_px`.
    ///
    /// Connected components by union-find, in parallel bands of rows (inside the caller's
    /// rayon pool): each band labels its rows by one raster pass (links to the left and
    /// upper neighbour, the smaller root wins) and resolves every pixel to its band root
    /// with the root's pixel count. The band borders are then merged serially (one union
    /// per border pixel, counts added to the surviving root) and the linked roots flattened;
    /// a last parallel pass clears the pixels whose final root counts too few. The
    /// components are those of a flood fill with the same neighbour rule (the rule is
    /// symmetric). Returns the pixels left with an estimate (`None` when inactive).
    pub(crate) fn filter(
        &mut self,
        disp: &mut [f32],
        window_px: usize,
        range_px: f32,
    ) -> Option<usize> {
        if !self.active(disp.len(), window_px) {
            return None;
        }
        let (w, chunk) = (self.width, self.band_rows * self.width);
        let (parent, count, runs) = self.label_buffers();
        parent
            .par_chunks_mut(chunk)
            .zip(count.par_chunks_mut(chunk))
            .zip(disp.par_chunks(chunk))
            .zip(runs.par_iter_mut())
            .enumerate()
            .for_each(|(i, (((p, c), d), r))| label_band(d, p, c, r, w, i * chunk, range_px));
        Some(self.merge_and_clear(disp, window_px, range_px))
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
    ) -> usize {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        let chunk = self.band_rows * w;
        let parent = &mut self.parent[..n];
        let count = &mut self.count[..n];
        // merge across the band borders
        let near = |a: f32, b: f32| a.is_finite() && b.is_finite() && (b - a).abs() <= range_px;
        self.linked.clear();
        for y in (self.band_rows..h).step_by(self.band_rows) {
            for x in 0..w {
                let p = y * w + x;
                if !near(disp[p], disp[p - w]) {
                    continue;
                }
                let a = find(parent, p);
                let b = find(parent, p - w);
                if a != b {
                    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                    parent[hi] = lo as u32;
                    count[lo] += count[hi];
                    // at most one link per border pixel: within the capacity
                    self.linked.push(hi as u32);
                }
            }
        }
        // flatten: every linked root points at its final root, so for every pixel
        // parent[parent[p]] is its final root
        for &r in &self.linked {
            let root = find(parent, r as usize);
            parent[r as usize] = root as u32;
        }
        let limit = u32::try_from(window_px).unwrap_or(u32::MAX);
        let (parent, count) = (&*parent, &*count);
        disp.par_chunks_mut(chunk)
            .zip(parent.par_chunks(chunk))
            .map(|(d, p)| {
                let mut kept = 0usize;
                for (v, &q) in d.iter_mut().zip(p) {
                    if q != NONE {
                        if count[parent[q as usize] as usize] < limit {
                            *v = f32::INFINITY;
                        } else {
                            kept += 1;
                        }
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
) {
    if window_px <= 1 || disp.len() != w * h {
        return;
    }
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
        while let Some(p) = stack.pop() {
            let p = p as usize;
            count += 1;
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
        is_speckle[label as usize] = count < window_px;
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
        s.filter(&mut d, 10, 1.0);
        assert!(d[2 * w + 2].is_infinite());
        assert_eq!(d[0], 5.0);
        assert_eq!(d.iter().filter(|v| v.is_finite()).count(), w * h - 4);
    }

    /// Union-find equals the flood fill on random maps with holes, slopes and noise.
    #[test]
    fn union_find_equals_flood_fill() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut rnd = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for case in 0..60 {
            let w = 1 + (rnd() % 70) as usize;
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
            let cases = [(2, 1.0f32), (5, 0.5), (20, 1.0), (100, 2.0), (1000, 0.0)];
            for ((window, range), band_rows) in cases.into_iter().zip([1, 2, 3, 7, 64]) {
                let mut a = d.clone();
                let mut b = d.clone();
                let mut s = SpeckleBuffers::new(w, h, band_rows);
                s.filter(&mut a, window, range);
                // twice: buffers are reused
                let mut a2 = d.clone();
                s.filter(&mut a2, window, range);
                flood_fill_filter(&mut b, w, h, window, range);
                let same = |x: &[f32], y: &[f32]| {
                    x.iter()
                        .zip(y)
                        .all(|(p, q)| p == q || (p.is_infinite() && q.is_infinite()))
                };
                assert!(
                    same(&a, &b),
                    "case {case} {w}x{h} window {window} range {range} bands {band_rows}"
                );
                assert!(same(&a2, &b), "case {case} (second call)");
            }
        }
    }

    #[test]
    fn a_gentle_slope_is_one_region() {
        let (w, h) = (50, 3);
        let mut d: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 * 0.5).collect();
        let mut s = SpeckleBuffers::new(w, h, 1);
        s.filter(&mut d, 100, 1.0);
        assert!(d.iter().all(|v| v.is_finite()));
        s.filter(&mut d, 151, 1.0);
        assert!(d.iter().all(|v| v.is_infinite()));
    }
}
