//! The plain reference: the same computation as the fast path written as direct loops
//! (window sums summed pixel by pixel, no running sums, no SIMD, no bands), the oracle the
//! fast path is tested against. It allocates and is slow: O(W H D M^2).

use super::kernel::parabola;
use super::preprocess::{base_rows, filter_row};
use super::speckle::flood_fill_filter;
use super::{check_len, check_setup, BorderMode, MatchError, MatchStats, MatcherConfig};

/// Matches one pair with straightforward loops; same semantics and output convention as
/// [`super::StereoMatcher::compute_into`].
pub fn reference_match(
    cfg: &MatcherConfig,
    width_px: u32,
    height_px: u32,
    left_rgb: &[u8],
    right_rgb: &[u8],
    out_disparity_px: &mut [f32],
) -> Result<MatchStats, MatchError> {
    check_setup(cfg, width_px, height_px)?;
    let (w, h) = (width_px as usize, height_px as usize);
    check_len("left_rgb", w * h * 3, left_rgb.len())?;
    check_len("right_rgb", w * h * 3, right_rgb.len())?;
    check_len("out_disparity_px", w * h, out_disparity_px.len())?;
    let c = cfg.channels();
    let m = cfg.block_size as usize / 2;
    let dmin = cfg.min_disparity as usize;
    let dmax = dmin + cfg.num_disparities as usize;

    // channel planes [y][c][x], prefiltered, both in image order
    let mut base_l = vec![0u8; h * c * w];
    let mut base_r = vec![0u8; h * c * w];
    base_rows(c, w, left_rgb, &mut base_l, None);
    base_rows(c, w, right_rgb, &mut base_r, None);
    let mut fl = vec![0u8; h * c * w];
    let mut fr = vec![0u8; h * c * w];
    let mut scratch = vec![0i32; w];
    for y in 0..h {
        let rows = y * c * w..(y + 1) * c * w;
        filter_row(
            cfg,
            &base_l,
            w,
            h,
            y,
            &mut fl[rows.clone()],
            w,
            false,
            &mut scratch,
        );
        filter_row(cfg, &base_r, w, h, y, &mut fr[rows], w, false, &mut scratch);
    }
    let at = |p: &[u8], y: usize, ch: usize, x: usize| p[(y * c + ch) * w + x];
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let mi = m as isize;

    // texture sums on the unfiltered planes
    let grad = |y: usize, x: usize| -> u32 {
        (0..cfg.texture_channels())
            .map(|ch| {
                let a = at(&base_l, y, ch, x.saturating_sub(1));
                let b = at(&base_l, y, ch, (x + 1).min(w - 1));
                u32::from(a.abs_diff(b))
            })
            .sum()
    };
    let texture_limit = cfg.texture_limit();

    // window cost of left pixel (x, y) at d; only called with d + m <= x
    let cost = |x: usize, y: usize, d: usize| -> u64 {
        let mut s = 0u64;
        for j in -mi..=mi {
            let yy = clamp(y as isize + j, h);
            for i in -mi..=mi {
                let xc = clamp(x as isize + i, w);
                for ch in 0..c {
                    let a = at(&fl, yy, ch, xc);
                    let b = at(&fr, yy, ch, xc - d);
                    s += u64::from(cfg.plane_weight(ch)) * u64::from(a.abs_diff(b));
                }
            }
        }
        s.min(u64::from(u16::MAX))
    };
    let valid = |x: usize, d: usize| d >= dmin && d < dmax && d + m <= x;

    let mut costs = vec![u64::MAX; w * (dmax - dmin)];
    let mut right_d = vec![usize::MAX; w];
    for y in 0..h {
        for x in 0..w {
            for d in dmin..dmax {
                costs[x * (dmax - dmin) + d - dmin] =
                    if valid(x, d) { cost(x, y, d) } else { u64::MAX };
            }
        }
        let cst = |x: usize, d: usize| costs[x * (dmax - dmin) + d - dmin];
        // right view: d_R(xr) = argmin_d C(xr + d, d), ties to the smaller d
        for (xr, rd) in right_d.iter_mut().enumerate() {
            *rd = usize::MAX;
            let mut best = u64::MAX;
            for d in dmin..dmax {
                let x = xr + d;
                if x < w && valid(x, d) && cst(x, d) < best {
                    best = cst(x, d);
                    *rd = d;
                }
            }
        }
        for x in 0..w {
            let out = &mut out_disparity_px[y * w + x];
            *out = f32::INFINITY;
            if cfg.border == BorderMode::Baseline && (x < m || y < m || x + m >= w || y + m >= h) {
                continue;
            }
            let range: Vec<usize> = (dmin..dmax).filter(|&d| valid(x, d)).collect();
            if range.is_empty() {
                continue;
            }
            if cfg.texture {
                let mut t = 0u32;
                for j in -mi..=mi {
                    for i in -mi..=mi {
                        t += grad(clamp(y as isize + j, h), clamp(x as isize + i, w));
                    }
                }
                if (t as f32) < texture_limit {
                    continue;
                }
            }
            let mut best_d = range[0];
            for &d in &range {
                if cst(x, d) < cst(x, best_d) {
                    best_d = d;
                }
            }
            let c0 = cst(x, best_d);
            if cfg.uniqueness {
                let c2 = range
                    .iter()
                    .filter(|&&d| d.abs_diff(best_d) > 1)
                    .map(|&d| cst(x, d))
                    .min();
                if let Some(c2) = c2 {
                    if (c0 as f32) >= (1.0 - cfg.uniqueness_ratio) * (c2 as f32) {
                        continue;
                    }
                }
            }
            if cfg.lr_check {
                let dr = right_d[x - best_d];
                if dr == usize::MAX || (best_d.abs_diff(dr) as f32) > cfg.lr_max_diff {
                    continue;
                }
            }
            let mut d = best_d as f32;
            if cfg.subpixel && best_d > dmin && valid(x, best_d + 1) {
                d += parabola(
                    cst(x, best_d - 1) as u32,
                    c0 as u32,
                    cst(x, best_d + 1) as u32,
                );
            }
            *out = d;
        }
    }
    if cfg.speckle {
        let grad_px: Vec<u16> = (0..w * h).map(|i| grad(i / w, i % w) as u16).collect();
        flood_fill_filter(
            out_disparity_px,
            w,
            h,
            cfg.speckle_window_px as usize,
            cfg.speckle_range_px,
            cfg.speckle_weak(&grad_px),
        );
    }
    let valid_px = out_disparity_px.iter().filter(|d| d.is_finite()).count();
    Ok(MatchStats {
        valid_px,
        total_px: w * h,
    })
}
